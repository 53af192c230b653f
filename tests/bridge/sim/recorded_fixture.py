"""Test fixture: an extraction directory (bridge.data layout) of synthetic ql-k interactions."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from qlk.demonstration import sample_demonstration

STARTS = [(-21.0, -19.5), (-19.5, -21.0), (-21.0, -16.5), (-18.0, -21.0)]


def write_recorded(directory: Path, merge: Any, hierarchy: Any, *, seed: int = 2) -> list[Any]:
    """Sample ql-k demonstrations and write interactions.csv / trajectories.csv / extract.json."""
    rng = np.random.default_rng(seed)
    cfg = merge.config
    demos = []
    for j, (s1, s2) in enumerate(STARTS):
        start, _ = merge.grid.encode(s1, 0.0, s2, 3.0, 3.0)
        demos.append(sample_demonstration(merge.game, hierarchy, ((j + 1) % 3, j % 3),
                                          start=int(start), max_steps=20, rng=rng))
    directory.mkdir(parents=True, exist_ok=True)
    inter = ["interaction_id,split,source,case_id,car1_track_id,car2_track_id,car1_role,"
             "car2_role,car1_decision,car2_decision,merge_time,start_time,end_time,n_steps,"
             "exact_share,on_path_share,snap_error_cells"]
    traj = ["interaction_id,step,time,car,track_id,x,y,s,lat,v,a,lane,state,observed_state,"
            "action,grid_x,grid_lat,grid_v,exact,on_path"]
    for j, demo in enumerate(demos):
        x1, lat1, x2, v1, v2 = merge.grid.decode(demo.states)
        ahead = x1[-1] > x2[-1]
        dec1, dec2 = ("merge-ahead", "yield") if ahead else ("merge-behind", "not-yield")
        t0 = 100.0 + 20.0 * j
        n = demo.n_steps + 1
        inter.append(f"{j},test,synthetic,0,{10 + j},{20 + j},merger,target,{dec1},{dec2},"
                     f"{t0},{t0},{t0 + 0.5 * (n - 1)},{n - 1},1.0,1.0,0.0")
        for t in range(n):
            for car, s, lat, v in ((1, x1, lat1, v1), (2, x2, np.full(n, cfg.lane_width), v2)):
                act = "" if t == n - 1 else str(int(demo.actions[t, car - 1]))
                traj.append(f"{j},{t},{t0 + 0.5 * t},{car},{10 * car + j},0,0,{s[t]},{lat[t]},"
                            f"{v[t]},0,target,{demo.states[t]},{demo.states[t]},{act},{s[t]},"
                            f"{lat[t]},{v[t]},True,True")
    (directory / "interactions.csv").write_text("\n".join(inter) + "\n")
    (directory / "trajectories.csv").write_text("\n".join(traj) + "\n")
    meta = {"schema_version": 1, "merge_config": {
        f.name: (list(v) if isinstance(v := getattr(cfg, f.name), tuple) else v)
        for f in dataclasses.fields(cfg)}}
    (directory / "extract.json").write_text(json.dumps(meta))
    return demos
