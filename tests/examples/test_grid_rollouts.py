from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from tests.bridge.sim.conftest import write_model

ROOT = Path(__file__).resolve().parents[2]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(ROOT / "examples" / "grid_rollouts.py"), *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip


def test_grid_rollouts_count_the_collisions_of_each_level_rule(tmp_path: Path) -> None:
    from bridge.sim.drivers import Observation, load_driver_model, make_factory

    w = [[0.8, -0.5, -0.7], [0.6, 0.1, -0.2]]
    path = write_model(tmp_path / "m.json", crash_feature=False, weights=w)
    dm = load_driver_model(path)
    grid = dm.merge.grid
    starts = [int(grid.encode(x1, 0.0, x2, 3.0, 3.0)[0])
              for x1, x2 in ((-12.0, -9.0), (-10.5, -10.5), (-6.0, -9.0))]  # fmt: skip
    run = tmp_path / "run"
    run.mkdir()
    rows = ["interaction_id,role,state,time"]
    for i, s in enumerate(starts):  # a later row of each interaction must not count
        rows += [f"p{i},merger,{s},{i}.0", f"p{i},target,{s},{i}.0", f"p{i},merger,0,{i}.5"]
    (run / "steps.csv").write_text("\n".join(rows) + "\n")
    proc = _run(str(path), str(run), "--levels", "online,belief,common", "--reps", "20")
    assert proc.returncode == 0, proc.stderr
    assert "3 start states x 20" in proc.stdout
    got = dict(re.findall(r"^(\w+): (\d+) of 60 rollouts collide", proc.stdout, re.M))
    assert set(got) == {"online", "belief", "common"}
    assert _run(str(path), str(run), "--levels", "online,belief,common",
                "--reps", "20").stdout == proc.stdout  # fmt: skip  # same seed, same figures
    switching = _run(str(path), str(run), "--levels", "belief", "--reps", "20",
                     "--level-switch", "0.5")  # fmt: skip
    assert switching.returncode == 0, switching.stderr
    assert re.search(r"^belief: \d+ of 60 rollouts collide", switching.stdout, re.M)
    # common: both cars at fixed levels, so the count is that of fixed-level drivers
    fixed, rng = 0, np.random.default_rng(1)
    factory = make_factory(dm, levels="common", seed=1)
    game, collision = dm.merge.game, dm.merge.collision
    for rep in range(20):
        for i, s in enumerate(starts):
            pair = factory(f"r{rep}_{i}", None)
            for t in range(120):
                if game.terminal[s]:
                    break
                obs = Observation(t, s, (0.0,) * 5, (0, 0), ((), ()))
                a1, a2 = pair.merger.choose(obs, rng), pair.target.choose(obs, rng)
                s = int(game.next_state[s, a1, a2])
                if collision[s]:
                    fixed += 1
                    break
    assert int(got["common"]) == fixed > 0
    lf = write_model(tmp_path / "lf.json", crash_feature=False, weights=w, algorithm="lf")
    bad = _run(str(lf), str(run))
    assert bad.returncode != 0 and "no level rule" in bad.stderr
