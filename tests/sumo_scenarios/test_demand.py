from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import sumo_scenarios
from sumo_scenarios.demand import (
    CONTROLLED_VTYPE,
    HUMAN_VTYPE,
    ROUTES,
    Stream,
    sumo_args,
    write_demand,
    write_routes,
    write_vtypes,
)


def test_routes_are_connected_paths_of_the_shipped_net() -> None:
    import sumolib

    net = sumolib.net.readNet(str(sumo_scenarios.get().net))
    for rid, edges in ROUTES.items():
        for a, b in zip(edges[:-1], edges[1:]):
            assert net.getEdge(b) in net.getEdge(a).getOutgoing(), (rid, a, b)
        assert not net.getEdge(edges[0]).getIncoming(), rid  # enters at the map's edge
        assert not net.getEdge(edges[-1]).getOutgoing(), rid  # leaves at the map's edge
    zone = sumo_scenarios.get().merge_zone()
    lane_edges = {lane.rsplit("_", 1)[0] for lane in zone.ending_lanes + zone.target_lanes}
    assert lane_edges == set(ROUTES["east"])


def test_write_routes_deterministic_and_rates(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a.rou.xml", tmp_path / "b.rou.xml", tmp_path / "c.rou.xml"
    n = write_routes(a, seed=3, end_s=1800.0)
    assert write_routes(b, seed=3, end_s=1800.0) == n
    assert a.read_bytes() == b.read_bytes()
    write_routes(c, seed=np.random.default_rng(4), end_s=1800.0)
    assert a.read_bytes() != c.read_bytes()
    veh = ET.parse(a).getroot().findall("vehicle")
    assert len(veh) == n
    departs = [float(v.get("depart", "")) for v in veh]
    assert departs == sorted(departs) and max(departs) < 1800.0
    end_lane = [v for v in veh if v.get("id", "").startswith("east_end.")]
    assert {v.get("departLane") for v in end_lane} == {"0"}
    # 1000 veh/h in the ending lane over half an hour: 500 expected, Poisson sd ~22
    assert 420 < len(end_lane) < 580
    assert {v.get("type") for v in veh} == {HUMAN_VTYPE}
    n0 = write_routes(c, rate_east_ending_veh_per_h=0.0, rate_east_main_veh_per_h=0.0,
                      rate_west_main_veh_per_h=0.0, rate_west_ramp_veh_per_h=360.0, end_s=600.0)
    assert 40 < n0 < 80


def test_write_routes_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="end_s"):
        write_routes(tmp_path / "r.xml", end_s=0.0)
    with pytest.raises(ValueError, match="min_headway"):
        write_routes(tmp_path / "r.xml", rate_east_ending_veh_per_h=3000.0)
    with pytest.raises(ValueError, match="rate"):
        Stream("x", "east", (0,), -1.0)
    with pytest.raises(ValueError, match="route"):
        write_demand(tmp_path / "r.xml", ROUTES, [Stream("x", "nowhere", (0,), 1.0)])


def test_vtypes(tmp_path: Path) -> None:
    p = tmp_path / "v.xml"
    write_vtypes(p)
    types = {t.get("id"): t for t in ET.parse(p).getroot().findall("vType")}
    assert set(types) == {HUMAN_VTYPE, CONTROLLED_VTYPE}
    assert types[HUMAN_VTYPE].get("laneChangeModel") == "SL2015"
    ctl = types[CONTROLLED_VTYPE]
    assert float(ctl.get("lcAccelLat", 0)) >= 50 and float(ctl.get("maxSpeedLat", 0)) >= 5
    assert float(ctl.get("sigma", 1)) == 0.0


def test_sumocfg_and_args() -> None:
    sc = sumo_scenarios.get()
    cfg = ET.parse(sc.sumocfg).getroot()
    vals = {el.tag: el.get("value") for sect in cfg for el in sect}
    assert vals["step-length"] == "0.5" and vals["lateral-resolution"] == "0.8"
    assert vals["collision.action"] == "warn"
    for key, path in (("net-file", sc.net), ("route-files", sc.routes),
                      ("additional-files", sc.vtypes)):
        assert (sc.sumocfg.parent / str(vals[key])).resolve() == path.resolve()
        assert path.is_file()
    args = sumo_args(sc, seed=7, extra=["--end", "10"])
    assert Path(args[0]).name == "sumo" and Path(args[0]).is_file()
    assert args[1:] == ["-c", str(sc.sumocfg), "--seed", "7", "--end", "10"]
    assert Path(sumo_args(sc, seed=1, gui=True)[0]).name == "sumo-gui"
    with pytest.raises(ValueError, match="twice"):
        sumo_args(sc, seed=1, extra=["--seed", "2"])
    with pytest.raises(TypeError, match="seed"):
        sumo_args(sc, seed=1.5)  # type: ignore[arg-type]
