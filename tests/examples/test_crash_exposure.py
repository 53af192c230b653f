from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from tests.bridge.sim.conftest import write_model

ROOT = Path(__file__).resolve().parents[2]


def test_crash_exposure_of_an_lf_model_is_the_leader_against_its_follower(tmp_path: Path) -> None:
    from bridge.sim.drivers import load_driver_model
    from qlk.baselines.lf import merge_leader

    path = write_model(tmp_path / "lf.json", crash_feature=False, algorithm="lf",
                       weights=[[1.0, -1.0, 2.0], [1.0, -1.0, 2.0]])  # fmt: skip
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "crash_exposure.py"), str(path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    got = {m[0]: float(m[1]) for m in re.findall(r"(merger|target) leading \(\d+ states\) ([\d.]+)",
                                                 proc.stdout)}  # fmt: skip
    # the same figure, state by state
    dm = load_driver_model(path)
    game, collision = dm.merge.game, dm.merge.collision
    want: dict[str, list[float]] = {"merger": [], "target": []}
    for s in np.flatnonzero(~game.terminal):
        into = collision[game.next_state[s]]  # [a1, a2]
        if not into.any():
            continue
        x1, _, x2, _, _ = dm.merge.grid.decode(int(s))
        lead = merge_leader(float(x1), float(x2))
        p1 = (dm.leader_pi if lead == 0 else dm.follower_pi)[0][s]
        p2 = (dm.follower_pi if lead == 0 else dm.leader_pi)[1][s]
        want["merger" if lead == 0 else "target"].append(float(p1 @ into @ p2))
    assert set(got) == {"merger", "target"}
    for name, probs in want.items():
        assert abs(got[name] - float(np.mean(probs))) <= 5.1e-5  # printed to 4 decimals
        assert 0.0 < got[name] < 1.0
