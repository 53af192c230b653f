"""``make bench``: the fast backend on the merge grid (issue 4).

Runs every measurement in its own process (:mod:`benchmarks.tasks`, so peak memory is per
task), writes ``benchmarks/results/*.csv``, prints a table and ends with the four
machine-readable lines ``speedup_vs_reference=``, ``seconds_per_learner_iteration=``,
``bandwidth_fraction=``, ``peak_memory_gib=``.

Options: ``--quick`` skips the 1M-state grid and the validation of the reference estimate.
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

RESULTS = Path(__file__).resolve().parent / "results"
GIB = 2**30


def run(task: str, **kwargs: Any) -> dict[str, Any]:
    """Run one task in a fresh process; returns its JSON result."""
    env = dict(os.environ)
    env.setdefault("OMP_WAIT_POLICY", "passive")  # the 2 cores are shared: do not spin
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.tasks", task, json.dumps(kwargs)],
        capture_output=True, text=True, env=env, cwd=Path(__file__).resolve().parent.parent,
    )  # fmt: skip
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout + proc.stderr)
        raise RuntimeError(f"benchmark task {task} {kwargs} failed ({proc.returncode})")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    print(f"  [{task} {kwargs}: {time.perf_counter() - t:.0f} s]", flush=True)
    return out


def write_csv(name: str, rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` to ``results/name`` atomically."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    fields: list[str] = []
    for r in rows:
        fields += [k for k in r if k not in fields]
    fd, tmp = tempfile.mkstemp(dir=RESULTS, prefix=f".{name}.", suffix=".tmp")
    with os.fdopen(fd, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    os.replace(tmp, RESULTS / name)


def main(argv: list[str]) -> int:
    """Run the benchmark (see the module docstring)."""
    quick = "--quick" in argv
    t_start = time.perf_counter()
    print("qlk-sumo benchmark: merge grid, K = {0, 1, 2}, both agents, lse, tol 1e-10")

    print("(3) one Bellman sweep at 250k states")
    bw = run("sweep_bandwidth", n_x=50)
    write_csv("sweep.csv", [bw])

    print("(1) cold objective + gradient at 250k, fast backend")
    ev = run("fast_eval", n_x=50, repeats=3, hook=False)
    ev_hook = run("fast_eval", n_x=50, repeats=3, hook=True)

    print("(2) learner run at 250k, 10 iterations (warm starts)")
    ln = run("learner", n_x=50, iters=10, hook=False)
    ln_hook = run("learner", n_x=50, iters=10, hook=True)
    write_csv("learner.csv", [
        {"hook": r["hook"], "iteration": j + 1, "seconds": t}
        for r in (ln, ln_hook) for j, t in enumerate(r["seconds_per_iteration"])
    ])  # fmt: skip

    print("(1) reference at 250k: per-sweep cost x sweep count (see benchmarks.tasks)")
    est = run("reference_estimate", n_x=50, probe_sweeps=3)
    overhead = ev["seconds_cold"] - sum(r["fast_ordered_seconds"] for r in est["levels"])
    ref_250k = sum(r["ref_seconds_estimate"] for r in est["levels"]) + max(overhead, 0.0)
    speedup = ref_250k / ev["seconds_cold"]
    write_csv("reference_estimate.csv", [{"n_states": est["n_states"], **r} for r in est["levels"]])

    print("identity and measured ratio on a 10k-state grid (reference run to convergence)")
    ident = run("reference_eval", n_x=10, tol=1e-12)
    checks = [ident]
    if not quick:
        measured = run("reference_eval", n_x=10, tol=1e-10)
        small_est = run("reference_estimate", n_x=10, probe_sweeps=3)
        small_fast = run("fast_eval", n_x=10, repeats=3, hook=False)
        small_over = small_fast["seconds_cold"] - sum(
            r["fast_ordered_seconds"] for r in small_est["levels"]
        )
        estimated = sum(r["ref_seconds_estimate"] for r in small_est["levels"]) + max(
            small_over, 0.0
        )
        measured["reference_estimate_seconds"] = estimated
        checks.append(measured)
    write_csv("reference_measured.csv", checks)

    print("(5) scaling")
    scale_rows = []
    for n_x in (16, 32, 50) + (() if quick else (100,)):
        r = ev if n_x == 50 else run("fast_eval", n_x=n_x, repeats=2 if n_x < 100 else 1,
                                     hook=False)  # fmt: skip
        scale_rows.append({
            "n_states": r["n_states"], "seconds_cold": r["seconds_cold"],
            "seconds_first": r["seconds_first"], "peak_memory_gib": r["peak_memory_gib"],
            "us_per_state": 1e6 * r["seconds_cold"] / r["n_states"],
        })  # fmt: skip
    write_csv("scaling.csv", scale_rows)
    write_csv("evaluation.csv", [ev, ev_hook])

    # ------------------------------------------------------------------ table
    print()
    print("| measurement | value |")
    print("|---|---|")
    print(f"| (1) fast objective+gradient, cold, 250k (median of 2 after a first run) "
          f"| {ev['seconds_cold']:.2f} s (first, incl. ordering: {ev['seconds_first']:.2f} s) |")
    print(f"| (1) same with the proposed numba policy hook | {ev_hook['seconds_cold']:.2f} s |")
    print(f"| (1) reference, 250k, ESTIMATED (measured per-sweep cost x sweep counts) "
          f"| {ref_250k:.0f} s |")
    print(f"| (1) speedup fast vs reference, 250k | {speedup:.0f}x |")
    print(f"| (1) max abs diff fast vs reference, 10k grid, tol 1e-12 (q, dq, pi) "
          f"| {ident['hierarchy_max_abs_diff']:.2g} |")
    print(f"| (1) objective / gradient diff at 10k, tol 1e-12 | {ident['value_diff']:.2g} / "
          f"{ident['grad_diff']:.2g} |")
    print(f"| (1) measured reference / fast at 10k, tol 1e-12 | {ident['seconds_reference']:.1f} s"
          f" / {ident['seconds_fast']:.2f} s = "
          f"{ident['seconds_reference'] / ident['seconds_fast']:.0f}x |")
    if len(checks) > 1:
        m = checks[1]
        print(f"| estimator check at 10k, tol 1e-10: measured reference "
              f"{m['seconds_reference']:.1f} s, estimated {m['reference_estimate_seconds']:.1f} s"
              " | |")
    dq_diff = max(r["ordered_vs_jacobi_dq"] for r in est["levels"])
    q_diff = max(r["ordered_vs_jacobi_q"] for r in est["levels"])
    print(f"| ordered vs Jacobi (= reference iteration) at 250k, tol 1e-10: q / dq "
          f"| {q_diff:.2g} / {dq_diff:.2g} |")
    print(f"| (2) learner, s per iteration (median of {len(ln['seconds_per_iteration'])}) "
          f"| {ln['median']:.2f} s (with policy hook {ln_hook['median']:.2f} s) |")
    print(f"| (3) value sweep: {bw['value_sweep_seconds'] * 1e3:.1f} ms, "
          f"{bw['value_sweep_bytes'] / 1e6:.0f} MB -> {bw['value_sweep_bandwidth'] / 1e9:.1f} GB/s"
          f" | {bw['value_fraction']:.2f} of the copy bandwidth |")
    print(f"| (3) value+6-gradient sweep: {bw['grad_sweep_seconds'] * 1e3:.1f} ms, "
          f"{bw['grad_sweep_bytes'] / 1e6:.0f} MB -> {bw['grad_sweep_bandwidth'] / 1e9:.1f} GB/s "
          f"| {bw['grad_fraction']:.2f} |")
    print(f"| (3) copy bandwidth numpy / numba {bw['threads']} threads "
          f"| {bw['copy_bandwidth_numpy'] / 1e9:.1f} / "
          f"{bw['copy_bandwidth_numba'] / 1e9:.1f} GB/s |")
    print(f"| (3) ordered pass (replaces ~{est['levels'][0]['value_sweeps']} sweeps): value / grad "
          f"| {bw['ordered_value_pass_seconds'] * 1e3:.0f} / "
          f"{bw['ordered_grad_pass_seconds'] * 1e3:.0f} ms ({bw['n_levels']} depths) |")
    print(f"| (4) peak memory (ru_maxrss), 250k cold evaluation "
          f"| {ev['peak_memory_gib']:.2f} GiB |")
    for r in scale_rows:
        print(f"| (5) {r['n_states']:>9,} states | {r['seconds_cold']:.2f} s, "
              f"{r['us_per_state']:.1f} us/state, {r['peak_memory_gib']:.2f} GiB |")
    per_state = np.array([r["us_per_state"] for r in scale_rows])
    print(f"| (5) us/state max/min over sizes | {per_state.max() / per_state.min():.2f} |")
    print(f"| total benchmark time | {time.perf_counter() - t_start:.0f} s |")
    print()
    print(f"speedup_vs_reference={speedup:.1f}")
    print(f"seconds_per_learner_iteration={ln['median']:.3f}")
    print(f"bandwidth_fraction={bw['value_fraction']:.3f}")
    print(f"peak_memory_gib={ev['peak_memory_gib']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
