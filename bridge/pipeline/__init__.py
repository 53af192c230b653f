"""Experiments end to end: TOML config, stage manifests, batch runs (process pool or Ray), reports.

- :mod:`bridge.pipeline.config`: experiment files -> frozen dataclasses (paper defaults).
- :mod:`bridge.pipeline.manifest`: per-stage manifests so reruns skip finished work.
- :mod:`bridge.pipeline.ownership`: one owner per output folder (lock), pid-owned scratch
  folders and the sweep of stale ones.
- :mod:`bridge.pipeline.context`: what every stage gets, and the stage errors.
- :mod:`bridge.pipeline.interrupts`: Ctrl-C held until a safe point of long native work.
- :mod:`bridge.pipeline.stages`: network, recording, extract, learn, simulate, analyse, report.
- :mod:`bridge.pipeline.runs`: one run of a batch: spec, execution, atomic commit.
- :mod:`bridge.pipeline.batch`: seeds x scenarios x models x demand levels in worker processes.
- :mod:`bridge.pipeline.ray_backend`: the same batch on a Ray cluster.
- :mod:`bridge.pipeline.report`: CSV tables and PNG figures of a run folder.
- :mod:`bridge.pipeline.demo`: ``qlk-sumo demo`` (``make demo``).

Importing this package is cheap: its names are imported on first use (:mod:`bridge._lazy`), and
SUMO, Ray, pandas and matplotlib inside functions.
"""

from typing import TYPE_CHECKING

from bridge._lazy import lazy_face

if TYPE_CHECKING:
    from bridge.pipeline.batch import BatchSummary, RunSpec, make_grid, run_batch
    from bridge.pipeline.config import ExperimentConfig, load_config, parse_config
    from bridge.pipeline.manifest import hash_path, is_fresh, write_manifest
    from bridge.pipeline.ownership import OutputLocked, own_output
    from bridge.pipeline.report import write_report
    from bridge.pipeline.stages import STAGES, regenerate_report, run_experiment

__all__ = [
    "STAGES",
    "BatchSummary",
    "ExperimentConfig",
    "OutputLocked",
    "RunSpec",
    "hash_path",
    "is_fresh",
    "load_config",
    "make_grid",
    "own_output",
    "parse_config",
    "regenerate_report",
    "run_batch",
    "run_experiment",
    "write_manifest",
    "write_report",
]

__getattr__, __dir__ = lazy_face(__name__, {
    "BatchSummary": "bridge.pipeline.batch", "RunSpec": "bridge.pipeline.batch",
    "make_grid": "bridge.pipeline.batch", "run_batch": "bridge.pipeline.batch",
    "ExperimentConfig": "bridge.pipeline.config", "load_config": "bridge.pipeline.config",
    "parse_config": "bridge.pipeline.config",
    "hash_path": "bridge.pipeline.manifest", "is_fresh": "bridge.pipeline.manifest",
    "write_manifest": "bridge.pipeline.manifest",
    "OutputLocked": "bridge.pipeline.ownership", "own_output": "bridge.pipeline.ownership",
    "write_report": "bridge.pipeline.report",
    "STAGES": "bridge.pipeline.stages", "regenerate_report": "bridge.pipeline.stages",
    "run_experiment": "bridge.pipeline.stages",
})  # fmt: skip
