"""Compile the numba kernels once before the tests: ``python -m tests.warm_up``.

numba caches a compiled kernel in ``__pycache__`` next to its source, but on a fresh clone
the cache is empty, and every test process that reaches a kernel before the cache holds it
compiles it again (the tests run on two workers, and many tests start ``qlk-sumo`` processes
with two workers of their own). ``make test`` runs this module beside ruff and mypy, so the
tests find the kernels compiled: one run of the tiny fault-campaign experiment with all three
algorithms (their learners, the ql-k solver and a co-simulation) and, on the other core
meanwhile, the forward-mode gradient on a small merge game. It asserts nothing; the tests do.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _experiment(folder: Path) -> Path:
    from tests.faults.conftest import toml

    path = toml(folder / "warm.toml", folder / "out")
    text = path.read_text().replace('algorithms = ["qlk"]', 'algorithms = ["qlk", "pr2", "lf"]')
    path.write_text(text)
    return path


def _forward_gradient() -> None:
    import numpy as np

    from qlk import QLKSettings, objective, sample_demonstration, solve_hierarchy
    from qlk.games.merge import MergeConfig, make_merge_game

    game = make_merge_game(MergeConfig(n_x1=25, n_x2=25, n_v1=3, n_v2=3,
                                        accelerations=(-12.0, 0.0, 12.0))).game
    rng = np.random.default_rng(0)
    weights = [rng.normal(size=f.shape[1]) for f in game.features]
    theta = np.concatenate(weights)
    hierarchy = solve_hierarchy(game, theta, QLKSettings(backend="fast"))
    demo = sample_demonstration(game, hierarchy, (1, 0), start=0, max_steps=5, rng=rng)
    for mode in ("forward", "adjoint"):
        objective(game, theta, [demo], QLKSettings(backend="fast", gradient=mode))


def main() -> int:
    """Run the warm-up; exit 0 (a failure here is reported by the tests themselves)."""
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="qlk-warm-") as tmp:
        cfg = _experiment(Path(tmp))
        run = subprocess.Popen([sys.executable, "-m", "bridge.cli", "run", str(cfg), "--quiet"],
                               cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:  # meanwhile, on the other core
            _forward_gradient()
        except Exception as exc:  # noqa: BLE001 - the tests report what is broken
            print(f"warm-up: the forward gradient did not run ({exc})", file=sys.stderr)
        run.wait()
    print(f"warm-up: numba kernels compiled in {time.perf_counter() - t:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
