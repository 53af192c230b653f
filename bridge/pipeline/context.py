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

__all__ = ["Context", "StageFailed", "StageUnavailable"]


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
