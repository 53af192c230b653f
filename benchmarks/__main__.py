"""``make bench``: the fast backend on the merge grid.

Runs every measurement in its own process (:mod:`benchmarks.tasks`, so peak memory is per
task), writes ``benchmarks/results/*.csv``, prints where one learner iteration's time goes
(:func:`benchmarks.iteration.profile`, the pinned baseline beside the code), a table, and
the targets as ratios with their absolute figures beside (:func:`_targets`). It ends with
machine-readable lines: ``markov_level_iteration_ratio=`` (one learner iteration of the
Markov level model, :mod:`qlk.markov_objective`, over one of the fixed-level model, target
<= 1.3), ``speedup_vs_reference=``, ``seconds_per_learner_iteration=``,
``bandwidth_fraction=``, ``peak_memory_gib=``, and the targets' lines
``learner_iteration_speedup_vs_baseline=`` (the solver pinned by
:mod:`benchmarks.baseline` over the code, paired in one process), ``peak_memory_gib_1m=``
and ``peak_memory_gib_4m=`` (4,000,000 states: 100 x 4 x 100 x 10 x 10).

Afterwards the other groups' benchmark modules (:data:`OTHERS`) run, each in its own
process; their rows go to ``results/others.csv`` and the table.

Options: ``--quick`` skips the 1M-state grid and the validation of the reference estimate;
``--smoke`` runs everything on tiny grids (checks the plumbing; the figures mean nothing);
``--no-others`` skips the other modules; ``--only-others`` runs only them. With ``--quick`` or
``--smoke`` the CSVs go to ``results/quick/`` or ``results/smoke/`` (untracked).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.tasks import MODES

RESULTS = Path(__file__).resolve().parent / "results"
"""Where ``make bench`` writes its CSVs (``--smoke`` and ``--quick``: ``results/<mode>/``, not
tracked, so a plumbing check never overwrites the measured figures)."""
GIB = 2**30


def run(task: str, **kwargs: Any) -> dict[str, Any]:
    """Run one task in a fresh process; returns its JSON result."""
    env = dict(os.environ)
    env.setdefault("OMP_WAIT_POLICY", "passive")  # the 2 cores are shared: do not spin
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.tasks", task, json.dumps(kwargs)],
        capture_output=True, text=True, env=env, cwd=Path(__file__).resolve().parent.parent,
    )
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout + proc.stderr)
        raise RuntimeError(f"benchmark task {task} {kwargs} failed ({proc.returncode})")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    print(f"  [{task} {kwargs}: {time.perf_counter() - t:.0f} s]", flush=True)
    return out


_out_dir = RESULTS
"""The folder of this invocation's CSVs (set by :func:`main`)."""


def write_csv(name: str, rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` to ``name`` in this invocation's results folder, atomically."""
    _out_dir.mkdir(parents=True, exist_ok=True)
    fields: list[str] = []
    for r in rows:
        fields += [k for k in r if k not in fields]
    fd, tmp = tempfile.mkstemp(dir=_out_dir, prefix=f".{name}.", suffix=".tmp")
    with os.fdopen(fd, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    os.replace(tmp, _out_dir / name)


SCALING_ROUNDS = 5
"""Interleaved rounds of the scaling measurement (each size's best round counts)."""

OTHERS = ("bench_batch", "bench_bridge")
"""Other groups' benchmark modules (each has ``run() -> rows name, value, unit, target``)."""


def run_others() -> list[dict[str, Any]]:
    """Run the other benchmark modules, each in its own process; a failure is reported."""
    rows: list[dict[str, Any]] = []
    for name in OTHERS:
        code = (
            f"import json, benchmarks.{name} as m; rows = m.run(); "
            "print(json.dumps(rows, default=str))"
        )
        t = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True,
            cwd=Path(__file__).resolve().parent.parent,
        )  # fmt: skip
        print(f"  [{name}: {time.perf_counter() - t:.0f} s]", flush=True)
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:]
            rows.append({"module": name, "name": "FAILED", "value": "", "unit": "",
                         "target": " ".join(tail)})  # fmt: skip
            continue
        for r in json.loads(proc.stdout.strip().splitlines()[-1]):
            rows.append({"module": name, **r})
    write_csv("others.csv", rows)
    for r in rows:
        print(f"| {r['module']}: {r['name']} | {r['value']} {r['unit']} (target {r['target']}) |")
    return rows


def _scale_row(axis: str, mode: str, r: dict[str, Any]) -> dict[str, Any]:
    """One size of a scaling axis; its cost is the best of the interleaved rounds.

    Other tenants of the VM slow single rounds down by up to ~50% for seconds at a time
    (memory bandwidth), more at the sizes whose working set exceeds the caches; the best
    round is the cost without that interference (as ``timeit`` reports).
    """
    work = r["n_states"] * r["n_joint_actions"]
    best = min(r["seconds"])
    return {
        "axis": axis, "n_states": r["n_states"], "n_joint_actions": r["n_joint_actions"],
        "mode": mode, "seconds_cold": best, "seconds_median": r["seconds_median"],
        "seconds_rounds": " ".join(f"{t:.3f}" for t in r["seconds"]),
        "peak_memory_gib": "",
        "us_per_state": 1e6 * best / r["n_states"],
        "ns_per_state_joint_action": 1e9 * best / work,
    }  # fmt: skip


def growth_exponent(rows: list[dict[str, Any]], axis: str, mode: str) -> float:
    """Largest log-log slope ``d log(seconds) / d log(size)`` between consecutive sizes.

    ``size`` is the number of states (``axis="states"``) or of joint actions; 1.0 is linear
    growth. The largest local slope (not a fit over all sizes) so that a super-linear
    step between two sizes cannot hide behind fixed costs at the small ones.
    """
    key = "n_states" if axis == "states" else "n_joint_actions"
    pts = sorted(
        (r[key], r["seconds_cold"]) for r in rows if r["axis"] == axis and r["mode"] == mode
    )
    slopes = [
        float(np.log(t1 / t0) / np.log(n1 / n0))
        for (n0, t0), (n1, t1) in zip(pts, pts[1:], strict=False) if n1 > n0
    ]  # fmt: skip
    return max(slopes) if slopes else float("nan")


def main(argv: list[str]) -> int:
    """Run the benchmark (see the module docstring)."""
    global _out_dir
    trial = next((m for m in ("smoke", "quick") if f"--{m}" in argv), None)
    _out_dir = RESULTS / trial if trial else RESULTS
    if "--only-others" in argv:
        run_others()
        return 0
    quick = "--quick" in argv or "--smoke" in argv
    smoke = "--smoke" in argv  # tiny sizes: checks the plumbing only, figures meaningless
    big, small = (12, 8) if smoke else (50, 10)
    sizes = (8, 10) if smoke else (16, 32) + (() if quick else (100,))
    acc_sizes = (3,) if smoke else (3, 7) + (() if quick else (9,))
    t_start = time.perf_counter()
    print("qlk-sumo benchmark: merge grid, K = {0, 1, 2}, both agents, lse, tol 1e-10")
    print("modes: adjoint = shipped path (objective, backend 'fast', gradient 'auto' = adjoint);")
    print("  forward = the same with gradient 'forward' (eq. 6-7 recursion)")

    print("(0) where one learner iteration's time goes, code and pinned baseline")
    prof = run("profile", n_x=big, iters=6)
    write_csv("profile.csv", [
        {"implementation": name, "part": k.strip(), "inside_gradient": k.startswith(" "),
         "seconds": v} for name in ("baseline", "new") for k, v in prof[name].items()
    ])  # fmt: skip

    print("(3) one Bellman sweep")
    bw = run("sweep_bandwidth", n_x=big)
    write_csv("sweep.csv", [bw])

    print("(1) cold objective + gradient, fast backend")
    ev = {m: run("fast_eval", n_x=big, repeats=3, mode=m) for m in MODES}
    write_csv("evaluation.csv", list(ev.values()))

    print("(2) learner run, 10 iterations (warm starts)")
    ln = {m: run("learner", n_x=big, iters=10, mode=m) for m in ("forward", "adjoint")}
    write_csv("learner.csv", [
        {"mode": r["mode"], "iteration": j + 1, "seconds": t}
        for r in ln.values() for j, t in enumerate(r["seconds_per_iteration"])
    ])

    print("(2) learner iteration: the code against its pinned baseline, paired")
    base = run("baseline", n_x=big, iters=10)
    write_csv("baseline.csv", [
        {"iteration": j, "seconds_new": a, "seconds_baseline": b}
        for j, (a, b) in enumerate(zip(base["seconds_new"], base["seconds_baseline"],
                                       strict=True))
    ])  # fmt: skip

    lv = _level_cost(big)

    print("(1) reference: per-sweep cost x sweep count (see benchmarks.tasks)")
    est = run("reference_estimate", n_x=big, probe_sweeps=3)
    solve_fast = sum(r["fast_ordered_seconds"] for r in est["levels"])
    overhead = max(ev["adjoint"]["seconds_cold"] - solve_fast, 0.0)
    ref_250k = sum(r["ref_seconds_estimate"] for r in est["levels"]) + overhead
    speedup = {m: ref_250k / ev[m]["seconds_cold"] for m in MODES}
    write_csv("reference_estimate.csv", [{"n_states": est["n_states"], **r} for r in est["levels"]])

    print("identity and measured ratio on a small grid (reference run to convergence)")
    ident = run("reference_eval", n_x=small, tol=1e-12)
    checks = [ident]
    if not quick:
        measured = run("reference_eval", n_x=small, tol=1e-10)
        small_est = run("reference_estimate", n_x=small, probe_sweeps=3)
        small_over = measured["seconds_fast"] - sum(
            r["fast_ordered_seconds"] for r in small_est["levels"]
        )
        measured["reference_estimate_seconds"] = sum(
            r["ref_seconds_estimate"] for r in small_est["levels"]
        ) + max(small_over, 0.0)
        checks.append(measured)
    write_csv("reference_measured.csv", checks)

    print("(5) scaling: all sizes of one axis in one process, interleaved, best of 5 rounds")
    scale_rows = []
    axes = {
        "states": [[n_x, 5] for n_x in sorted({*sizes, big})],
        "joint_actions": [[big, n_acc] for n_acc in sorted({*acc_sizes, 5})],
    }
    for axis, grid in axes.items():
        for m in MODES:
            sc = run("scaling", sizes=grid, mode=m, rounds=SCALING_ROUNDS)
            scale_rows += [_scale_row(axis, m, r) for r in sc["rows"]]
    mem: dict[str, dict[str, Any]] = {}
    if not quick:
        print("(4)/(5) peak memory at 1M states (one problem per process)")
        for m in MODES:
            mem_1m = run("fast_eval", n_x=100, repeats=1, mode=m)
            mem[f"1m_{m}"] = mem_1m
            for r in scale_rows:
                if r["mode"] == m and r["n_states"] == mem_1m["n_states"]:
                    r["peak_memory_gib"] = mem_1m["peak_memory_gib"]
    if not quick or smoke:
        print("(4) 4M states (100 x 4 x 100 x 10 x 10): one objective + gradient, own process")
        mem["4m"] = run("memory", n_x=8 if smoke else 100, n_v=10)
        write_csv("memory.csv", [{
            "n_states": r["n_states"], "task": k, "peak_memory_gib": r["peak_memory_gib"],
            "seconds": r.get("seconds_eval", r.get("seconds_cold", "")),
            **{f"gib_{a}": v for a, v in r.get("arrays_gib", {}).items()},
        } for k, r in mem.items()])  # fmt: skip
    for r in scale_rows:
        if r["n_states"] == ev[r["mode"]]["n_states"] and r["n_joint_actions"] == 50:
            r["peak_memory_gib"] = ev[r["mode"]]["peak_memory_gib"]
    write_csv("scaling.csv", scale_rows)
    exponent = {
        axis: growth_exponent(scale_rows, axis, "adjoint") for axis in ("states", "joint_actions")
    }

    write_csv("summary.csv", [{
        "mode": m, "n_states": ev[m]["n_states"], "seconds_cold": ev[m]["seconds_cold"],
        "reference_seconds_estimated": ref_250k, "speedup_vs_reference": speedup[m],
        "seconds_per_learner_iteration": ln[m]["median"] if m in ln else "",
        "peak_memory_gib": ev[m]["peak_memory_gib"], "bandwidth_fraction": bw["value_fraction"],
    } for m in MODES])  # fmt: skip
    if not smoke and "--no-others" not in argv:
        print("other benchmarks (batch throughput, co-simulation bridge)")
        run_others()
    _profile_table(prof)
    _table(bw, ev, ln, est, ref_250k, speedup, ident, checks, scale_rows)
    _level_table(lv)
    tg = _targets(base, speedup["adjoint"], ref_250k, ev["adjoint"], bw, mem)
    write_csv("targets.csv", [{"target": k, "value": v} for k, v in tg.items()])
    print(f"| total benchmark time | {time.perf_counter() - t_start:.0f} s |")
    print()
    print("# the forward-gradient figures, then the four lines of the shipped path")
    print("# (objective, backend 'fast', adjoint gradient):")
    print(f"speedup_vs_reference_forward={speedup['forward']:.1f}")
    print(f"seconds_per_learner_iteration_forward={ln['forward']['median']:.3f}")
    print(f"peak_memory_gib_forward={ev['forward']['peak_memory_gib']:.3f}")
    print(f"state_scaling_exponent={exponent['states']:.3f}")
    print(f"action_scaling_exponent={exponent['joint_actions']:.3f}")
    print(f"markov_level_iteration_ratio={lv['replay_ratio']:.3f}")
    print(f"speedup_vs_reference={speedup['adjoint']:.1f}")
    print(f"seconds_per_learner_iteration={ln['adjoint']['median']:.3f}")
    print(f"bandwidth_fraction={bw['value_fraction']:.3f}")
    print(f"peak_memory_gib={ev['adjoint']['peak_memory_gib']:.3f}")
    print("# the targets (ratios and peak memory) not printed above:")
    for key, value in tg.items():
        if key not in ("speedup_vs_reference", "bandwidth_fraction"):
            print(f"{key}={value:.3f}")
    return 0


def _profile_table(prof: dict[str, Any]) -> None:
    """Where one learner iteration's time goes: seconds per part, baseline and code."""
    b, n = prof["baseline"], prof["new"]
    print()
    print(f"where one learner iteration's time goes ({prof['n_states']:,} states, shipped "
          f"path, median of {prof['iterations']} iterations; parts indented are inside the "
          "gradient)")
    print("| part | pinned baseline [s] | code [s] | code / baseline |")
    print("|---|---|---|---|")
    for k in dict.fromkeys([*b, *n]):
        vb, vn = b.get(k, 0.0), n.get(k, 0.0)
        ratio = f"{vn / vb:.2f}" if vb > 0 else "-"
        print(f"| {k.replace(' ', '&nbsp;', 2) if k.startswith(' ') else k} | {vb:.3f} | "
              f"{vn:.3f} | {ratio} |")


def _targets(
    base: dict[str, Any],
    speedup_ref: float,
    ref_250k: float,
    ev: dict[str, Any],
    bw: dict[str, Any],
    mem: dict[str, dict[str, Any]],
) -> dict[str, float]:
    """Print the targets (ratio or figure, target, absolute values, met) and return them."""
    rows = [
        ("learner_iteration_speedup_vs_baseline", base["speedup"], ">= 2", base["speedup"] >= 2,
         f"{base['median_baseline']:.3f} s baseline / {base['median_new']:.3f} s code "
         f"(medians; paired ratio of {base['iterations']} iterations, {base['n_states']:,} "
         f"states; max |grad diff| {base['grad_diff']:.2g})"),
        ("speedup_vs_reference", speedup_ref, ">= 800", speedup_ref >= 800,
         f"reference {ref_250k:.0f} s (estimated) / cold objective + gradient "
         f"{ev['seconds_cold']:.3f} s"),
        ("bandwidth_fraction", bw["value_fraction"], ">= 0.3", bw["value_fraction"] >= 0.3,
         f"value sweep {bw['value_sweep_bandwidth'] / 1e9:.1f} GB/s of the copy's "
         f"{max(bw['copy_bandwidth_numpy'], bw['copy_bandwidth_numba']) / 1e9:.1f} GB/s"),
    ]  # fmt: skip
    for key, task, limit in (("1m_adjoint", "1m", 2.0), ("4m", "4m", 8.0)):
        if key in mem:
            r = mem[key]
            rows.append((f"peak_memory_gib_{task}", r["peak_memory_gib"], f"<= {limit:g}",
                         r["peak_memory_gib"] <= limit,
                         f"{r['n_states']:,} states, ru_maxrss of its own process"))
    print()
    print("| target | value | target | met | absolute |")
    print("|---|---|---|---|---|")
    for key, value, limit, met, absolute in rows:
        print(f"| {key} | {value:.3f} | {limit} | {'met' if met else 'MISSED'} | {absolute} |")
    return {key: float(value) for key, value, *_ in rows}


def _table(
    bw: dict[str, Any],
    ev: dict[str, dict[str, Any]],
    ln: dict[str, dict[str, Any]],
    est: dict[str, Any],
    ref_250k: float,
    speedup: dict[str, float],
    ident: dict[str, Any],
    checks: list[dict[str, Any]],
    scale_rows: list[dict[str, Any]],
) -> None:
    def row(name: str, value: str) -> None:
        print(f"| {name} | {value} |")

    big = f"{ev['forward']['n_states']:,} states"
    small = f"{ident['n_states']:,} states"

    print()
    row("measurement", "value")
    print("|---|---|")
    for m in MODES:
        e = ev[m]
        row(f"(1) {m}: objective+gradient, cold, {big} (median of 2 after a first run)",
            f"{e['seconds_cold']:.2f} s (first, incl. ordering: {e['seconds_first']:.2f} s); "
            f"{speedup[m]:.0f}x vs reference")
    row(f"(1) reference, {big}: ESTIMATED (its measured per-sweep cost x the sweep counts of "
        "the identical Jacobi iteration + measured set-up + shared non-solver time)",
        f"{ref_250k:.0f} s")
    row(f"(1) measured at {small}, tol 1e-12: reference / forward / adjoint",
        f"{ident['seconds_reference']:.1f} / {ident['seconds_fast']:.2f} / "
        f"{ident['seconds_adjoint']:.2f} s")
    row(f"(1) max abs diff fast vs reference at {small}, tol 1e-12: hierarchy q, dq, pi",
        f"{ident['hierarchy_max_abs_diff']:.2g}")
    row(f"(1) objective / gradient diff (forward, adjoint) at {small}, tol 1e-12",
        f"{ident['value_diff']:.2g} / {ident['grad_diff']:.2g}, "
        f"{ident['adjoint_grad_diff']:.2g} (max |grad| {ident['grad_max_abs']:.3g})")
    if len(checks) > 1:
        m = checks[1]
        row(f"estimator check at {small}, tol 1e-10: reference measured / estimated",
            f"{m['seconds_reference']:.1f} / {m['reference_estimate_seconds']:.1f} s")
    q_diff = max(r["ordered_vs_jacobi_q"] for r in est["levels"])
    dq_diff = max(r["ordered_vs_jacobi_dq"] for r in est["levels"])
    row(f"ordered vs Jacobi (the reference's iteration) at {big}, tol 1e-10: q / dq",
        f"{q_diff:.2g} / {dq_diff:.2g} (Jacobi is within tol*gamma/(1-gamma) = 9e-10)")
    for m, r in ln.items():
        row(f"(2) {m}: learner, s per iteration (median of {len(r['seconds_per_iteration'])})",
            f"{r['median']:.2f} s (initial cold evaluation {r['seconds_initial']:.2f} s)")
    row(f"(3) value sweep, {bw['threads']} threads",
        f"{bw['value_sweep_seconds'] * 1e3:.1f} ms, {bw['value_sweep_bytes'] / 1e6:.0f} MB, "
        f"{bw['value_sweep_bandwidth'] / 1e9:.1f} GB/s = {bw['value_fraction']:.2f} of bound")
    row("(3) value + 6-weight gradient sweep",
        f"{bw['grad_sweep_seconds'] * 1e3:.1f} ms, {bw['grad_sweep_bytes'] / 1e6:.0f} MB, "
        f"{bw['grad_sweep_bandwidth'] / 1e9:.1f} GB/s = {bw['grad_fraction']:.2f} of bound")
    row("(3) bound: copy of 512 MiB, numpy / numba",
        f"{bw['copy_bandwidth_numpy'] / 1e9:.1f} / {bw['copy_bandwidth_numba'] / 1e9:.1f} GB/s")
    row(f"(3) ordered pass instead of ~{est['levels'][0]['value_sweeps']} sweeps: value / grad",
        f"{bw['ordered_value_pass_seconds'] * 1e3:.0f} / "
        f"{bw['ordered_grad_pass_seconds'] * 1e3:.0f} ms ({bw['n_levels']} depths, "
        f"{bw['cyclic_states']} states in cycles)")
    for m in MODES:
        row(f"(4) {m}: peak memory (ru_maxrss), {big}", f"{ev[m]['peak_memory_gib']:.2f} GiB")
    for r in scale_rows:
        row(f"(5) {r['mode']}: {r['n_states']:,} states x {r['n_joint_actions']} joint actions",
            f"{r['seconds_cold']:.2f} s (best of rounds {r['seconds_rounds']}), "
            f"{r['us_per_state']:.2f} us/state, "
            f"{r['ns_per_state_joint_action']:.1f} ns/(state x joint action)"
            + (f", {r['peak_memory_gib']:.2f} GiB" if r["peak_memory_gib"] != "" else ""))
    for m in MODES:
        for axis in ("states", "joint_actions"):
            row(f"(5) {m}: largest log-log growth exponent in {axis.replace('_', ' ')} "
                "(1 = linear)", f"{growth_exponent(scale_rows, axis, m):.2f}")


def _level_cost(n_x: int) -> dict[str, Any]:
    """Measurement (6), written to ``level_dynamics.csv``."""
    print("(6) Markov level model vs fixed levels: learner iteration (same process)")
    lv = run("level_dynamics", n_x=n_x, iters=10)
    write_csv("level_dynamics.csv", [
        {"measurement": m, "model": k, "iteration": j + 1, "seconds": t}
        for m in ("replay", "learner") for k, ts in lv[f"{m}_seconds"].items()
        for j, t in enumerate(ts)
    ])  # fmt: skip
    return lv


def _level_table(lv: dict[str, Any]) -> None:
    """Rows of measurement (6): the Markov level model's cost over the fixed-level one."""
    where = f"{lv['n_states']:,} states, {lv['n_demos']} demos, {lv['n_transitions']} steps"
    print(f"| (6) one learner iteration at the same weights, {where}: fixed / Markov "
          f"(median of {len(lv['replay_seconds']['fixed'])}) | "
          f"{lv['fixed_replay_median']:.3f} / {lv['markov_replay_median']:.3f} s; "
          f"median paired ratio {lv['replay_ratio']:.3f}x (target <= 1.3), best-of ratio "
          f"{lv['replay_best_ratio']:.3f}x |")
    print(f"| (6) learner runs, s per iteration: fixed / joint weights + rho | "
          f"{lv['fixed_learner_median']:.3f} / {lv['markov_learner_median']:.3f} s = "
          f"{lv['learner_ratio']:.3f}x |")


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
