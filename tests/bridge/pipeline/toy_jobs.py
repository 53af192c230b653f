"""Trivial batch jobs for the batch tests (importable by spawned workers and Ray workers)."""

from __future__ import annotations

import os
import signal
import time
import uuid
from pathlib import Path

import numpy as np

from bridge.pipeline.batch import RunSpec


def toy_job(spec: RunSpec, out: Path) -> None:
    """Writes two tables from the run's seed; fails, dies, sleeps or waits on request (params)."""
    p = spec.params
    if "counter" in p:
        Path(p["counter"]).mkdir(parents=True, exist_ok=True)
        (Path(p["counter"]) / f"{spec.run_id}.{uuid.uuid4().hex}").write_text("")
    print(f"running {spec.run_id}")
    if p.get("sleep"):
        time.sleep(float(p["sleep"]))
    if p.get("hold"):  # wait for the file (a test's go-ahead), at most 60 s
        t_end = time.monotonic() + 60.0
        while not Path(p["hold"]).exists() and time.monotonic() < t_end:
            time.sleep(0.05)
    if p.get("fail") or (p.get("fail_if") and Path(p["fail_if"]).exists()):
        raise RuntimeError(f"planned failure of {spec.run_id}")
    if p.get("kill_if") and Path(p["kill_if"]).exists():
        os.kill(os.getpid(), signal.SIGKILL)
    rng = np.random.default_rng(spec.seed)
    x = rng.normal(size=3)
    rows = "\n".join(f"{j},{v!r}" for j, v in enumerate(x))
    (out / "scores.csv").write_text(f"step,value\n{rows}\n")
    total = float(x.sum() * spec.demand)
    (out / "summary.csv").write_text(f"model,total\n{spec.model},{total!r}\n")


def env_job(spec: RunSpec, out: Path) -> None:
    """Writes the worker's thread-pool environment."""
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")
    rows = "\n".join(f"{v},{os.environ.get(v, '')}" for v in names)
    (out / "env.csv").write_text(f"var,value\n{rows}\n")
