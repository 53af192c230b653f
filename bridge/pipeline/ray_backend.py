"""The Ray backend of :func:`bridge.pipeline.batch.run_batch`.

Each run is one Ray task on a worker that runs a single task (``max_calls=1``: libsumo holds
one simulation per process) and never retries (a failure is recorded, not hidden). The task
runs :func:`bridge.pipeline.runs.execute_run` in a scratch folder on whatever node it lands on
and returns the run's files, log and status to the driver, which commits the run folder
exactly as the process backend does; so the cluster needs no shared file system, and the
results are identical to the process backend's.

``address=""`` uses the Ray instance already initialised in this process, or starts a local
one; any other address is passed to ``ray.init(address=...)`` (e.g. ``"auto"`` or
``"ray://head:10001"``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from bridge.pipeline.runs import (
    THREAD_VARS,
    JobFn,
    RunOutcome,
    RunSpec,
    commit_run,
    execute_run,
)

__all__ = ["run_ray"]


def _task(job: JobFn | str, spec_d: dict[str, Any], attempt: str) -> RunOutcome:
    # Each task holds one CPU (num_cpus=1) in a fresh worker (max_calls=1): one thread per
    # pool, as the process backend gives each worker its share, unless the user set them.
    # Set before the job imports numba or starts OpenMP, which read them once.
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    return execute_run(job, RunSpec.from_dict(spec_d), attempt=attempt)


def _init(address: str, workers: int) -> bool:
    """Connect to Ray; return whether this call started (and so must stop) the instance."""
    import ray

    if ray.is_initialized():
        return False
    # Workers of a local instance must import the same code as the driver (the job function
    # may live in any module on the driver's path).
    env = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
    if address:
        ray.init(address=address, runtime_env=env, log_to_driver=False)
    else:
        ray.init(num_cpus=workers, include_dashboard=False, runtime_env=env,
                 log_to_driver=False)
    return True


def run_ray(
    job: JobFn | str,
    todo: Sequence[RunSpec],
    runs_dir: str | Path,
    *,
    workers: int,
    address: str = "",
    on_finish: Callable[[RunSpec], None],
) -> None:
    """Execute ``todo`` as Ray tasks, at most ``workers`` at a time, committing each result.

    Args:
        job: Job function or its ``"module:function"`` name.
        todo: Runs to execute.
        runs_dir: The batch's ``runs`` folder (on the driver).
        workers: Tasks in flight at once.
        address: Ray address; ``""`` = current or new local instance.
        on_finish: Called on the driver after each run is committed.
    """
    import uuid

    import ray

    started = _init(address, workers)
    try:
        remote = ray.remote(num_cpus=1, max_calls=1, max_retries=0)(_task)
        pending = list(todo)
        in_flight: dict[Any, tuple[RunSpec, str]] = {}
        try:
            while pending or in_flight:
                while pending and len(in_flight) < workers:
                    spec = pending.pop(0)
                    attempt = uuid.uuid4().hex
                    ref = remote.remote(job, spec.to_dict(), attempt)
                    in_flight[ref] = (spec, attempt)
                done, _ = ray.wait(list(in_flight), num_returns=1)
                for ref in done:
                    spec, attempt = in_flight.pop(ref)
                    try:
                        outcome = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # worker crashed, task error
                        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                        outcome = RunOutcome("failed", f"{type(exc).__name__}: {first}", {},
                                             str(exc), 0.0, attempt)
                    commit_run(runs_dir, spec, outcome)
                    on_finish(spec)
        finally:
            for ref in in_flight:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()
