"""How often learned pairs drive into a collision: in the model, and in replays.

Usage: ``python examples/crash_exposure.py MODEL.json [RUN_DIR ...]``

* Model: over the live grid states from which some joint action leads into a collision
  state (``MergeGame.collision``), the mean probability that a ql-k merger and a ql-k or
  ql-(k+1) target (every level the model's drivers act at, ``response_level`` included;
  ql-k and PR2 models; for LF models the leader's policy against the follower's live
  best response to it, with the car ahead leading), or uniform random actions, take such a
  joint action.
* Runs (``qlk-sumo simulate`` output of this model): per pair collision, whether one of the
  pair's logged joint actions led from a collision-free grid state into a collision state
  of the grid (the model's own choice), or not (the crash came from elsewhere).
"""

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from bridge.sim.drivers import load_driver_model

if len(sys.argv) < 2:
    sys.exit(__doc__)
dm = load_driver_model(sys.argv[1], backend="fast")
game, collision = dm.merge.game, dm.merge.collision
into = collision[game.next_state]  # [S, A1, A2]: the joint action enters a collision state
near = np.flatnonzero(~game.terminal & into.any(axis=(1, 2)))
line = [f"{near.size} states one step from a collision; uniform actions enter one with "
        f"{into[near].mean():.4f}"]  # fmt: skip
if dm.hierarchy is not None:
    acting = dm.acting_levels
    for k1, k2 in [(k, k) for k in acting] + [(k, k + 1) for k in acting if k + 1 in acting]:
        p1, p2 = dm.hierarchy.pi[0][k1][near], dm.hierarchy.pi[1][k2][near]
        prob = np.einsum("na,nb,nab->n", p1, p2, into[near].astype(float)).mean()
        line.append(f"ql-{k1} merger and ql-{k2} target {prob:.4f}")
if dm.leader_pi is not None and dm.follower_pi is not None:
    from qlk.baselines.lf import merge_leader

    x1, _, x2, _, _ = dm.merge.grid.decode(near)
    ahead = np.array([merge_leader(float(a), float(b)) for a, b in zip(x1, x2, strict=True)])
    for car, name in ((0, "merger"), (1, "target")):
        idx = near[ahead == car]  # this car leads, the other follows
        p1 = (dm.leader_pi if car == 0 else dm.follower_pi)[0][idx]
        p2 = (dm.follower_pi if car == 0 else dm.leader_pi)[1][idx]
        prob = np.einsum("na,nb,nab->n", p1, p2, into[idx].astype(float)).mean()
        line.append(f"{name} leading ({idx.size} states) {prob:.4f}")
print(f"{sys.argv[1]} ({dm.algorithm}): " + ", ".join(line))
own = other = 0
for run in map(Path, sys.argv[2:]):
    pairs = pd.read_csv(run / "interactions.csv")
    steps = pd.read_csv(run / "steps.csv")
    for iid in pairs.loc[pairs.pair_collision == 1, "interaction_id"]:
        s = steps[(steps.interaction_id == iid) & (steps.controlled == 1)].dropna(
            subset=["action"])
        cars = [s[s.role == r].set_index("time") for r in ("merger", "target")]
        hit = False
        for t in cars[0].index.intersection(cars[1].index):
            state = int(cars[0].loc[t, "state"])
            if state < 0 or collision[state]:
                continue
            a1, a2 = int(cars[0].loc[t, "action"]), int(cars[1].loc[t, "action"])
            hit |= bool(collision[game.next_state[state, a1, a2]])
        own, other = own + hit, other + (not hit)
if len(sys.argv) > 2:
    print(f"pair collisions: {own} by a joint action into a collision state, {other} otherwise")
