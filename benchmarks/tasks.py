"""Benchmark tasks, each run in its own process (``python -m benchmarks.tasks NAME ...``).

Each prints one JSON object on its last stdout line. Peak memory is the process's
``ru_maxrss``, so every task measures only itself.
"""

from __future__ import annotations

import json
import resource
import sys
import time
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from benchmarks import iteration
from benchmarks.setup import TRUE_THETA, problem, settings, warm_up
from qlk.hierarchy import QLKSettings

INIT_SEED = 7


def _maxrss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux


def _timed(f: Callable[[], Any]) -> tuple[float, Any]:
    t = time.perf_counter()
    out = f()
    return time.perf_counter() - t, out


def _init_theta() -> np.ndarray:
    return np.random.default_rng(INIT_SEED).standard_normal(TRUE_THETA.size)


MODES = ("forward", "adjoint")
"""``adjoint``: the shipped path (:func:`qlk.objective.objective` on backend ``fast``, whose
``gradient="auto"`` is the adjoint of :mod:`qlk.adjoint`); ``forward``: the same with
``gradient="forward"`` (the forward recursion, eq. 6-7, carrying ``dq[s, a, w]``)."""


def _settings_for(mode: str) -> QLKSettings:
    """Fast-backend settings of ``mode``."""
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")
    return settings("fast", gradient="forward" if mode == "forward" else "auto")


def fast_eval(n_x: int, repeats: int, mode: str, n_acc: int = 5) -> dict[str, Any]:
    """Cold objective + gradient evaluations with the fast backend (K = {0,1,2}).

    The first evaluation also builds the dependency ordering (its cache is cleared);
    ``seconds_cold`` is the median of the ``repeats - 1`` evaluations after it (each cold:
    no warm start), or the first one if ``repeats == 1``.
    """
    from qlk.objective import objective

    warm_up()
    s = _settings_for(mode)
    t_setup, (mg, demos) = _timed(lambda: problem(n_x, n_acc))
    theta = _init_theta()
    game = mg.game
    from qlk.backends._order import _CACHE

    _CACHE.clear()  # the first evaluation includes building the dependency ordering
    t_first, res = _timed(lambda: objective(game, theta, demos, s))
    times = [t_first]
    for _ in range(repeats - 1):
        t, res = _timed(lambda: objective(game, theta, demos, s))
        times.append(t)
    return {
        "n_states": game.n_states,
        "n_joint_actions": int(np.prod(game.n_actions)),
        "mode": mode,
        "seconds_first": t_first,
        "seconds_cold": float(np.median(times[1:] if repeats > 1 else times)),
        "seconds_setup": t_setup,
        "value": res.value,
        "grad": res.grad.tolist(),
        "sweeps": [list(r) for r in res.hierarchy.sweeps],
        "n_transitions": res.n_transitions,
        "peak_memory_gib": _maxrss_gib(),
    }


def scaling(sizes: list[list[int]], mode: str, rounds: int) -> dict[str, Any]:
    """Cold evaluations of several grids in one process, interleaved round-robin.

    ``sizes`` lists ``[n_x, n_acc]`` pairs. Every problem is built and evaluated once (its
    ordering is built then) before ``rounds`` rounds that evaluate each problem once in
    turn; the medians per problem are therefore taken under the same machine conditions
    (the 2 shared cores of this VM vary by up to ~30% between minutes), and ratios between
    sizes are ratios of runs in the same process.
    """
    from qlk.objective import objective

    warm_up()
    s = _settings_for(mode)
    theta = _init_theta()
    problems = [problem(n_x, n_acc) for n_x, n_acc in sizes]
    for mg, demos in problems:
        objective(mg.game, theta, demos, s)
    times: list[list[float]] = [[] for _ in problems]
    for _ in range(rounds):
        for j, (mg, demos) in enumerate(problems):
            times[j].append(_timed(lambda mg=mg, demos=demos: objective(
                mg.game, theta, demos, s))[0])  # fmt: skip
    return {
        "mode": mode,
        "rows": [
            {
                "n_x": n_x, "n_acc": n_acc, "n_states": mg.game.n_states,
                "n_joint_actions": int(np.prod(mg.game.n_actions)),
                "seconds": t, "seconds_median": float(np.median(t)),
            }
            for (n_x, n_acc), (mg, _), t in zip(sizes, problems, times, strict=True)
        ],
        "peak_memory_gib_all_problems": _maxrss_gib(),
    }  # fmt: skip


def learner(n_x: int, iters: int, mode: str) -> dict[str, Any]:
    """A gradient-ascent learner run (warm starts): seconds per iteration."""
    from qlk.learner import fit_qlk

    warm_up()
    s = _settings_for(mode)
    mg, demos = problem(n_x)
    stamps: list[float] = []
    t0 = time.perf_counter()
    fit = fit_qlk(
        mg.game, demos, s, rng=np.random.default_rng(INIT_SEED),
        max_iter=iters, tol_grad=0.0, tol_obj=0.0,
        callback=lambda rec: stamps.append(time.perf_counter()),
    )  # fmt: skip
    per_iter = np.diff(np.array([t0, *stamps]))
    return {
        "n_states": mg.game.n_states,
        "mode": mode,
        "seconds_per_iteration": per_iter[1:].tolist(),  # [0] is the cold initial evaluation
        "seconds_initial": float(per_iter[0]),
        "median": float(np.median(per_iter[1:])),
        "iterations": len(fit.history) - 1,
        "objective": [float(v) for v in fit.history.objective],
        "peak_memory_gib": _maxrss_gib(),
    }


def level_dynamics(n_x: int, iters: int) -> dict[str, Any]:
    """Cost of the Markov level model (:mod:`qlk.markov_objective`) against fixed levels.

    Shipped path (backend ``fast``, adjoint gradient). Two measurements in this process:

    * ``replay``: the fixed-level learner's weights, iteration by iteration, evaluated by
      both objectives (fixed levels: eq. 2; Markov: the marginal log-likelihood at a learned
      ``rho = 0.1`` with its ``rho`` gradient), each warm-started from its own previous
      solve, in alternating order: the cost of one learner iteration at the same weights;
      ``replay_ratio`` is the median of the paired ratios (the two evaluations of one
      iteration run back to back, so the other tenants of the machine slow both alike),
      ``replay_best_ratio`` the ratio of the fastest evaluations.
    * ``learners``: the fixed-level learner and the joint (weights + ``rho``) learner, each
      run for ``iters`` gd iterations from the same initial weights: seconds per iteration.
    """
    from qlk.learner import fit_qlk
    from qlk.objective import objective

    warm_up()
    s = _settings_for("adjoint")
    mg, demos = problem(n_x)
    runs: dict[str, list[float]] = {}
    for name, switch in (("fixed", 0.0), ("markov", None)):
        stamps: list[float] = []
        t0 = time.perf_counter()
        fit = fit_qlk(
            mg.game, demos, s, rng=np.random.default_rng(INIT_SEED), max_iter=iters,
            tol_grad=0.0, tol_obj=0.0, level_switch=switch,
            callback=lambda rec, st=stamps: st.append(time.perf_counter()),
        )  # fmt: skip
        runs[name] = np.diff(np.array([t0, *stamps]))[1:].tolist()
        if name == "fixed":
            thetas = fit.history.weights
    warm: dict[str, Any] = {"fixed": None, "markov": None}
    replay: dict[str, list[float]] = {"fixed": [], "markov": []}
    for j, theta in enumerate(thetas):
        order = ("fixed", "markov") if j % 2 == 0 else ("markov", "fixed")
        for name in order:
            kw = {} if name == "fixed" else {"level_switch": 0.1, "criterion": "marginal"}
            t, res = _timed(lambda th=theta, n=name, k=kw: objective(
                mg.game, th, demos, s, warm=warm[n], validate=False, **k))
            warm[name] = res.hierarchy
            if j > 0:  # the first is a cold solve
                replay[name].append(t)
    med = {f"{k}_replay_median": float(np.median(v)) for k, v in replay.items()}
    med |= {f"{k}_learner_median": float(np.median(v)) for k, v in runs.items()}
    paired = np.array(replay["markov"]) / np.array(replay["fixed"])
    return {
        "n_states": mg.game.n_states, "n_demos": len(demos),
        "n_transitions": int(sum(d.n_steps for d in demos)), **med,
        "replay_ratio": float(np.median(paired)),  # same weights, back to back
        "replay_best_ratio": min(replay["markov"]) / min(replay["fixed"]),
        "learner_ratio": med["markov_learner_median"] / med["fixed_learner_median"],
        "replay_seconds": replay, "learner_seconds": runs, "peak_memory_gib": _maxrss_gib(),
    }  # fmt: skip


def reference_eval(n_x: int, tol: float) -> dict[str, Any]:
    """Reference and fast cold objective + gradient in the same process (small grid)."""
    from qlk.hierarchy import solve_hierarchy
    from qlk.objective import objective

    warm_up()
    mg, demos = problem(n_x)
    theta = _init_theta()
    out: dict[str, Any] = {"n_states": mg.game.n_states, "tol": tol}
    results = {}
    for name in ("fast", "reference"):
        t, res = _timed(
            lambda name=name: objective(
                mg.game, theta, demos, settings(name, tol=tol, gradient="forward")
            )
        )
        out[f"seconds_{name}"] = t
        out[f"sweeps_{name}"] = [list(r) for r in res.hierarchy.sweeps]
        results[name] = res
    t, adj = _timed(
        lambda: objective(mg.game, theta, demos, settings("fast", tol=tol, gradient="adjoint"))
    )
    out["seconds_adjoint"] = t
    f, r = results["fast"], results["reference"]
    out["value_diff"] = abs(f.value - r.value)
    out["grad_diff"] = float(np.max(np.abs(f.grad - r.grad)))
    out["adjoint_grad_diff"] = float(np.max(np.abs(adj.grad - r.grad)))
    out["grad_max_abs"] = float(np.max(np.abs(r.grad)))
    hf = solve_hierarchy(mg.game, theta, settings("fast", tol=tol))
    hr = r.hierarchy
    diffs = []
    for i in range(mg.game.n_agents):
        for k in range(len(hr.q[i])):
            diffs.append(float(np.max(np.abs(hf.q[i][k] - hr.q[i][k]))))
            diffs.append(float(np.max(np.abs(hf.dq[i][k] - hr.dq[i][k]))))
            diffs.append(float(np.max(np.abs(hf.pi[i][k] - hr.pi[i][k]))))
    out["hierarchy_max_abs_diff"] = max(diffs)
    return out


def reference_estimate(n_x: int, probe_sweeps: int) -> dict[str, Any]:
    """Reference cost at a large grid from measured per-sweep times x its sweep counts.

    The reference is too slow to run to convergence here every time. Per level, its value
    and gradient sweeps are timed over ``probe_sweeps`` sweeps (its own code, stopped by
    ``max_sweeps``), and the number of sweeps it needs is counted with the fast backend's
    ``"jacobi"`` method, which performs the identical iteration with the identical stopping
    rule (the tests check equal sweep counts). The non-solver part of the objective
    (policies, posteriors) is the same code for both backends and is added as measured
    for the fast run (``overhead``). Also checks the fast ordered solution against the
    Jacobi one (max abs difference).
    """
    from qlk.hierarchy import prepare_game, solve_hierarchy

    warm_up()
    mg, _ = problem(n_x)
    game = mg.game
    theta = _init_theta()
    s = settings("fast")
    hier = solve_hierarchy(game, theta, s)
    prep = prepare_game(game)
    rewards = game.rewards(theta)
    smooth = s.smooth.resolve(1.0)
    levels = []
    for k in range(1, s.max_level + 1):
        for i in range(game.n_agents):
            j = 1 - i
            kw = dict(
                gamma=game.gamma, smooth=smooth, tol=s.tol, dreward=prep.dreward[i],
                dpi_others=hier.dpi[j][k - 1],
            )  # fmt: skip
            args = (prep.next_state[i], rewards[i], prep.cont, hier.pi[j][k - 1])
            row = _level_costs(args, kw, probe_sweeps, hier.q[i][k], hier.dq[i][k])
            levels.append({"agent": i, "level": k, **row})
    return {"n_states": game.n_states, "levels": levels, "probe_sweeps": probe_sweeps}


def _level_costs(
    args: tuple[np.ndarray, ...],
    kw: dict[str, Any],
    probe: int,
    q_ordered: np.ndarray,
    dq_ordered: np.ndarray,
) -> dict[str, Any]:
    """Sweep counts (fast Jacobi) and reference per-sweep costs of one level."""
    from qlk.backends import fast, reference

    t_fast, jac = _timed(lambda: fast.solve_level(*args, method="jacobi", **kw))
    vkw = {**kw, "dreward": None, "dpi_others": None}
    n_value = fast.solve_level(*args, **vkw, method="jacobi").sweeps
    n_grad = jac.sweeps - n_value
    t_ordered, _ = _timed(lambda: fast.solve_level(*args, **kw))
    # reference per-sweep timings (its own code, stopped by max_sweeps): the difference
    # of two stopped runs excludes the per-level set-up, which is measured apart; each the
    # fastest of 2 runs (robust to load spikes on the shared machine, and in the
    # reference's favour)
    v1, v2 = (
        min(_probe(lambda n=n: reference.solve_level(*args, **vkw, max_sweeps=n))
            for _ in range(2))
        for n in (2, 2 + probe)
    )  # fmt: skip
    g1, g2 = (
        min(_probe(lambda n=n: reference.solve_level(*args, **kw, q_init=jac.q, max_sweeps=n))
            for _ in range(2))
        for n in (2, 2 + probe)
    )  # fmt: skip
    per_value = (v2 - v1) / probe
    per_grad = (g2 - g1) / probe
    setup_value = max(v1 - 2 * per_value, 0.0)
    setup_grad = max(g1 - per_value - 2 * per_grad, 0.0)  # warm: 1 value sweep first
    return {
        "value_sweeps": n_value, "grad_sweeps": n_grad,
        "ref_seconds_per_value_sweep": per_value, "ref_seconds_per_grad_sweep": per_grad,
        "ref_seconds_setup": setup_value + setup_grad,
        "ref_seconds_estimate": setup_value + setup_grad + n_value * per_value
        + n_grad * per_grad,
        "fast_jacobi_seconds": t_fast, "fast_ordered_seconds": t_ordered,
        "ordered_vs_jacobi_q": float(np.max(np.abs(jac.q - q_ordered))),
        "ordered_vs_jacobi_dq": float(np.max(np.abs(jac.dq - dq_ordered))),
    }  # fmt: skip


def _probe(f: Callable[[], Any]) -> float:
    t = time.perf_counter()
    try:
        f()
    except RuntimeError:
        pass  # stopped by max_sweeps, as intended
    return time.perf_counter() - t


def sweep_bandwidth(n_x: int) -> dict[str, Any]:
    """One Bellman sweep (value, and value + gradient) vs the measured copy bandwidth."""
    from qlk.backends import _kernels as K
    from qlk.backends._order import get_ordering, wave_grad, wave_value
    from qlk.backends.fast import readonly
    from qlk.hierarchy import prepare_game

    warm_up()
    from benchmarks.setup import merge_config
    from qlk.games.merge import make_merge_game

    game = make_merge_game(merge_config(n_x)).game
    prep = prepare_game(game)
    ns, cont, dr = prep.next_state[0], prep.cont, prep.dreward[0]
    n_s, n_a, n_b = ns.shape
    n_w = dr.shape[1]
    rng = np.random.default_rng(0)
    reward = game.rewards(TRUE_THETA)[0]
    logits = rng.normal(size=(n_s, n_b))
    pi = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    dpi = 0.01 * rng.normal(size=(n_s, n_b, n_w))
    ns, cont, dr, reward, pi, dpi = (readonly(x) for x in (ns, cont, dr, reward, pi, dpi))
    q, q2 = np.zeros((n_s, n_a)), np.zeros((n_s, n_a))
    bk, bk2 = np.array(reward), np.empty(n_s)
    wts = np.full((n_s, n_a), 1.0 / n_a)
    dq, dq2 = np.zeros((n_s, n_a, n_w)), np.zeros((n_s, n_a, n_w))
    ext, ext2 = np.array(dr), np.empty_like(dr)
    args = (ns, pi, bk, reward, cont, 0.9, 0, 1.0, q, q2, bk2, 64)
    t_value = _median(lambda: K.value_sweep(*args), 21)
    gargs = (ns, pi, dpi, True, bk, ext, cont, wts, 0.9, dr, dq, dq2, ext2, 64)
    t_grad = _median(lambda: K.grad_sweep(*gargs), 7)
    order = get_ordering(ns, cont > 0)
    t_wave_v = _median(lambda: wave_value(
        order, pi, reward, cont, 0.9, 0, 1.0, False, 1e-11, 10_000, q, bk), 5)  # fmt: skip
    t_wave_g = _median(
        lambda: wave_grad(
            order, pi, dpi, True, bk, cont, wts, 0.9, dr, False, 1e-11, 10_000, dq, ext
        ),
        3,
    )
    f8 = 8
    bytes_value = ns.nbytes + pi.nbytes + 2 * q.nbytes + 4 * n_s * f8  # bk, bk_new, reward, cont
    bytes_grad = (ns.nbytes + pi.nbytes + dpi.nbytes + bk.nbytes + 2 * ext.nbytes
                  + wts.nbytes + dr.nbytes + 2 * dq.nbytes + cont.nbytes)  # fmt: skip
    big = np.ones(2**26)  # 512 MiB
    dst = np.empty_like(big)
    t_copy = _median(lambda: np.copyto(dst, big), 5)
    _par_copy(big, dst)
    t_pcopy = _median(lambda: _par_copy(big, dst), 5)
    bw_numpy = 2 * big.nbytes / t_copy
    bw_numba = 2 * big.nbytes / t_pcopy
    bound = max(bw_numpy, bw_numba)
    return {
        "n_states": n_s, "threads": numba.get_num_threads(),
        "value_sweep_seconds": t_value, "value_sweep_bytes": bytes_value,
        "grad_sweep_seconds": t_grad, "grad_sweep_bytes": bytes_grad,
        "ordered_value_pass_seconds": t_wave_v, "ordered_grad_pass_seconds": t_wave_g,
        "copy_bandwidth_numpy": bw_numpy, "copy_bandwidth_numba": bw_numba,
        "value_sweep_bandwidth": bytes_value / t_value,
        "grad_sweep_bandwidth": bytes_grad / t_grad,
        "value_fraction": bytes_value / t_value / bound,
        "grad_fraction": bytes_grad / t_grad / bound,
        "n_levels": order.n_levels, "largest_component": order.largest,
        "cyclic_states": int(order.cyclic_states.size),
    }  # fmt: skip


@numba.njit(parallel=True, cache=True)
def _par_copy(src: np.ndarray, dst: np.ndarray) -> None:  # pragma: no cover
    for i in numba.prange(src.size):
        dst[i] = src[i]


def _median(f: Callable[[], Any], n: int) -> float:
    f()
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


TASKS: dict[str, Callable[..., dict[str, Any]]] = {
    "fast_eval": fast_eval,
    "scaling": scaling,
    "learner": learner,
    "level_dynamics": level_dynamics,
    "reference_eval": reference_eval,
    "reference_estimate": reference_estimate,
    "sweep_bandwidth": sweep_bandwidth,
    **iteration.TASKS,
}


def main(argv: list[str]) -> int:
    """``NAME json-kwargs``: run one task, print its JSON result as the last line."""
    name, kwargs = argv[0], json.loads(argv[1]) if len(argv) > 1 else {}
    result = TASKS[name](**kwargs)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
