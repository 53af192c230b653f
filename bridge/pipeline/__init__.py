"""Experiments end to end: TOML config, stage manifests, batch runs (process pool or Ray), reports.

- :mod:`bridge.pipeline.config`: experiment files -> frozen dataclasses (paper defaults).
- :mod:`bridge.pipeline.manifest`: per-stage manifests so reruns skip finished work.
- :mod:`bridge.pipeline.batch`: seeds x scenarios x models x demand levels in worker processes.
- :mod:`bridge.pipeline.ray_backend`: the same batch on a Ray cluster.
"""

from bridge.pipeline.batch import BatchSummary, RunSpec, make_grid, run_batch
from bridge.pipeline.config import ExperimentConfig, load_config, parse_config
from bridge.pipeline.manifest import hash_path, is_fresh, write_manifest

__all__ = [
    "BatchSummary",
    "ExperimentConfig",
    "RunSpec",
    "hash_path",
    "is_fresh",
    "load_config",
    "make_grid",
    "parse_config",
    "run_batch",
    "write_manifest",
]
