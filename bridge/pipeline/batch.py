"""Batch runs: a grid of independent runs executed in worker processes (or on Ray).

A *run* is one (seed, scenario, model, demand level) combination, described by a
:class:`RunSpec`. A *job* is a function ``job(spec, out_dir) -> None`` that writes the run's
tables as CSV files into ``out_dir`` (one file per table, e.g. ``interactions.csv``). libsumo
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
"""

from __future__ import annotations

import contextlib
import csv
import importlib
import io
import json
import multiprocessing as mp
import multiprocessing.connection
import os
import shutil
import sys
import tempfile
import time
import traceback
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qlk.atomic import write_atomic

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
    "run_batch",
    "run_identity",
    "run_status",
]

DONE_MARKER = "DONE"
SPEC_FILE = "spec.json"
STATUS_FILE = "status.json"
LOG_FILE = "log.txt"
_RESERVED = {DONE_MARKER, SPEC_FILE, STATUS_FILE, LOG_FILE}
KEY_COLUMNS = ("run_id", "seed", "scenario", "model", "demand")
"""Columns put in front of every collected table."""

JobFn = Callable[["RunSpec", Path], None]
"""A job: ``job(spec, out_dir)`` writes the run's ``<table>.csv`` files into ``out_dir``."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a batch."""

    run_id: str
    """Unique id, also the run's folder name."""
    seed: int
    """Seed of the run (SUMO ``--seed`` and the controllers' generator)."""
    scenario: str
    """Scenario name."""
    model: str
    """Model name (e.g. the learning algorithm whose model drives the pair)."""
    demand: float
    """Background demand level (factor of the scenario's flows)."""
    params: Mapping[str, Any] = field(default_factory=dict)
    """Extra JSON-compatible settings passed to the job (paths, options)."""

    def __post_init__(self) -> None:
        if not self.run_id or any(c in self.run_id for c in "/\\") or self.run_id.startswith("."):
            raise ValueError(f"run_id: expected a plain folder name, got {self.run_id!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {self.seed!r}")
        object.__setattr__(self, "demand", float(self.demand))
        object.__setattr__(self, "params", json.loads(json.dumps(dict(self.params))))

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible form (also written to ``spec.json``)."""
        return {
            "run_id": self.run_id,
            "seed": self.seed,
            "scenario": self.scenario,
            "model": self.model,
            "demand": self.demand,
            "params": dict(self.params),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunSpec:
        """Inverse of :meth:`to_dict`."""
        return cls(
            run_id=str(d["run_id"]),
            seed=int(d["seed"]),
            scenario=str(d["scenario"]),
            model=str(d["model"]),
            demand=float(d["demand"]),
            params=dict(d.get("params", {})),
        )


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
        scenarios: Scenario names.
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
                        run_id=f"{scenario}__{model}__d{float(level):g}__s{int(seed)}",
                        seed=int(seed), scenario=scenario, model=model, demand=float(level),
                        params=p,
                    ))
    ids = [s.run_id for s in out]
    if len(set(ids)) != len(ids):
        raise ValueError("batch grid: duplicate runs (repeated seeds, models or demand levels)")
    return tuple(out)


@dataclass(frozen=True)
class RunOutcome:
    """What a worker produced for one run (serialisable, so it can come back from Ray)."""

    status: str
    """``"done"`` or ``"failed"``."""
    error: str
    """Error message (``""`` when done)."""
    files: dict[str, bytes]
    """Output file name -> content."""
    log: str
    """Everything the run printed."""
    wall_s: float
    """Wall time of the job [s]."""
    attempt: str = ""
    """Attempt token (written to ``status.json``)."""


def _resolve_job(job: JobFn | str) -> JobFn:
    if callable(job):
        return job
    module, _, name = str(job).partition(":")
    obj: Any = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj  # type: ignore[no-any-return]


class _FdRedirect:
    """Redirect the process's fd 1 and 2 (C++ output too) into a file for a while."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> _FdRedirect:
        sys.stdout.flush()
        sys.stderr.flush()
        self.fh = self.path.open("wb")
        self.saved = (os.dup(1), os.dup(2))
        os.dup2(self.fh.fileno(), 1)
        os.dup2(self.fh.fileno(), 2)
        return self

    def __exit__(self, *exc: object) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(self.saved[0], 1)
        os.dup2(self.saved[1], 2)
        os.close(self.saved[0])
        os.close(self.saved[1])
        self.fh.close()


def execute_run(job: JobFn | str, spec: RunSpec, scratch: str | Path | None = None,
                *, attempt: str = "") -> RunOutcome:
    """Run one job in a scratch folder and capture its outputs, log and error.

    Exceptions of the job are caught and turned into a ``failed`` outcome (with traceback in
    the log); ``KeyboardInterrupt`` and ``SystemExit`` propagate.

    Args:
        job: The job function, or its ``"module:function"`` name.
        spec: The run.
        scratch: Scratch folder (created; default a fresh temporary folder, removed afterwards).
        attempt: Attempt token recorded with the outcome.
    """
    own = scratch is None
    base = Path(tempfile.mkdtemp(prefix="qlk-run-")) if scratch is None else Path(scratch)
    out_dir = base / "out"
    out_dir.mkdir(parents=True, exist_ok=True)
    log_path = base / LOG_FILE
    t0 = time.perf_counter()
    status, error = "done", ""
    try:
        with _FdRedirect(log_path):
            try:
                _resolve_job(job)(spec, out_dir)
            except Exception as exc:  # a failed run is recorded, the batch goes on
                status, error = "failed", f"{type(exc).__name__}: {exc}"
                traceback.print_exc()
        wall = time.perf_counter() - t0
        files = {}
        for p in sorted(out_dir.iterdir()):
            if p.is_file() and p.name not in _RESERVED and not p.name.startswith("."):
                files[p.name] = p.read_bytes()
        log = log_path.read_text(errors="replace")
    finally:
        if own:
            shutil.rmtree(base, ignore_errors=True)
    return RunOutcome(status, error, files, log, wall, attempt)


def commit_run(runs_dir: str | Path, spec: RunSpec, outcome: RunOutcome) -> Path:
    """Write a run's folder atomically (temporary folder, then one rename) and return it.

    A previous folder of the same run (e.g. a failed attempt) is replaced.
    """
    runs_dir = Path(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{spec.run_id}-", dir=runs_dir))
    for name, data in outcome.files.items():
        (tmp / name).write_bytes(data)
    (tmp / LOG_FILE).write_text(outcome.log)
    (tmp / SPEC_FILE).write_text(json.dumps(spec.to_dict(), indent=2, sort_keys=True) + "\n")
    status = {"status": outcome.status, "error": outcome.error,
              "wall_s": round(outcome.wall_s, 3), "attempt": outcome.attempt}
    (tmp / STATUS_FILE).write_text(json.dumps(status, indent=2, sort_keys=True) + "\n")
    if outcome.status == "done":
        (tmp / DONE_MARKER).write_text("")
    for p in tmp.iterdir():
        with p.open("rb") as fh:
            os.fsync(fh.fileno())
    final = runs_dir / spec.run_id
    if final.exists():
        trash = runs_dir / f".old-{spec.run_id}-{uuid.uuid4().hex[:8]}"
        os.replace(final, trash)
        os.replace(tmp, final)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(tmp, final)
    return final


def run_identity(spec_d: Mapping[str, Any]) -> dict[str, Any]:
    """What makes two runs the same run: the spec without its input *locations*.

    A parameter ``X`` that comes with ``X_sha256`` (the content hash of the file or folder
    ``X`` names) is identified by that hash, not by its path, so a batch folder that moved
    with its inputs, or a clone at another path, resumes instead of rerunning everything.
    """
    params = dict(spec_d.get("params", {}))
    for key in [k for k in params if f"{k}_sha256" in params]:
        del params[key]
    return {**dict(spec_d), "params": params}


def run_status(runs_dir: str | Path, spec: RunSpec) -> str:
    """``"done"``, ``"failed"`` or ``"missing"`` (also when the stored spec differs)."""
    d = Path(runs_dir) / spec.run_id
    try:
        stored = json.loads((d / SPEC_FILE).read_text())
        status = json.loads((d / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return "missing"
    if run_identity(stored) != run_identity(spec.to_dict()):
        return "missing"
    if (d / DONE_MARKER).exists() and status.get("status") == "done":
        return "done"
    return "failed"


def _read_attempt(runs_dir: Path, spec: RunSpec) -> str:
    try:
        return str(json.loads((runs_dir / spec.run_id / STATUS_FILE).read_text())["attempt"])
    except (OSError, ValueError, KeyError):
        return ""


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


# ------------------------------------------------------------------ process backend
def _process_worker(job: JobFn | str, spec_d: dict[str, Any], runs_dir: str, scratch: str,
                    attempt: str) -> None:
    spec = RunSpec.from_dict(spec_d)
    outcome = execute_run(job, spec, scratch, attempt=attempt)
    commit_run(runs_dir, spec, outcome)


def _died(spec: RunSpec, scratch: Path, exitcode: int | None, attempt: str) -> RunOutcome:
    log = ""
    try:
        log = (scratch / LOG_FILE).read_text(errors="replace")
    except OSError:
        pass
    return RunOutcome("failed", f"worker process died (exit code {exitcode})", {}, log, 0.0,
                      attempt)


THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
"""Thread-pool sizes set for each worker process (unless already set by the user)."""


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
                scratch = Path(tempfile.mkdtemp(prefix=f".work-{spec.run_id}-", dir=runs_dir))
                attempt = uuid.uuid4().hex
                proc = ctx.Process(
                    target=_process_worker,
                    args=(job, spec.to_dict(), str(runs_dir), str(scratch), attempt),
                    name=f"qlk-run-{spec.run_id}",
                )
                with _worker_threads(workers):
                    proc.start()
                active[proc.sentinel] = (proc, spec, scratch, attempt)
            ready = multiprocessing.connection.wait(list(active), timeout=1.0)
            for sentinel in ready:
                proc, spec, scratch, attempt = active.pop(sentinel)
                proc.join()
                if _read_attempt(runs_dir, spec) != attempt:  # died before committing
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
                          _csv_text([*KEY_COLUMNS, *cols], rows))
    write_atomic(out_dir / "runs.csv",
                      _csv_text([*KEY_COLUMNS, "status", "error", "wall_s"], summary))
    return tuple(sorted(tables))


def _csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, str]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), restval="", extrasaction="ignore",
                       lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    return buf.getvalue()


# ------------------------------------------------------------------ driver
def _cleanup_stale(runs_dir: Path) -> None:
    """Remove temporary folders of interrupted attempts (never a committed run)."""
    for p in runs_dir.glob(".*"):
        if p.is_dir() and p.name.startswith((".tmp-", ".work-", ".old-")):
            shutil.rmtree(p, ignore_errors=True)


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
    _cleanup_stale(runs_dir)
    write_atomic(out_dir / "batch.json", json.dumps(
        {"runs": [s.to_dict() for s in specs], "backend": backend, "workers": workers},
        indent=2, sort_keys=True) + "\n")
    todo = [s for s in specs if not resume or run_status(runs_dir, s) != "done"]
    skipped = len(specs) - len(todo)

    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc="batch", unit="run", disable=None if progress else True,
               file=sys.stderr)  # fmt: skip
    n_failed = 0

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

            run_ray(job, todo, runs_dir, workers=workers, address=address, on_finish=on_finish)
    finally:
        bar.close()
        tables = collect_tables(runs_dir, specs, out_dir)
        _cleanup_stale(runs_dir)
    failed = tuple(s.run_id for s in specs if run_status(runs_dir, s) != "done")
    return BatchSummary(len(specs), len(todo), skipped, failed, out_dir, tables)
