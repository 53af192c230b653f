"""The Ray backend of :func:`bridge.pipeline.batch.run_batch`.

Each run is one Ray task on a worker that runs a single task (``max_calls=1``: libsumo holds
one simulation per process) and never retries (a failure is recorded, not hidden). The task
runs :func:`bridge.pipeline.runs.execute_run` in a scratch folder on whatever node it lands on
and returns the run's files, log and status to the driver, which commits the run folder
exactly as the process backend does; so the cluster needs no shared file system, and the
results are identical to the process backend's.

A run lost with its node (the node died, or the worker crashed and a node of the cluster died
or stopped answering while the run was in flight) is submitted again, at most
:data:`MAX_RERUNS` times, and the batch says how many runs it reran; a worker that crashes on a
node that stays alive is a failed run, as on the process backend (a rerun with ``resume``
retries it).

``address=""`` uses the Ray instance already initialised in this process, or starts a local
one; any other address is passed to ``ray.init(address=...)`` (e.g. ``"auto"`` or
``"ray://head:10001"``).
"""

from __future__ import annotations

import os
import socket
import sys
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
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

__all__ = ["MAX_RERUNS", "run_ray"]

MAX_RERUNS = 3
"""Times one run is submitted again after it was lost with a node."""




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


@dataclass
class _Flight:
    """A submitted run: its spec, attempt token, dead nodes at submission and reruns so far."""

    spec: RunSpec
    attempt: str
    dead_before: int
    reruns: int


def _nodes() -> tuple[int, list[tuple[str, int]]]:
    """The cluster's dead nodes (count) and the raylet addresses of its live ones."""
    import ray

    nodes = ray.nodes()
    live = [(str(n.get("NodeManagerAddress", "")), int(n.get("NodeManagerPort", 0)))
            for n in nodes if n.get("Alive", True)]
    return sum(not n.get("Alive", True) for n in nodes), live


def _reachable(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=1.0):
            return True
    except OSError:
        return False


def _lost_with_node(exc: Exception, flight: _Flight) -> bool:
    """Whether a task's error means its node died (not the job, nor a worker on a live node).

    A worker whose node dies reports :class:`ray.exceptions.WorkerCrashedError` before the
    cluster marks the node dead; a node whose raylet no longer answers counts as dead.
    """
    import ray

    if isinstance(exc, ray.exceptions.NodeDiedError | ray.exceptions.LocalRayletDiedError
                  | ray.exceptions.ObjectLostError):
        return True
    if not isinstance(exc, ray.exceptions.WorkerCrashedError):
        return False
    dead, live = _nodes()
    return dead > flight.dead_before or not all(_reachable(h, p) for h, p in live)


def _failed(exc: Exception, attempt: str) -> RunOutcome:
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return RunOutcome("failed", f"{type(exc).__name__}: {first}", {}, str(exc), 0.0, attempt)


def run_ray(
    job: JobFn | str,
    todo: Sequence[RunSpec],
    runs_dir: str | Path,
    *,
    workers: int,
    address: str = "",
    on_finish: Callable[[RunSpec], None],
    log: Callable[[str], None] = print,
) -> int:
    """Execute ``todo`` as Ray tasks, at most ``workers`` at a time, committing each result.

    Args:
        job: Job function or its ``"module:function"`` name.
        todo: Runs to execute.
        runs_dir: The batch's ``runs`` folder (on the driver).
        workers: Tasks in flight at once.
        address: Ray address; ``""`` = current or new local instance.
        on_finish: Called on the driver after each run is committed.
        log: Where the line on runs rerun after a lost node goes.

    Returns:
        How many runs were submitted again because they were lost with a node.
    """
    import ray

    started = _init(address, workers)
    try:
        remote = ray.remote(num_cpus=1, max_calls=1, max_retries=0)(_task)
        rerun = _drive(remote, job, list(todo), Path(runs_dir), workers, on_finish)
    finally:
        if started:
            ray.shutdown()
    if rerun:
        log(f"batch: {len(rerun)} run(s) lost with a Ray node were rerun "
            f"({', '.join(sorted(rerun)[:3])}{', ...' if len(rerun) > 3 else ''})")
    return len(rerun)


def _drive(remote: Any, job: JobFn | str, pending: list[RunSpec], runs_dir: Path,
           workers: int, on_finish: Callable[[RunSpec], None]) -> set[str]:
    """Keep ``workers`` tasks in flight until every run is committed; return the rerun ids."""
    import ray

    in_flight: dict[Any, _Flight] = {}
    rerun: set[str] = set()
    reruns: dict[str, int] = {}
    try:
        while pending or in_flight:
            while pending and len(in_flight) < workers:
                spec = pending.pop(0)
                attempt = uuid.uuid4().hex
                flight = _Flight(spec, attempt, _nodes()[0], reruns.get(spec.run_id, 0))
                in_flight[remote.remote(job, spec.to_dict(), attempt)] = flight
            done, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in done:
                flight = in_flight.pop(ref)
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as exc:  # a worker or node died, a task error
                    if flight.reruns < MAX_RERUNS and _lost_with_node(exc, flight):
                        reruns[flight.spec.run_id] = flight.reruns + 1
                        rerun.add(flight.spec.run_id)
                        pending.insert(0, flight.spec)
                        continue
                    outcome = _failed(exc, flight.attempt)
                commit_run(runs_dir, flight.spec, outcome)
                on_finish(flight.spec)
    finally:
        for ref in in_flight:
            ray.cancel(ref, force=True)
    return rerun
