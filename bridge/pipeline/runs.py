"""A run of a batch: its spec, its execution in a scratch folder and its atomic commit.

A *run* is one (seed, scenario, model, demand level) combination, described by a
:class:`RunSpec`. A *job* is a function ``job(spec, out_dir) -> None`` that writes the run's
tables as CSV files into ``out_dir`` (one file per table, e.g. ``interactions.csv``).
:func:`execute_run` runs a job and captures its files, log and error in a :class:`RunOutcome`;
:func:`commit_run` writes the run's folder (``spec.json``, ``status.json``, ``log.txt``, the
tables and, for a successful run, the ``DONE`` marker) in one ``os.replace`` of a fully written
scratch folder. This module sits below both batch backends (:mod:`bridge.pipeline.batch`,
:mod:`bridge.pipeline.ray_backend`).
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import sys
import tempfile
import time
import traceback
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.pipeline.ownership import scratch_dir

__all__ = [
    "DONE_MARKER",
    "KEY_COLUMNS",
    "LOG_FILE",
    "STATUS_FILE",
    "THREAD_VARS",
    "JobFn",
    "RunOutcome",
    "RunSpec",
    "commit_run",
    "execute_run",
    "read_attempt",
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



THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
"""Thread-pool sizes set for each worker unless the user set them (process backend:
``cpu_count // workers``, Ray: 1)."""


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
    tmp = scratch_dir(runs_dir, f"tmp-{spec.run_id}")
    try:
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
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    final = runs_dir / spec.run_id
    if final.exists():
        trash = runs_dir / f".old-{spec.run_id}@{os.getpid()}-{uuid.uuid4().hex[:8]}"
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


def read_attempt(runs_dir: Path, spec: RunSpec) -> str:
    """The attempt token in a run's ``status.json`` (``""`` if none)."""
    try:
        return str(json.loads((runs_dir / spec.run_id / STATUS_FILE).read_text())["attempt"])
    except (OSError, ValueError, KeyError):
        return ""


