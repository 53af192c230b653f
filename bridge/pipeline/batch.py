"""Batch runs: a grid of independent runs executed in worker processes (or on Ray).

A *run* is one (seed, scenario, model, demand level) combination (:class:`RunSpec`), executed
by a *job* ``job(spec, out_dir) -> None`` (:mod:`bridge.pipeline.runs`). libsumo
holds one simulation per process, so every run gets a fresh worker process (``spawn`` start
method; on Ray a worker with ``max_calls=1``). Each worker process gets ``cpu_count // workers``
threads for BLAS, OpenMP and numba (``OMP_NUM_THREADS`` etc., unless set by the user).

Layout of a batch folder::

    BATCH/runs/<run_id>/           one folder per finished run, written atomically:
        spec.json                  the run's spec
        status.json                status ("done" or "failed"), error, wall time [s]
        log.txt                    everything the run printed (stdout and stderr, fd level)
        <table>.csv                the job's tables
        DONE                       completion marker (only for successful runs)
    BATCH/tables/<table>.csv       every done run's <table>.csv, concatenated, with the columns
                                   run_id, seed, scenario, model, demand in front
    BATCH/runs.csv                 one row per run: spec, status, error, wall_s

A run folder appears in one ``os.replace`` of a fully written temporary folder, so an
interrupted batch (Ctrl-C, killed worker, killed parent) never leaves a half-written run, and
a run counts as done only when its ``DONE`` marker exists. A failing run is recorded with its
error and the batch goes on; ``resume=True`` reruns only runs that are missing, failed, or whose
spec changed (input locations that come with a content hash compare by the hash:
:func:`run_identity`).

Scratch folders carry the pid of the batch process (``.work-<run>@<pid>-*``, see
:mod:`bridge.pipeline.ownership`): a batch removes only its own, or those of a dead owner, never
another live batch's. A worker exits when its parent batch process dies (it checks every
0.5 s), so a killed batch leaves no orphan that could commit into the folder later.
"""

from __future__ import annotations

import contextlib
import csv
import json
import multiprocessing as mp
import multiprocessing.connection
import os
import shutil
import signal
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bridge.pipeline.ownership import scratch_dir, sweep_stale
from bridge.pipeline.runs import (
    DONE_MARKER,
    KEY_COLUMNS,
    LOG_FILE,
    STATUS_FILE,
    THREAD_VARS,
    JobFn,
    RunOutcome,
    RunSpec,
    commit_run,
    execute_run,
    read_attempt,
    run_identity,
    run_status,
)
from qlk.atomic import write_atomic
from qlk.tables import csv_text

__all__ = [
    "DONE_MARKER",
    "BatchSummary",
    "JobFn",
    "RunOutcome",
    "RunSpec",
    "collect_tables",
    "commit_run",
    "execute_run",
    "make_grid",
    "pending_runs",
    "run_batch",
    "run_identity",
    "run_status",
]


def make_grid(
    *,
    seeds: Iterable[int],
    scenarios: Iterable[str],
    models: Iterable[str],
    demand: Iterable[float],
    params: Callable[[str, str, float, int], Mapping[str, Any]] | None = None,
) -> tuple[RunSpec, ...]:
    """All runs seeds x scenarios x models x demand levels, in a fixed order.

    Args:
        seeds: Run seeds.
        scenarios: Scenario names (a scenario folder's path names its runs by the folder's
            name).
        models: Model names.
        demand: Demand levels.
        params: Optional ``params(scenario, model, demand, seed)`` giving each run's extra settings.
    """
    out = []
    for scenario in scenarios:
        for model in models:
            for level in demand:
                for seed in seeds:
                    p = params(scenario, model, level, seed) if params else {}
                    out.append(RunSpec(
                        run_id=f"{Path(scenario).name}__{model}__d{float(level):g}__s{int(seed)}",
                        seed=int(seed), scenario=scenario, model=model, demand=float(level),
                        params=p,
                    ))
    ids = [s.run_id for s in out]
    if len(set(ids)) != len(ids):
        raise ValueError("batch grid: duplicate runs (repeated seeds, models, demand levels or "
                         "scenario folder names)")
    return tuple(out)


@dataclass(frozen=True)
class BatchSummary:
    """Result of :func:`run_batch`."""

    total: int
    """Runs in the grid."""
    executed: int
    """Runs executed by this call."""
    skipped: int
    """Runs already done (resume)."""
    failed: tuple[str, ...]
    """Run ids that are failed after this call."""
    out_dir: Path
    """Batch folder."""
    tables: tuple[str, ...]
    """Collected table names (``tables/<name>.csv``)."""
    rerun: int = 0
    """Runs submitted again because they were lost with a Ray node (Ray backend)."""


# ------------------------------------------------------------------ process backend
def _exit_with_parent(parent: int) -> None:
    """Exit this worker as soon as its parent batch process is gone (checked every 0.5 s)."""

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(70)

    threading.Thread(target=watch, name="qlk-parent-watch", daemon=True).start()


def _process_worker(job: JobFn | str, spec_d: dict[str, Any], runs_dir: str, scratch: str,
                    attempt: str, parent: int) -> None:
    _exit_with_parent(parent)
    spec = RunSpec.from_dict(spec_d)
    outcome = execute_run(job, spec, scratch, attempt=attempt)
    commit_run(runs_dir, spec, outcome)


def _died(spec: RunSpec, scratch: Path, exitcode: int | None, attempt: str) -> RunOutcome:
    log = ""
    try:
        log = (scratch / LOG_FILE).read_text(errors="replace")
    except OSError:
        pass
    if exitcode is not None and exitcode < 0:
        try:
            how = f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            how = f"killed by signal {-exitcode}"
    else:
        how = f"exit code {exitcode}"
    return RunOutcome("failed", f"worker process died ({how}) before its run was recorded",
                      {}, log, 0.0, attempt)


@contextlib.contextmanager
def _sigint_ignored_by_children(start_method: str) -> Iterator[None]:
    """Start children meanwhile with SIGINT ignored; hold this process's SIGINT until the end.

    A Ctrl-C at the terminal goes to the whole process group. The batch process handles it
    (it stops its workers and exits 130 with one line); a worker that inherits an ignored
    SIGINT never sees it, so it prints no traceback of its own. Here SIGINT is blocked as well
    as ignored, so one that arrives meanwhile stays pending and reaches this process's own
    handler when the block ends. (multiprocessing's resource tracker unblocks SIGINT when it
    starts, so it is started first.)
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if start_method != "fork":
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, old)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


@contextlib.contextmanager
def _worker_threads(workers: int) -> Iterator[None]:
    """Give each worker ``cpu_count // workers`` threads (BLAS, OpenMP, numba).

    Parallel runs then do not oversubscribe the cores; the environment is inherited at start.
    """
    n = str(max(1, (os.cpu_count() or 1) // workers))
    added = [v for v in THREAD_VARS if v not in os.environ]
    for v in added:
        os.environ[v] = n
    try:
        yield
    finally:
        for v in added:
            os.environ.pop(v, None)


def _run_processes(job: JobFn | str, todo: Sequence[RunSpec], runs_dir: Path, *, workers: int,
                   on_finish: Callable[[RunSpec], None], start_method: str) -> None:
    ctx: Any = mp.get_context(start_method)
    pending = deque(todo)
    active: dict[Any, tuple[Any, RunSpec, Path, str]] = {}
    try:
        while pending or active:
            while pending and len(active) < workers:
                spec = pending.popleft()
                scratch = scratch_dir(runs_dir, f"work-{spec.run_id}")
                attempt = uuid.uuid4().hex
                proc = ctx.Process(
                    target=_process_worker,
                    args=(job, spec.to_dict(), str(runs_dir), str(scratch), attempt,
                          os.getpid()),
                    name=f"qlk-run-{spec.run_id}",
                )
                with _worker_threads(workers), _sigint_ignored_by_children(start_method):
                    proc.start()
                active[proc.sentinel] = (proc, spec, scratch, attempt)
            ready = multiprocessing.connection.wait(list(active), timeout=1.0)
            for sentinel in ready:
                proc, spec, scratch, attempt = active.pop(sentinel)
                proc.join()
                if read_attempt(runs_dir, spec) != attempt:  # died before committing
                    for left in runs_dir.glob(f".*@{proc.pid}-*"):  # its half-made commit
                        shutil.rmtree(left, ignore_errors=True)
                    commit_run(runs_dir, spec, _died(spec, scratch, proc.exitcode, attempt))
                shutil.rmtree(scratch, ignore_errors=True)
                on_finish(spec)
    finally:
        for proc, _spec, scratch, _attempt in active.values():
            if proc.is_alive():
                proc.terminate()
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
                proc.join()
            shutil.rmtree(scratch, ignore_errors=True)


# ------------------------------------------------------------------ collection
def collect_tables(runs_dir: str | Path, specs: Sequence[RunSpec], out_dir: str | Path
                   ) -> tuple[str, ...]:
    """Concatenate every done run's ``<table>.csv`` into ``out_dir/tables/<table>.csv``.

    Rows keep their text exactly; the key columns ``run_id, seed, scenario, model, demand`` are
    put in front; runs appear in grid order. Columns missing in a run are left empty. Also
    writes ``out_dir/runs.csv`` (one row per run: key columns, status, error, wall_s).

    Returns:
        The collected table names.
    """
    runs_dir, out_dir = Path(runs_dir), Path(out_dir)
    tables: dict[str, tuple[list[str], list[dict[str, str]]]] = {}
    summary = []
    for spec in specs:
        st = run_status(runs_dir, spec)
        d = runs_dir / spec.run_id
        info: dict[str, Any] = {}
        if st != "missing":
            try:
                info = json.loads((d / STATUS_FILE).read_text())
            except (OSError, ValueError):
                info = {}
        key = {"run_id": spec.run_id, "seed": str(spec.seed), "scenario": spec.scenario,
               "model": spec.model, "demand": f"{spec.demand:g}"}
        summary.append({**key, "status": st, "error": info.get("error", ""),
                        "wall_s": str(info.get("wall_s", ""))})
        if st != "done":
            continue
        for p in sorted(d.glob("*.csv")):
            with p.open(newline="") as fh:
                reader = csv.DictReader(fh)
                header = list(reader.fieldnames or [])
                cols, rows = tables.setdefault(p.stem, ([], []))
                for c in header:
                    if c not in cols and c not in KEY_COLUMNS:
                        cols.append(c)
                for row in reader:
                    rows.append({**row, **key})
    for name, (cols, rows) in tables.items():
        write_atomic(out_dir / "tables" / f"{name}.csv",
                     csv_text([*KEY_COLUMNS, *cols], rows, extra="ignore"))
    write_atomic(out_dir / "runs.csv",
                 csv_text([*KEY_COLUMNS, "status", "error", "wall_s"], summary, extra="ignore"))
    return tuple(sorted(tables))


# ------------------------------------------------------------------ driver
def pending_runs(specs: Sequence[RunSpec], runs_dir: str | Path, *, resume: bool
                 ) -> list[RunSpec]:
    """The runs a batch would execute: all, or with ``resume`` those not done."""
    return [s for s in specs if not resume or run_status(runs_dir, s) != "done"]


def run_batch(
    specs: Sequence[RunSpec],
    job: JobFn | str,
    out_dir: str | Path,
    *,
    workers: int = 1,
    resume: bool = False,
    backend: str = "process",
    address: str = "",
    progress: bool = True,
    start_method: str = "spawn",
) -> BatchSummary:
    """Execute a batch of runs and collect their tables.

    Args:
        specs: The runs (e.g. from :func:`make_grid`).
        job: Job function (importable at top level, so worker processes can load it) or its
            ``"module:function"`` name.
        out_dir: Batch folder.
        workers: Runs in parallel.
        resume: Run only runs that are missing, failed or changed; otherwise run all (each
            finished run replaces its old folder atomically).
        backend: ``"process"`` (worker processes on this machine) or ``"ray"``.
        address: Ray cluster address (``""`` = the running or a new local instance).
        progress: Show a progress bar (tqdm, on stderr).
        start_method: ``multiprocessing`` start method of the process backend.

    Raises:
        ValueError: on a bad ``workers`` or ``backend``.
    """
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    if backend not in ("process", "ray"):
        raise ValueError(f"backend: expected process or ray, got {backend!r}")
    out_dir = Path(out_dir)
    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    sweep_stale(runs_dir)  # scratch of dead batches; a live batch's scratch is left alone
    write_atomic(out_dir / "batch.json", json.dumps(
        {"runs": [s.to_dict() for s in specs], "backend": backend, "workers": workers},
        indent=2, sort_keys=True) + "\n")
    todo = pending_runs(specs, runs_dir, resume=resume)
    skipped = len(specs) - len(todo)

    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc="batch", unit="run", disable=None if progress else True,
               file=sys.stderr)  # fmt: skip
    n_failed = 0
    rerun = 0

    def on_finish(spec: RunSpec) -> None:
        nonlocal n_failed
        if run_status(runs_dir, spec) != "done":
            n_failed += 1
            bar.write(f"run {spec.run_id} failed (see {runs_dir / spec.run_id / LOG_FILE})")
        bar.set_postfix(failed=n_failed)
        bar.update(1)

    try:
        if backend == "process":
            _run_processes(job, todo, runs_dir, workers=workers, on_finish=on_finish,
                           start_method=start_method)
        else:
            from bridge.pipeline.ray_backend import run_ray

            rerun = run_ray(job, todo, runs_dir, workers=workers, address=address,
                            on_finish=on_finish, log=bar.write)
    finally:
        bar.close()
        tables = collect_tables(runs_dir, specs, out_dir)
    failed = tuple(s.run_id for s in specs if run_status(runs_dir, s) != "done")
    return BatchSummary(len(specs), len(todo), skipped, failed, out_dir, tables, rerun)
