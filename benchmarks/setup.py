"""Benchmark problems: merge grids of several sizes, true weights, synthetic demonstrations."""

from __future__ import annotations

import numpy as np

from qlk.demonstration import Demonstration, sample_demonstration
from qlk.games.merge import MergeConfig, MergeGame, make_merge_game, small_merge_config
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.synth import random_initial_state

TRUE_THETA = np.array([1.0, -0.5, 1.0, 1.0, -0.5, 1.0])
"""car1 (progress, comfort, safety), car2 (progress, comfort, safety)."""
LEVELS = (0, 1, 2)
N_DEMOS = 20
MAX_STEPS = 30
SEED = 2021


def merge_config(n_x: int, n_acc: int = 5, n_v: int = 5) -> MergeConfig:
    """The merge grid with ``n_x`` longitudinal cells per car (``n_x = 50``: the paper's).

    States ``n_x * 4 * n_x * n_v * n_v``: 16 -> 25,600, 32 -> 102,400, 50 -> 250,000,
    100 -> 1,000,000 (a finer/longer road: same 1.5 m cells, more of them); ``n_x = 100,
    n_v = 10`` -> 4,000,000 (speed levels of 1.5 m/s up to 13.5 m/s, 0.75 m cells).

    ``n_acc`` (odd) accelerations ``6 j`` m/s^2, ``|j| <= n_acc // 2``, for both cars:
    joint actions ``2 n_acc * n_acc`` (3 -> 18, 5 -> 50 (the paper's), 7 -> 98, 9 -> 162).
    The states stay the same; only the action sets grow (a compute-scaling knob: the
    larger sets are not physically plausible accelerations).
    """
    if n_acc < 1 or n_acc % 2 == 0:
        raise ValueError(f"n_acc: expected an odd number >= 1, got {n_acc}")
    acc = tuple(6.0 * j for j in range(-(n_acc // 2), n_acc // 2 + 1))
    if n_x == 50 and n_acc == 5 and n_v == 5:
        return MergeConfig()
    if n_v == 5:
        v_max, dx = 12.0, 1.5
    else:  # 1.5 m/s per level: the accelerations stay multiples of dv / step = 3 m/s^2
        v_max, dx = 1.5 * (n_v - 1), 0.75
    x_min = -dx * round(0.8 * n_x) if n_x != 50 else MergeConfig().x1_min
    return MergeConfig(
        n_x1=n_x, n_x2=n_x, n_v1=n_v, n_v2=n_v, v_max=v_max, x1_min=x_min, x2_min=x_min,
        accelerations=acc, name=f"merge-{n_x}-a{n_acc}" + (f"-v{n_v}" if n_v != 5 else ""),
    )  # fmt: skip


def settings(backend: str, tol: float = 1e-10, gradient: str = "auto") -> QLKSettings:
    """K = {0, 1, 2}, lambda = 1, lse with temperature 1/lambda.

    ``gradient="auto"`` is the shipped path: the adjoint gradient on the fast backend, the
    forward recursion (eq. 6-7) on the reference.
    """
    return QLKSettings(levels=LEVELS, rationality=1.0, backend=backend, tol=tol,
                       gradient=gradient)  # fmt: skip


def problem(
    n_x: int, n_acc: int = 5, n_v: int = 5
) -> tuple[MergeGame, list[Demonstration]]:
    """The merge game and ``N_DEMOS`` demonstrations of ql-k agents at ``TRUE_THETA``."""
    mg = make_merge_game(merge_config(n_x, n_acc, n_v))
    rng = np.random.default_rng(SEED)
    truth = solve_hierarchy(mg.game, TRUE_THETA, settings("fast"), gradients=False)
    demos = []
    for d in range(N_DEMOS):
        levels = rng.choice(LEVELS, size=2)
        start = random_initial_state(mg, rng)
        demos.append(
            sample_demonstration(
                mg.game, truth, levels, start=start, max_steps=MAX_STEPS, rng=rng, name=f"d{d}"
            )
        )
    return mg, demos


def warm_up() -> None:
    """Load (or compile) the numba kernels on a small game, outside every timing.

    Runs the objective (ordered method, the policy kernels) and one Jacobi solve with and
    without ``dpi_others``; kernels receive read-only views, so these are the only
    specialisations the benchmarks use.
    """
    from qlk.backends import fast, policy
    from qlk.hierarchy import prepare_game
    from qlk.objective import objective

    mg = make_merge_game(small_merge_config())
    game = mg.game
    truth = solve_hierarchy(game, TRUE_THETA, settings("fast"), gradients=True)
    rng = np.random.default_rng(0)
    demo = sample_demonstration(
        game, truth, (1, 1), start=random_initial_state(mg, rng), max_steps=5, rng=rng
    )
    objective(game, TRUE_THETA, [demo], settings("fast"))
    policy.quantal_policy_grad(truth.pi[0][1], truth.dq[0][1], 1.0)
    policy.quantal_policy(truth.q[0][1], 1.0)
    prep = prepare_game(game)
    smooth = settings("fast").smooth.resolve(1.0)
    for dpi in (None, truth.dpi[1][0]):
        fast.solve_level(
            prep.next_state[0], game.rewards(TRUE_THETA)[0], prep.cont, truth.pi[1][0],
            gamma=game.gamma, smooth=smooth, dreward=prep.dreward[0], dpi_others=dpi,
            method="jacobi",
        )  # fmt: skip
