"""What every stage function gets (:class:`Context`) and the errors stages raise.

This module sits below :mod:`bridge.pipeline.stages` and the stage modules
(:mod:`~bridge.pipeline.learning`, :mod:`~bridge.pipeline.simulation`,
:mod:`~bridge.pipeline.analysis`), so that they import it and not each other.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from bridge.pipeline.config import ExperimentConfig

__all__ = ["Context", "StageFailed", "StageUnavailable", "run_record"]


class StageUnavailable(RuntimeError):
    """A stage needs an API of another part of the project that does not exist yet."""


class StageFailed(RuntimeError):
    """A stage could not finish: simulation runs failed, or a sub-command failed.

    The message names what failed and where its log is; the outputs that did finish are kept
    (a rerun retries only what failed). The command line exits with code 3.
    """


@dataclass(frozen=True)
class Context:
    """What every stage function gets."""

    config: ExperimentConfig
    """The experiment."""
    run_dir: Path
    """The experiment's output folder."""
    progress: bool
    """Show progress bars."""
    resume: bool = True
    """Simulation batch: keep finished runs."""
    log: Callable[[str], None] = print
    """Where stage messages go."""

    def stage_dir(self, name: str) -> Path:
        """``RUN/stages/<name>``."""
        return self.run_dir / "stages" / name


def run_record(args: list[str], what: str, *, cwd: Path | None = None) -> str:
    """Run ``qlk-sumo record ARGS`` in a child process; return its last line of output.

    A separate process: the pipeline does not import the command line above it, and
    libsumo's one simulation per process stays out of this one. ``cwd``: the folder it runs
    in; a stage passes its own (scratch) folder and paths relative to it, so that the
    recording's ``recording.json`` names no scratch path and a rerun writes the same file.

    Raises:
        StageFailed: the recording failed (names ``what``, its exit code and last message).
    """
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "bridge.cli", "record", *args]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=cwd)
    if res.returncode != 0:
        msg = (res.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise StageFailed(f"{what}: qlk-sumo record failed with exit code {res.returncode}: "
                          f"{msg}")
    lines = res.stdout.strip().splitlines()
    return lines[-1] if lines else ""
