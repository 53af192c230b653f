"""Co-simulation bridge: controlled vs uncontrolled SUMO speed, and per-step controller cost.

On the shipped DR_CHN_Merging_ZS scenario (libsumo, step 0.5 s, seed 1), the same
simulated time is run twice per repetition, in alternation:

* uncontrolled: SUMO drives every car (``SumoConnection.step`` only);
* controlled: ``bridge.sim.engine.run_cosim`` in live mode: every merge pair that forms at
  the lane drop is taken over by ql-k drivers (levels online, sampled actions, posterior
  logged) of a solved merge game (30 x 4 x 30 x 3 x 3 grid, the last 42 m of the ending
  lane), rows collected in memory.

Reported: steps/s of each (median of the repetitions), their ratio (target >= 0.8), and
the cost of one controlled pair-step (``_control_pair``: reading both cars and their
neighbours, merge-frame and grid mapping, collision check, both controllers, posterior
update, applying speed and lateral commands), median and 95th percentile (target < 1 ms).

``python benchmarks/bench_bridge.py`` prints the rows; ``run()`` returns them for
``python -m benchmarks``.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

DURATION = 600.0  # [s] simulated time per run (the default live duration)
REPEATS = 3
SEED = 1
TARGET_RATIO = 0.8
TARGET_STEP_MS = 1.0


def _setup() -> tuple[Any, Any, Any, list[str]]:
    import sumo_scenarios
    from bridge.sim.jobs import scenario_sumo_args
    from qlk.games import make_game
    from qlk.hierarchy import QLKSettings, solve_hierarchy

    zone = sumo_scenarios.get().merge_zone()
    merge = make_game(
        "merge-small", n_x1=30, n_x2=30, x1_min=-42.0, x2_min=-42.0,
        lane_width=round(zone.lane_offset, 3),
    )  # fmt: skip
    backend = "fast"
    try:
        settings = QLKSettings(levels=(0, 1, 2), rationality=5.0, backend=backend)
    except ValueError:
        settings = QLKSettings(levels=(0, 1, 2), rationality=5.0)
    h = solve_hierarchy(merge.game, [1.0, -1.0, 2.0, 1.0, -1.0, 2.0], settings, gradients=False)
    return zone, merge, h, scenario_sumo_args(seed=SEED)


def _uncontrolled(args: list[str], n_steps: int) -> float:
    from bridge.sim.engine import open_sumo

    with open_sumo(args) as conn:
        t0 = time.perf_counter()
        for _ in range(n_steps):
            conn.step()
        return n_steps / (time.perf_counter() - t0)


def _controlled(
    zone: Any, merge: Any, h: Any, args: list[str]
) -> tuple[float, list[float], int, float]:
    import bridge.sim.engine as cosim
    import bridge.sim.engine._cosim_engine as loop
    from bridge.sim.drivers import LevelBelief, QlkController
    from bridge.sim.engine import open_sumo

    def factory(pid: str, spec: Any) -> cosim.PairControl:
        beliefs = (LevelBelief(h.pi[0]), LevelBelief(h.pi[1]))
        return cosim.PairControl(
            QlkController(h.pi[0], car=1, level=1, levels="online"),
            QlkController(h.pi[1], car=2, level=1, levels="online"),
            beliefs, (None, None), "online",
        )  # fmt: skip

    costs: list[float] = []
    real = loop.step_pair

    def timed(*a: Any, **k: Any) -> Any:
        t = time.perf_counter()
        out = real(*a, **k)
        costs.append(time.perf_counter() - t)
        return out

    loop.step_pair = timed  # type: ignore[assignment]
    step_time = [0.0]
    try:
        settings = cosim.CoSimSettings(mode="live", end_time=DURATION)
        with open_sumo(args) as conn:
            real_step = conn.step

            def timed_step() -> float:
                t = time.perf_counter()
                out = real_step()
                step_time[0] += time.perf_counter() - t
                return out

            conn.step = timed_step  # type: ignore[method-assign]
            t0 = time.perf_counter()
            res = cosim.run_cosim(conn, zone, merge, factory=factory, settings=settings,
                                  rng=np.random.default_rng(SEED), n_levels=3)  # fmt: skip
            wall = time.perf_counter() - t0
    finally:
        loop.step_pair = real  # type: ignore[assignment]
    return res.n_steps / wall, costs, len(res.interactions), step_time[0] / wall


def run() -> list[dict[str, object]]:
    """Measure; rows ``name, value, unit, target``."""
    zone, merge, h, args = _setup()
    n_steps = int(round(DURATION / merge.config.step))
    unc, con, costs, pairs, share = [], [], [], 0, []
    for _ in range(REPEATS):
        unc.append(_uncontrolled(args, n_steps))
        sps, c, pairs, sh = _controlled(zone, merge, h, args)
        con.append(sps)
        costs.extend(c)
        share.append(sh)
    u, c_med = statistics.median(unc), statistics.median(con)
    ms = np.array(costs) * 1e3
    return [
        {"name": "bridge: uncontrolled SUMO", "value": round(u, 1), "unit": "steps/s",
         "target": ""},
        {"name": f"bridge: live control ({pairs} pairs)", "value": round(c_med, 1),
         "unit": "steps/s", "target": ""},
        {"name": "bridge: controlled / uncontrolled", "value": round(c_med / u, 3), "unit": "x",
         "target": f">= {TARGET_RATIO}"},
        {"name": "bridge: pair-step cost, median", "value": round(float(np.median(ms)), 3),
         "unit": "ms", "target": f"< {TARGET_STEP_MS}"},
        {"name": "bridge: pair-step cost, p95", "value": round(float(np.percentile(ms, 95)), 3),
         "unit": "ms", "target": ""},
        {"name": "bridge: SUMO's share of controlled run", "value":
         round(statistics.median(share), 3), "unit": "", "target": ""},
    ]  # fmt: skip


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    for row in run():
        print(f"{row['name']:<40} {row['value']:>9} {row['unit']:<8} {row['target']}")
