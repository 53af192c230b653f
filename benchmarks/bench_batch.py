"""Batch throughput: runs per minute with 1 and 2 worker processes (target: 2 workers >= 1.8x).

Each run is a real per-run workload of the co-simulation batch, executed through
:func:`bridge.pipeline.batch.run_batch` exactly as ``qlk-sumo batch`` does (fresh ``spawn``
worker per run, per-run logs, atomic run folders, table collection): building a run's
controllers means solving the learned model's ql-k hierarchy (levels 0-2, both cars) on the
merge game (numpy reference backend), here on a 10 x 4 x 10 x 5 x 5 grid with fixed weights,
followed by a policy-table rollout. Throughput includes the process start-up of every run.
The runner gives each worker ``cpu_count // workers`` BLAS/OpenMP/numba threads (2 threads with
1 worker, 1 thread each with 2 workers on this machine). The machine is shared: run it when the
other core is idle, or the 2-worker figure measures the other load.

``python benchmarks/bench_batch.py`` prints the rows; ``run()`` returns them for
``python -m benchmarks``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bridge.pipeline.batch import RunSpec, make_grid, run_batch

N_RUNS = 8
TARGET = 1.8


def hierarchy_job(spec: RunSpec, out: Path) -> None:
    """One batch run: solve the ql-k hierarchy and roll both cars' level-2 policies out."""
    from qlk.games import make_game
    from qlk.hierarchy import QLKSettings, solve_hierarchy

    merge = make_game("merge", n_x1=10, n_x2=10, x1_min=-12.0, x2_min=-12.0)
    game = merge.game
    rng = np.random.default_rng(spec.seed)
    theta = np.abs(rng.normal(size=game.n_weights))
    h = solve_hierarchy(game, theta, QLKSettings(levels=(0, 1, 2)), gradients=False)
    pi = [h.pi[i][2] for i in range(game.n_agents)]
    s = int(rng.integers(game.n_states))
    rows = []
    for t in range(40):
        if game.terminal[s]:
            break
        a = [int(rng.choice(len(p[s]), p=p[s])) for p in pi]
        s = int(game.next_state[(s, *a)])
        rows.append(f"{t},{s},{a[0]},{a[1]}")
    (out / "rollout.csv").write_text("step,state,a1,a2\n" + "\n".join(rows) + "\n")


def _throughput(workers: int, specs: tuple[RunSpec, ...]) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run_batch(specs, f"{__name__}:hierarchy_job" if __name__ != "__main__"
                            else "benchmarks.bench_batch:hierarchy_job",
                            tmp, workers=workers, progress=False)
        wall = time.perf_counter() - t0
    if summary.failed:
        raise RuntimeError(f"benchmark runs failed: {summary.failed}")
    return len(specs) / wall * 60.0


def run() -> list[dict[str, object]]:
    """Measure runs/min with 1 and 2 workers; rows ``name, value, unit, target``."""
    specs = make_grid(seeds=range(N_RUNS), scenarios=["bench"], models=["qlk"], demand=[1.0])
    one = _throughput(1, specs)
    two = _throughput(2, specs)
    return [
        {"name": "batch throughput, 1 worker", "value": round(one, 2), "unit": "runs/min",
         "target": ""},
        {"name": "batch throughput, 2 workers", "value": round(two, 2), "unit": "runs/min",
         "target": ""},
        {"name": "batch speed-up 2 vs 1 workers", "value": round(two / one, 3), "unit": "x",
         "target": f">= {TARGET}"},
    ]


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    for row in run():
        print(f"{row['name']:<34} {row['value']:>8} {row['unit']:<9} {row['target']}")
