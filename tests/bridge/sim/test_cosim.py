from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bridge.sim import SumoError
from bridge.sim.drivers import ConstantController, LevelBelief, QlkController, ScriptedController
from bridge.sim.engine import RUN_FILES, CoSimSettings, PairControl, step_columns
from bridge.sim.engine._merge_pairs import pair_spec
from bridge.sim.jobs import simulate
from qlk.demonstration import sample_demonstration
from tests.bridge.sim.lane_drop import CAR_LENGTH, LaneDrop


def start_state(merge: Any, s1: float, s2: float, v1: float, v2: float) -> int:
    state, _ = merge.grid.encode(s1, 0.0, s2, v1, v2)
    return int(state)


def recorded_pair(merge: Any, states: np.ndarray, actions: np.ndarray, pid: str, zone: Any,
                  t0: float) -> Any:
    x1, lat1, x2, v1, v2 = merge.grid.decode(states)
    lat2 = np.full(x2.shape, merge.config.lane_width)
    return pair_spec(pid, zone, s1=x1, lat1=lat1, v1=v1, s2=x2, lat2=lat2, v2=v2,
                     start_time=t0, states=states, actions=actions)


def pair_rows(result: Any, pid: str, role: str) -> list[dict[str, Any]]:
    cols = step_columns(result.n_levels)
    return [dict(zip(cols, r)) for r in result.step_rows if r[1] == pid and r[4] == role]


def test_replay_of_recorded_actions_reproduces_the_recorded_trajectory(
    lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any
) -> None:
    rng = np.random.default_rng(5)
    specs = []
    for j, (s1, s2) in enumerate([(-21.0, -18.0), (-19.5, -21.0), (-16.5, -12.0)]):
        demo = sample_demonstration(
            merge.game, hierarchy, (j % 3, 2 - j % 3), start=start_state(merge, s1, s2, 3.0, 3.0),
            max_steps=30, rng=rng,
        )
        assert demo.n_steps >= 3
        specs.append(recorded_pair(merge, demo.states, demo.actions, f"rec{j}", zone, 10.0 + 7 * j))

    def factory(pid: str, spec: Any) -> PairControl:
        acts = spec.record.actions
        return PairControl(ScriptedController(acts[:, 0], 0), ScriptedController(acts[:, 1], 0))

    # the pure model (no safety layer): the recorded actions must be applied unchanged
    res = simulate(lane_drop.args(seed=3), frame=zone, merge=merge, factory=factory,
                   settings=CoSimSettings(safety=False), seed=3, out_dir=None, pairs=specs)
    cfg = merge.config
    for spec in specs:
        rec = spec.record
        m = pair_rows(res, spec.interaction_id, "merger")
        t = pair_rows(res, spec.interaction_id, "target")
        n = min(len(m), rec.n_steps + 1)
        end = next(d for d in res.interactions if d["interaction_id"] == spec.interaction_id)
        # followed to the end of the record, or released after the completed merge
        assert n == rec.n_steps + 1 or end["end_reason"] == "merged"
        assert n >= 4
        states = [r["state"] for r in m[:n]]
        assert states == rec.states[:n].tolist()  # identical grid states at every step
        # continuous positions within half a cell, except in the exit cells (clipped grid)
        c1, _, c2, _, _ = merge.grid.cells(rec.states[:n])
        x1, lat1, x2, _, _ = merge.grid.decode(rec.states[:n])
        for j in range(n):
            if c1[j] < cfg.n_x1 - 1:
                assert abs(m[j]["s"] - x1[j]) < cfg.dx1 / 2
                assert abs(m[j]["lat"] - lat1[j]) < cfg.dy1 / 2
            if c2[j] < cfg.n_x2 - 1:
                assert abs(t[j]["s"] - x2[j]) < cfg.dx2 / 2


def test_always_braking_target_lets_the_merger_go_first(
    lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any
) -> None:
    cfg = merge.config
    brake = int(np.argmin(cfg.accelerations))
    starts = [(-21.0, -19.5), (-21.0, -18.0), (-19.5, -19.5), (-18.0, -16.5)]
    specs = []
    for j, (s1, s2) in enumerate(starts):
        st = np.array([start_state(merge, s1, s2, 3.0, 3.0)])
        no_actions = np.zeros((0, 2), int)
        specs.append(recorded_pair(merge, st, no_actions, f"brake{j}", zone, 5.0 + 10 * j))
    specs = [type(s)(s.interaction_id, s.start_time, s.merger, s.target, 40) for s in specs]

    def factory(pid: str, spec: Any) -> PairControl:
        return PairControl(QlkController(hierarchy.pi[0], car=1, level=2, action="argmax"),
                           ConstantController(brake))

    res = simulate(lane_drop.args(seed=4), frame=zone, merge=merge, factory=factory,
                   settings=CoSimSettings(), seed=4, out_dir=None, pairs=specs)
    assert len(res.interactions) == len(starts)
    for d in res.interactions:
        assert d["merge_order"] == "merger_first", d
        assert d["target_decision"] == "yield"
        assert d["pair_collision"] == 0  # (background cars may still run into the stopped car)


def test_online_level_inference_concentrates_on_the_true_levels(
    lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any
) -> None:
    """Every level pair of known-level drivers; the posterior is the bridge's online one.

    With these weights the target car's levels 0 and 2 act alike on the states these short
    interactions visit (a ql-2 target facing a ql-1 merger drives on like a ql-0 one), so
    for them the posterior can only concentrate on the pair {0, 2}; level 1 is separable.
    """
    truths = [(k1, k2) for k1 in range(3) for k2 in range(3)]
    specs = []
    for j, _ in enumerate(truths):
        st = np.array([start_state(merge, -21.0, -19.5 + 1.5 * (j % 2), 3.0, 3.0)])
        spec = recorded_pair(merge, st, np.zeros((0, 2), int), f"lv{j}", zone, 5.0 + 12 * j)
        specs.append(type(spec)(spec.interaction_id, spec.start_time, spec.merger, spec.target, 40))
    truth_of = {s.interaction_id: lv for s, lv in zip(specs, truths)}

    def factory(pid: str, spec: Any) -> PairControl:
        k1, k2 = truth_of[pid]
        beliefs = (LevelBelief(hierarchy.pi[0]), LevelBelief(hierarchy.pi[1]))
        return PairControl(QlkController(hierarchy.pi[0], car=1, level=k1),
                           QlkController(hierarchy.pi[1], car=2, level=k2), beliefs, (k1, k2))

    # the pure model: the states the known-level drivers visit are theirs, not the layer's
    res = simulate(lane_drop.args(seed=6), frame=zone, merge=merge, factory=factory,
                   settings=CoSimSettings(safety=False), seed=6, out_dir=None, pairs=specs,
                   n_levels=3)
    assert len(res.interactions) == len(truths)
    for d in res.interactions:
        k1, k2 = truth_of[d["interaction_id"]]
        m = pair_rows(res, d["interaction_id"], "merger")
        t = pair_rows(res, d["interaction_id"], "target")
        assert m[0]["p_level_0"] < 0.6  # starts from the uniform prior, then concentrates
        assert d["map_level_merger"] == k1
        assert m[-1][f"p_level_{k1}"] > 0.8
        if k2 == 1:
            assert d["map_level_target"] == 1 and t[-1]["p_level_1"] > 0.95
        else:
            assert t[-1]["p_level_0"] + t[-1]["p_level_2"] > 0.95


def test_belief_drivers_see_the_observers_posterior_of_the_step(
    lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any
) -> None:
    """In SUMO, a ``belief`` driver answers the posterior the run logs after the step before
    (uniform at take-over), and the interaction reports the MAP levels as ``online`` does."""
    seen: list[tuple[str, int, Any]] = []

    class Recording(QlkController):
        def choose(self, obs: Any, rng: np.random.Generator) -> int:
            seen.append((self.pid, obs.step, obs.level_probs))
            return super().choose(obs, rng)

    def factory(pid: str, spec: Any) -> PairControl:
        beliefs = (LevelBelief(hierarchy.pi[0]), LevelBelief(hierarchy.pi[1]))
        cars = []
        for car in (1, 2):
            c = Recording(hierarchy.pi[car - 1], car=car, level=1, levels="belief",
                          q_values=hierarchy.q[car - 1], belief_levels=(0, 1, 2))  # fmt: skip
            c.pid = pid  # type: ignore[attr-defined]
            cars.append(c)
        return PairControl(cars[0], cars[1], beliefs, (None, None), "belief")

    specs = []
    for j in range(2):
        st = np.array([start_state(merge, -21.0 + 1.5 * j, -19.5, 3.0, 3.0)])
        s = recorded_pair(merge, st, np.zeros((0, 2), int), f"b{j}", zone, 5.0 + 6 * j)
        specs.append(type(s)(s.interaction_id, s.start_time, s.merger, s.target, 12))
    res = simulate(lane_drop.args(seed=2), frame=zone, merge=merge, factory=factory,
                   settings=CoSimSettings(), seed=2, out_dir=None, pairs=specs, n_levels=3)
    assert len(res.interactions) == 2
    for d in res.interactions:
        pid = d["interaction_id"]
        rows = [pair_rows(res, pid, r) for r in ("merger", "target")]
        steps = [(k, probs) for p, k, probs in seen if p == pid][::2]  # the merger's calls
        assert len(steps) >= 3 and steps[0][1] == ((1 / 3,) * 3, (1 / 3,) * 3)
        for k, probs in steps[1:]:
            for car in (0, 1):
                logged = rows[car][k - 1]
                np.testing.assert_allclose(probs[car], [logged[f"p_level_{j}"] for j in range(3)])
        assert (d["map_level_merger"], d["map_level_target"]) == (
            int(np.argmax([rows[0][-1][f"p_level_{j}"] for j in range(3)])),
            int(np.argmax([rows[1][-1][f"p_level_{j}"] for j in range(3)])),
        )


def _brake_run(lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any, out: Path | None,
               seed: int, connection: str = "libsumo") -> Any:
    specs = []
    for j in range(2):
        st = np.array([start_state(merge, -21.0 + 1.5 * j, -19.5, 3.0, 3.0)])
        s = recorded_pair(merge, st, np.zeros((0, 2), int), f"d{j}", zone, 5.0 + 3 * j)
        specs.append(type(s)(s.interaction_id, s.start_time, s.merger, s.target, 30))

    def factory(pid: str, spec: Any) -> PairControl:
        beliefs = (LevelBelief(hierarchy.pi[0]), LevelBelief(hierarchy.pi[1]))
        return PairControl(QlkController(hierarchy.pi[0], car=1, level=1),
                           QlkController(hierarchy.pi[1], car=2, level=2), beliefs, (1, 2))

    return simulate(lane_drop.args(seed=seed), frame=zone, merge=merge, factory=factory,
                    settings=CoSimSettings(run_id="det"), seed=seed, out_dir=out, pairs=specs,
                    n_levels=3, connection=connection)


def test_same_seed_gives_byte_identical_logs(
    tmp_path: Path, lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any
) -> None:
    _brake_run(lane_drop, zone, merge, hierarchy, tmp_path / "a", 11)
    _brake_run(lane_drop, zone, merge, hierarchy, tmp_path / "b", 11)
    _brake_run(lane_drop, zone, merge, hierarchy, tmp_path / "c", 11, connection="traci")
    _brake_run(lane_drop, zone, merge, hierarchy, tmp_path / "d", 12)
    for name in ("steps.csv", "interactions.csv"):
        a = (tmp_path / "a" / name).read_bytes()
        assert a == (tmp_path / "b" / name).read_bytes()
        assert a == (tmp_path / "c" / name).read_bytes()  # libsumo and traci agree
    other_seed = (tmp_path / "d" / "steps.csv").read_bytes()
    assert (tmp_path / "a" / "steps.csv").read_bytes() != other_seed
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == sorted(RUN_FILES)


def test_sumo_failing_mid_run_leaves_no_files_and_a_clear_error(
    tmp_path: Path, lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import libsumo

    real = libsumo.simulationStep
    calls = {"n": 0}

    def failing(*args: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == 15:
            raise libsumo.TraCIException("injected failure")
        return real(*args)

    monkeypatch.setattr(libsumo, "simulationStep", failing)
    out = tmp_path / "run"
    with pytest.raises(SumoError, match=r"step from t = 7\.00 s: injected failure"):
        _brake_run(lane_drop, zone, merge, hierarchy, out, 11)
    assert not out.exists() or list(out.iterdir()) == []
    monkeypatch.setattr(libsumo, "simulationStep", real)
    res = _brake_run(lane_drop, zone, merge, hierarchy, out, 11)  # SUMO was closed: runs again
    assert len(res.interactions) == 2


def _dense_replay(lane_drop: LaneDrop, zone: Any, merge: Any, clearance: float) -> Any:
    """Eight recorded pairs (constant speed) inserted into traffic on both lanes."""
    specs = []
    for j in range(8):
        s1, s2 = -20.0 + 1.5 * (j % 3), -18.0 - 1.5 * (j % 2)
        state = start_state(merge, s1, s2, 6.0, 6.0)
        states = np.array([state] * 4)
        actions = np.zeros((3, 2), dtype=int)
        specs.append(recorded_pair(merge, states, actions, f"p{j}", zone, 20.0 + 9.0 * j))

    def factory(pid: str, spec: Any) -> PairControl:
        return PairControl(ConstantController(4), ConstantController(2))  # keep lane and speed

    return simulate(lane_drop.args(seed=4, both=True), frame=zone, merge=merge,
                    factory=factory, settings=CoSimSettings(replay_clearance=clearance), seed=4,
                    out_dir=None, pairs=specs)  # fmt: skip


def _conflicts_at_insertion(result: Any, merge: Any) -> int:
    """(background car, pair car) in one lane band closer than the clearance at step 0."""
    cfg = merge.config
    cols = step_columns(result.n_levels)
    rows = [dict(zip(cols, r)) for r in result.step_rows]
    n = 0
    for d in result.interactions:
        first = [r for r in rows if r["interaction_id"] == d["interaction_id"]]
        t0 = min(r["time"] for r in first)
        at0 = [r for r in first if r["time"] == t0]
        cars = [r for r in at0 if r["role"] in ("merger", "target")]
        for nb in (r for r in at0 if r["role"] == "background-neighbour"):
            for car in cars:
                if abs(nb["lat"] - car["lat"]) >= cfg.car_width + 0.3:
                    continue
                behind = nb["s"] < car["s"]
                front, rear = (car, nb) if behind else (nb, car)
                length = cfg.car_length if behind else CAR_LENGTH  # the front car's
                gap = front["s"] - length - rear["s"]
                v_rear = nb["speed"] if behind else car["speed"]
                n += gap < 2.5 + 1.0 * v_rear - 1e-6
    return n


def test_replay_clears_background_cars_too_close_to_an_inserted_pair(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    kept = _dense_replay(lane_drop, zone, merge, 0.0)
    cleared = _dense_replay(lane_drop, zone, merge, 1.0)
    assert all(d["cleared_vehicles"] == "" for d in kept.interactions)
    removed = [v for d in cleared.interactions for v in d["cleared_vehicles"].split(";") if v]
    assert removed, "the dense fixture should put some pairs next to background cars"
    cols = step_columns(cleared.n_levels)
    rows = [dict(zip(cols, r)) for r in cleared.step_rows]
    for d in cleared.interactions:  # gone from the network from the pair's insertion on
        ids = set(d["cleared_vehicles"].split(";")) - {""}
        assert not {r["vehicle_id"] for r in rows if r["time"] >= d["start_time"]} & ids
    assert _conflicts_at_insertion(kept, merge) > 0  # the check below can fail
    assert _conflicts_at_insertion(cleared, merge) == 0
    with pytest.raises(ValueError, match="replay_clearance"):
        CoSimSettings(replay_clearance=-1.0)


def test_replay_places_a_merger_in_the_middle_of_its_lane_change(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    """grid state -> SUMO car: a recorded merger between the lanes starts exactly there."""
    cfg = merge.config
    specs = []
    for j, y1 in enumerate((1, 2)):  # lateral cells between the ending and the target lane
        s, _ = merge.grid.encode(-18.0, y1 * cfg.dy1, -21.0 - 6.0 * j, 3.0, 3.0)
        states = np.array([int(s)] * 3)
        actions = np.zeros((2, 2), dtype=np.int64)
        specs.append(recorded_pair(merge, states, actions, f"mid{j}", zone, 12.0 + 9.0 * j))

    def factory(pid: str, spec: Any) -> PairControl:
        return PairControl(ConstantController(0), ConstantController(0))

    res = simulate(lane_drop.args(seed=1), frame=zone, merge=merge, factory=factory,
                   settings=CoSimSettings(replay_clearance=0.0), seed=1, out_dir=None,
                   pairs=specs)  # fmt: skip
    for spec in specs:
        first = pair_rows(res, spec.interaction_id, "merger")[0]
        assert first["time"] == spec.start_time
        assert first["state"] == int(spec.record.states[0])  # the recorded lateral cell
        s_rec, lat_rec = zone.to_merge_frame(spec.merger.x, spec.merger.y)[:2]
        assert abs(first["lat"] - lat_rec) < 1e-6 and abs(first["s"] - s_rec) < 1e-6
        assert abs(first["speed"] - spec.merger.speed) < 1e-9
