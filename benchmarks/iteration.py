"""Benchmark tasks of one learner iteration: against the pinned baseline, its profile, memory.

Each runs in its own process (``python -m benchmarks.tasks NAME ...``, see
:mod:`benchmarks.tasks`):

* :func:`baseline`: one learner iteration (a warm-started objective + adjoint gradient at
  the next weights of a learner run) with ``qlk`` and with the pinned solver
  (:mod:`benchmarks.baseline`), alternately in this process; the ratio and the largest
  differences of their results.
* :func:`profile`: where the time of one learner iteration goes (value passes, policies,
  level posterior, adjoint gradient and its parts, the rest), for both implementations.
* :func:`memory`: one cold objective + gradient on a given grid (e.g. 4,000,000 states),
  its peak RSS and the bytes of the largest arrays alive after it.
"""

from __future__ import annotations

import resource
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from benchmarks.baseline import ensure_baseline
from benchmarks.setup import TRUE_THETA, problem, settings, warm_up

GIB = 2**30
INIT_SEED = 7


def _maxrss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux


def _objectives() -> dict[str, Callable[..., Any]]:
    """``{"new": qlk's objective, "baseline": the pinned solver's}``."""
    ensure_baseline()
    from benchmarks._baseline.objective import objective as base_objective
    from qlk.objective import objective

    return {"new": objective, "baseline": base_objective}


def _warm_up_baseline() -> None:
    """Load (or compile) the baseline's kernels on the small game, outside every timing."""
    ensure_baseline()
    from benchmarks._baseline.objective import objective
    from qlk.demonstration import sample_demonstration
    from qlk.games.merge import make_merge_game, small_merge_config
    from qlk.hierarchy import solve_hierarchy
    from qlk.synth import random_initial_state

    mg = make_merge_game(small_merge_config())
    truth = solve_hierarchy(mg.game, TRUE_THETA, settings("fast"), gradients=False)
    rng = np.random.default_rng(0)
    demo = sample_demonstration(
        mg.game, truth, (1, 1), start=random_initial_state(mg, rng), max_steps=5, rng=rng
    )
    objective(mg.game, TRUE_THETA, [demo], settings("fast"))


def _learner_thetas(game: Any, demos: Any, iters: int) -> np.ndarray:
    """The weights of a gd learner run of ``iters`` iterations (``[iters + 1, W]``)."""
    from qlk.learner import fit_qlk

    fit = fit_qlk(
        game, demos, settings("fast"), rng=np.random.default_rng(INIT_SEED), max_iter=iters,
        tol_grad=0.0, tol_obj=0.0,
    )  # fmt: skip
    return np.asarray(fit.history.weights)


def _paired_setup(n_x: int, iters: int) -> tuple[Any, Any, Any, list[Any], dict[str, Any]]:
    """Both implementations' kernels loaded, the problem, a learner run's weights, the objectives.

    Returns:
        ``(settings, merge game, demonstrations, thetas, {"new": ..., "baseline": ...})``.
    """
    warm_up()
    _warm_up_baseline()
    mg, demos = problem(n_x)
    return settings("fast"), mg, demos, _learner_thetas(mg.game, demos, iters), _objectives()


def baseline(n_x: int, iters: int) -> dict[str, Any]:
    """Learner iterations with ``qlk`` and with the baseline, paired, in this process.

    The weights of a learner run (``qlk``) are evaluated by both implementations in turn
    (alternating which goes first), each warm-started from its own previous solve, as a
    learner iteration is. ``speedup`` is the median of the paired ratios baseline / new
    (the two evaluations of one iteration run back to back, so the machine's other
    tenants slow both alike); ``cold_speedup`` the same for the first, cold evaluation.
    """
    s, mg, demos, thetas, fns = _paired_setup(n_x, iters)
    warm: dict[str, Any] = {"new": None, "baseline": None}
    secs: dict[str, list[float]] = {"new": [], "baseline": []}
    value_diff = grad_diff = 0.0
    for j, theta in enumerate(thetas):
        res = {}
        for name in ("new", "baseline") if j % 2 == 0 else ("baseline", "new"):
            t = time.perf_counter()
            res[name] = fns[name](mg.game, theta, demos, s, warm=warm[name], validate=False)
            secs[name].append(time.perf_counter() - t)
            warm[name] = res[name].hierarchy
        value_diff = max(value_diff, abs(res["new"].value - res["baseline"].value))
        grad_diff = max(grad_diff, float(np.max(np.abs(res["new"].grad - res["baseline"].grad))))
    paired = np.array(secs["baseline"][1:]) / np.array(secs["new"][1:])
    return {
        "n_states": mg.game.n_states, "iterations": len(thetas) - 1,
        "seconds_new": secs["new"], "seconds_baseline": secs["baseline"],
        "median_new": float(np.median(secs["new"][1:])),
        "median_baseline": float(np.median(secs["baseline"][1:])),
        "speedup": float(np.median(paired)),
        "cold_speedup": secs["baseline"][0] / secs["new"][0],
        "value_diff": value_diff, "grad_diff": grad_diff,
        "grad_max_abs": float(np.max(np.abs(res["new"].grad))),
        "peak_memory_gib": _maxrss_gib(),
    }  # fmt: skip


PROFILE_PARTS: dict[str, list[tuple[str, str, str]]] = {
    "new": [
        ("qlk.backends.fast", "wave_value", "value pass"),
        ("qlk.backends._pair", "wave_value_pair", "value pass"),
        ("qlk.backends._kernels", "value_residual_at", "value pass"),
        ("qlk.backends.fast", "_jacobi_values", "value pass"),
        ("qlk.backends.policy", "quantal_policy", "policy (softmax)"),
        ("qlk.backends.policy", "reflex_level", "policy (softmax)"),
        ("qlk.objective", "level_posterior", "level posterior"),
        ("qlk.objective", "adjoint_gradient", "gradient (adjoint)"),
        ("qlk.adjoint", "_sources", "  sources"),
        ("qlk.backends._adjoint", "wave_adjoint", "  adjoint pass"),
        ("qlk.backends._adjoint", "push_adjoint", "  adjoint pass"),
        ("qlk.adjoint", "push_adjoint_pair", "  adjoint pass (with the softmax adjoint)"),
        ("qlk.backends._kernels", "backup", "  backup (dV/dQ)"),
        ("qlk.backends._adjoint", "pi_adjoint", "  policy adjoint"),
        ("qlk.backends._adjoint", "softmax_adjoint", "  softmax adjoint"),
        ("qlk.backends._adjoint", "gather_rows", "  gathers to solve order"),
    ],
}
"""Per implementation: ``(module, function, part)``; parts starting with spaces are inside
the gradient. Every other second of an iteration is "other" (allocation, copies, Python)."""
PROFILE_PARTS["baseline"] = [
    (m.replace("qlk.", "benchmarks._baseline.", 1), f, p) for m, f, p in PROFILE_PARTS["new"]
]


@contextmanager
def _timers(parts: list[tuple[str, str, str]], acc: dict[str, float]) -> Iterator[None]:
    """Wrap each ``module.function`` of ``parts`` to add its seconds to ``acc[part]``."""
    saved = []
    for mod_name, fn, part in parts:
        try:
            __import__(mod_name)
        except ImportError:
            continue  # a module the implementation does not have
        mod = sys.modules[mod_name]
        f = getattr(mod, fn, None)
        if f is None:
            continue

        def timed(*a: Any, _f: Callable[..., Any] = f, _p: str = part, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return _f(*a, **k)
            finally:
                acc[_p] += time.perf_counter() - t

        saved.append((mod, fn, f))
        setattr(mod, fn, timed)
    try:
        yield
    finally:
        for mod, fn, f in saved:
            setattr(mod, fn, f)


def profile(n_x: int, iters: int) -> dict[str, Any]:
    """Seconds per part of one learner iteration (median over ``iters``), both implementations.

    The iterations evaluate the weights of a learner run, warm-started, as :func:`baseline`;
    the two implementations alternate. ``other`` is the iteration's time outside the parts.
    """
    s, mg, demos, thetas, fns = _paired_setup(n_x, iters)
    warm: dict[str, Any] = {"new": None, "baseline": None}
    rows: dict[str, list[dict[str, float]]] = {"new": [], "baseline": []}
    for j, theta in enumerate(thetas):
        for name in ("new", "baseline") if j % 2 == 0 else ("baseline", "new"):
            acc: dict[str, float] = defaultdict(float)
            with _timers(PROFILE_PARTS[name], acc):
                t = time.perf_counter()
                res = fns[name](mg.game, theta, demos, s, warm=warm[name], validate=False)
                total = time.perf_counter() - t
            warm[name] = res.hierarchy
            top = sum(v for k, v in acc.items() if not k.startswith(" "))
            if j > 0:
                rows[name].append({**acc, "other": total - top, "total": total})
    out: dict[str, Any] = {"n_states": mg.game.n_states, "iterations": len(thetas) - 1}
    for name, rs in rows.items():
        keys = list(dict.fromkeys(k for r in rs for k in r))
        out[name] = {k: float(np.median([r.get(k, 0.0) for r in rs])) for k in keys}
    return out


def memory(n_x: int, n_v: int = 5, n_acc: int = 5) -> dict[str, Any]:
    """One cold objective + adjoint gradient: seconds, peak RSS and the largest arrays."""
    from qlk.objective import objective

    warm_up()
    t = time.perf_counter()
    mg, demos = problem(n_x, n_acc, n_v)
    t_problem = time.perf_counter() - t
    rss_problem = _maxrss_gib()
    t = time.perf_counter()
    res = objective(mg.game, TRUE_THETA * 0.5, demos, settings("fast"))
    t_eval = time.perf_counter() - t
    return {
        "n_states": mg.game.n_states, "n_joint_actions": int(np.prod(mg.game.n_actions)),
        "seconds_problem": t_problem, "seconds_eval": t_eval,
        "peak_memory_gib_problem": rss_problem, "peak_memory_gib": _maxrss_gib(),
        "value": res.value, "arrays_gib": _breakdown(mg.game, res.hierarchy),
    }  # fmt: skip


def _breakdown(game: Any, hier: Any) -> dict[str, float]:
    """GiB of the arrays alive after an evaluation, by owner (distinct buffers counted once)."""
    from qlk.backends._dependency_order import _CACHE
    from qlk.backends._workspace import _pool
    from qlk.hierarchy import prepare_game

    seen: set[int] = set()

    def size(*arrays: Any) -> float:
        tot = 0
        for a in arrays:
            if isinstance(a, np.ndarray):
                base = a if a.base is None else a.base
                if isinstance(base, np.ndarray) and id(base) not in seen:
                    seen.add(id(base))
                    tot += base.nbytes
        return tot / GIB

    prep = prepare_game(game)
    cached = [v for _, val in _CACHE.values() for v in _arrays(val)]
    return {
        "game": size(game.next_state, game.terminal, *game.features),
        "prepared": size(*prep.next_state, *prep.reflex_next, prep.cont,
                         *prep._dreward.values()),
        "orderings": size(*cached),
        "hierarchy": size(*(a for rows in (hier.q, hier.pi) for r in rows for a in r),
                          *_arrays(hier.parts)),
        "scratch": size(*_pool().values()),
    }  # fmt: skip


def _arrays(obj: Any) -> Iterator[np.ndarray]:
    """The arrays held by ``obj`` (an array, a tuple, list or dict of them, or a dataclass)."""
    if isinstance(obj, np.ndarray):
        yield obj
    elif isinstance(obj, tuple | list):
        for x in obj:
            yield from _arrays(x)
    elif isinstance(obj, dict):
        for x in obj.values():
            yield from _arrays(x)
    elif hasattr(obj, "__dataclass_fields__"):
        for name in obj.__dataclass_fields__:
            yield from _arrays(getattr(obj, name))


TASKS: dict[str, Callable[..., dict[str, Any]]] = {
    "baseline": baseline,
    "profile": profile,
    "memory": memory,
}
