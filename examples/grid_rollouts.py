"""How often a model's pairs collide on the grid alone, by level rule (no SUMO, no safety layer).

Usage: ``python examples/grid_rollouts.py MODEL.json RUN_DIR [RUN_DIR ...] [--levels RULES]
[--reps N] [--seed S] [--level-switch P]``

Every interaction of the runs (``qlk-sumo simulate --mode live`` output, any driver) gives
its start state: the merger's grid state at take-over. From each start the model's own
pair (``bridge.sim.drivers.make_factory``: its controllers and the observer's level
beliefs, updated as in a live run) drives on the grid, ``next_state[s, a1, a2]``, until a
terminal state or ``--max-steps``. Per level rule (``--levels``, comma-separated, default
``online,belief,common,prior``) it prints the share of rollouts that end in a collision
state (``MergeGame.collision``) and the acting levels of the step into it. The same start
states and generator seed for every rule. ``--level-switch`` is the observers' probability
that the other car's level changes between steps (``make_factory(level_switch=)``).
"""

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from bridge.sim.drivers import Observation, load_driver_model, make_factory

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("model", type=Path)
ap.add_argument("runs", type=Path, nargs="+")
ap.add_argument("--levels", default="online,belief,common,prior")
ap.add_argument("--reps", type=int, default=2, help="rollouts per start state")
ap.add_argument("--seed", type=int, default=1)
ap.add_argument("--max-steps", type=int, default=120)
ap.add_argument("--level-switch", type=float, default=0.0)
args = ap.parse_args()
dm = load_driver_model(args.model, backend="fast")
if dm.hierarchy is None:
    raise SystemExit(f"{args.model}: a {dm.algorithm} model has no level rule")
game, collision = dm.merge.game, dm.merge.collision
starts = []
for run in args.runs:
    steps = pd.read_csv(run / "steps.csv", usecols=["interaction_id", "role", "state", "time"])
    first = steps[steps.role == "merger"].sort_values("time").groupby("interaction_id").first()
    starts += [int(s) for s in first.state if s >= 0 and not game.terminal[int(s)]]
print(f"{args.model} ({dm.algorithm}): {len(starts)} start states x {args.reps}")
for rule in args.levels.split(","):
    factory = make_factory(dm, levels=rule, seed=args.seed, level_switch=args.level_switch)
    rng = np.random.default_rng(args.seed)
    crashes: Counter[tuple[int, int]] = Counter()
    n = 0
    for rep in range(args.reps):
        for i, s in enumerate(starts):
            pair, n = factory(f"r{rep}_{i}", None), n + 1
            for t in range(args.max_steps):
                if game.terminal[s]:
                    break
                obs = Observation.from_beliefs(t, s, (0.0,) * 5, pair.beliefs)
                a1, a2 = pair.merger.choose(obs, rng), pair.target.choose(obs, rng)
                levels = (pair.merger.acting_level(obs), pair.target.acting_level(obs))
                pair.beliefs[0].update(s, a1)
                pair.beliefs[1].update(s, a2)
                s = int(game.next_state[s, a1, a2])
                if collision[s]:
                    crashes[levels] += 1
                    break
    total = sum(crashes.values())
    at = ", ".join(f"{k}: {v}" for k, v in sorted(crashes.items()))
    print(f"{rule}: {total} of {n} rollouts collide ({total / max(n, 1):.4f}); acting levels {at}")
