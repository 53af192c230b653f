"""The fault campaign's fixtures: a tiny experiment, its finished reference run, and helpers.

Every probe runs ``qlk-sumo`` as a user would (a separate process, ``python -m
bridge.cli``), on the smallest experiment of ``tests/bridge/pipeline`` (4 + 2 merge pairs,
the 25 x 4 x 25 x 3 x 3 grid, ql-k only, one iteration, two simulation seeds). Faults come from
outside (signals, a second process, a broken ``libsumo`` on ``PYTHONPATH``) or from
``inject/sitecustomize.py`` (a full or read-only folder, see there).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest

from tests.procs import sigint_default

ROOT = Path(__file__).resolve().parents[2]
INJECT = Path(__file__).resolve().parent / "inject"

TINY = """\
[experiment]
name = "tiny"
output = "{out}"

[experiment.data]
n_train = 4
n_test = 2

[experiment.grid]
n_x1 = 25
n_x2 = 25
n_v1 = 3
n_v2 = 3
accelerations = [-12.0, 0.0, 12.0]

[experiment.learner]
algorithms = ["qlk"]
max_iter = 1
restarts = 1

[experiment.simulation]
seeds = [0, 1]

[experiment.batch]
workers = {workers}
"""

TABLES = ("table1.csv", "table1_runs.csv", "history.csv", "weights.csv",
          "sim_interactions.csv", "stages/simulate/tables/steps.csv",
          "stages/simulate/tables/interactions.csv", "stages/analyse/analysis.csv",
          "stages/learn/history.csv", "stages/learn/models/qlk.json",
          "stages/extract/interactions.csv", "stages/extract/trajectories.csv")
"""Result files that must be byte-identical between a disturbed-then-rerun run and a clean one
(``sim_runs.csv`` holds wall times, compared without them by :func:`tables`)."""

RUNS = ("dr_chn_merging_zs__qlk__d1__s0", "dr_chn_merging_zs__qlk__d1__s1")
"""The tiny experiment's simulation runs."""


def toml(path: Path, out: Path, *, workers: int = 2) -> Path:
    """Write the tiny experiment with output ``out``."""
    path.write_text(TINY.format(out=out, workers=workers))
    return path


def qlk_env(**extra: str) -> dict[str, str]:
    """The environment of a ``qlk-sumo`` process (optionally with fault injection)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("QLK_FAULT_", "QLK_SUMO"))}
    env.update(extra)
    return env


def faulty_env(**faults: str) -> dict[str, str]:
    """Environment with ``inject/`` on ``PYTHONPATH`` and the given ``QLK_FAULT_*`` settings."""
    path = os.pathsep.join(p for p in (str(INJECT), os.environ.get("PYTHONPATH", "")) if p)
    return qlk_env(PYTHONPATH=path, **faults)


def cmd(*args: str | Path) -> list[str]:
    """The command line of ``qlk-sumo ARGS`` in this interpreter."""
    return [sys.executable, "-m", "bridge.cli", *map(str, args)]


def qlk(*args: str | Path, env: dict[str, str] | None = None, timeout: float = 600,
        cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    """Run ``qlk-sumo ARGS`` to the end."""
    return subprocess.run(cmd(*args), capture_output=True, text=True, cwd=cwd,
                          env=env or qlk_env(), timeout=timeout, check=False)


def start(*args: str | Path, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    """Start ``qlk-sumo ARGS`` in the background."""
    return subprocess.Popen(cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT, env=env or qlk_env(),
                            preexec_fn=sigint_default)  # fmt: skip


def error_line(res: subprocess.CompletedProcess[str] | tuple[int, str, str], command: str,
               code: int) -> str:
    """Assert the exit code, no traceback and exactly one error line; return that line."""
    rc, err = (res.returncode, res.stderr) if not isinstance(res, tuple) else (res[0], res[2])
    assert rc == code, err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith(f"qlk-sumo {command}: ")]
    assert len(lines) == 1, err
    return lines[0]


def wait_for(predicate: Callable[[], object], *, timeout: float = 120.0, what: str = "") -> None:
    """Poll ``predicate`` every 10 ms until it is true."""
    t_end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def kill(proc: subprocess.Popen[str], sig: int = signal.SIGKILL) -> tuple[int, str, str]:
    """Send ``sig`` and collect the process (exit code, stdout, stderr)."""
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err


def tables(run: Path) -> dict[str, bytes]:
    """The result files of :data:`TABLES` (missing ones as ``b""``) and ``sim_runs.csv``
    without its wall times."""
    out = {name: (run / name).read_bytes() if (run / name).exists() else b"" for name in TABLES}
    sim_runs = run / "sim_runs.csv"
    if sim_runs.exists():
        rows = [ln.rsplit(",", 1)[0] for ln in sim_runs.read_text().splitlines()]
        out["sim_runs.csv"] = "\n".join(rows).encode()
    return out


def copy_run(src: Path, dst: Path, *, drop: Sequence[str] = ()) -> Path:
    """Copy a run folder (``cp -a``) and remove the stage folders in ``drop``."""
    shutil.copytree(src, dst, symlinks=True)
    for stage in drop:
        shutil.rmtree(dst / "stages" / stage)
    return dst


def attempt(run: Path, run_id: str) -> str:
    """The attempt token of a committed simulation run (changes when the run reruns)."""
    import json

    return str(json.loads((run / "stages/simulate/runs" / run_id / "status.json").read_text())
               ["attempt"])


def shared_folder(factory: pytest.TempPathFactory, name: str,
                  build: Callable[[Path], None]) -> Path:
    """``build(folder)`` once for every test worker of the run (pytest-xdist), then reused.

    The workers share the run's base temporary folder; a lock file there makes the first
    worker build and the others wait for it. A failed build is retried by the next worker.
    """
    import fcntl

    root = factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the base folder shared by the workers
    folder, done = root / name, root / f"{name}.built"
    with (root / f"{name}.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            build(folder)
            done.write_text("")
    return folder


@pytest.fixture(scope="session")
def upstream(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny experiment up to and including ``learn`` (no SUMO yet)."""
    pytest.importorskip("libsumo")

    def build(base: Path) -> None:
        res = qlk("run", toml(base / "up.toml", base / "upstream"), "--stage", "learn",
                  "--quiet")
        assert res.returncode == 0, res.stderr

    return shared_folder(tmp_path_factory, "faults-upstream", build) / "upstream"


@pytest.fixture(scope="session")
def reference(upstream: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny experiment finished undisturbed (the tables every rerun must reproduce)."""

    def build(base: Path) -> None:
        out = copy_run(upstream, base / "run")
        res = qlk("run", toml(base / "ref.toml", out), "--quiet")
        assert res.returncode == 0, res.stderr
        assert all(tables(out).values())

    return shared_folder(tmp_path_factory, "faults-reference", build) / "run"


@pytest.fixture
def readonly() -> Iterator[Callable[[Path], dict[str, str]]]:
    """Make a folder read-only; return the environment a ``qlk-sumo`` process needs for it.

    Without root, ``chmod 555`` makes writes fail for real (``EACCES``); root writes anyway, so
    then ``inject/sitecustomize.py`` fails them as a read-only mount does (``EROFS``).
    """
    made: list[Path] = []

    def make(folder: Path) -> dict[str, str]:
        folder.mkdir(parents=True, exist_ok=True)
        if os.geteuid() != 0:
            folder.chmod(0o555)
            made.append(folder)
            return qlk_env()
        return faulty_env(QLK_FAULT_EROFS=str(folder))

    yield make
    for folder in made:
        folder.chmod(0o755)
