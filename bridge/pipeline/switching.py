"""Known drivers whose level changes during an interaction: both models learned, side by side.

An experiment with ``[experiment.switching] recordings`` (``qlk-sumo run``; the config is
:class:`bridge.pipeline.config.SwitchingConfig`) runs, for every switch probability
``rho_true`` in ``recordings`` and every model of :data:`MODELS`, one ordinary run
(:func:`bridge.pipeline.stages.run_experiment`) in ``RUN/stages/rho<rho_true>_<model>/``:
the known drivers of ``[experiment.drivers]`` recorded with ``level_switch = rho_true``,
their controlled pairs extracted, ours learned with fixed levels (``fixed``: the paper's
model) or with ``[experiment.learner] level_switch`` (``markov``), replayed and analysed.
The two models of one ``rho_true`` share the recording and the extraction (the ``markov``
run starts from copies of the ``fixed`` run's stages, which its manifests accept as up to
date).

Written into ``RUN/``:

* ``recovery.csv``: one row per recording and model (:func:`recovery_row`): ``rho_true``,
  ``model``, ``algorithm`` (``qlk`` or ``qlk-markov``), ``rho`` (learned; empty for the
  fixed model), ``pcc``, ``scc``, ``level_accuracy`` (per interaction, eq. 5 at the learned
  weights), ``step_level_accuracy`` (the share of steps whose smoothed MAP level is the
  level the car acted at, over every extracted interaction) and its test-split value,
  ``heldout_loglik_per_step`` (the test interactions' log-likelihood with the level paths
  summed out, per step) and ``train_loglik_per_step``;
* ``table1.csv``: each run's Table I rows with ``rho_true`` and ``model`` in front;
* ``levels.csv``: every run's per-step filtered and smoothed level posteriors of the test
  interactions (:mod:`bridge.pipeline.levels`) with ``rho_true`` and ``model``;
* ``figures/levels_rho<rho_true>.png``: three test interactions under the ``markov`` model.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from bridge.pipeline.config import ExperimentConfig
from qlk.atomic import write_atomic
from qlk.tables import frame_csv

__all__ = ["MODELS", "recovery_row", "run_switching", "sub_config", "sub_dir"]

MODELS: tuple[str, ...] = ("fixed", "markov")
"""The two models learned on every recording: fixed levels, and level dynamics."""
_SHARED = ("network", "recording", "extract")
"""The stages both models of one recording share."""


def sub_dir(run_dir: Path, rho_true: float, model: str) -> Path:
    """The run folder of one recording and model."""
    return run_dir / "stages" / f"rho{rho_true:g}_{model}"


def sub_config(cfg: ExperimentConfig, rho_true: float, model: str) -> ExperimentConfig:
    """The ordinary experiment of one recording (``rho_true``) and model (module doc)."""
    switch = cfg.learner.level_switch if model == "markov" else 0.0
    return cfg.replace(
        output=str(sub_dir(Path(cfg.output), rho_true, model)),
        name=f"{cfg.name}_rho{rho_true:g}_{model}",
        drivers=cfg.drivers.replace(level_switch=rho_true),
        learner=cfg.learner.replace(level_switch=switch),
        switching=cfg.switching.replace(recordings=()),
    )


def _share_stages(src: Path, dst: Path) -> None:
    """Copy the recording's shared stages of the ``fixed`` run into the ``markov`` run."""
    for name in _SHARED:
        s, d = src / "stages" / name, dst / "stages" / name
        if s.is_dir() and not (d / "manifest.json").is_file():
            shutil.rmtree(d, ignore_errors=True)
            shutil.copytree(s, d)


def run_switching(
    cfg: ExperimentConfig,
    *,
    progress: bool = True,
    force: bool = False,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Run the switching experiment (module doc); returns the run folder.

    Raises:
        ValueError: not a switching experiment.
        StageFailed: a stage of a run failed.
    """
    from bridge.pipeline.ownership import own_output
    from bridge.pipeline.stages import run_experiment

    if not cfg.switching.enabled:
        raise ValueError("experiment.switching.recordings: expected at least one recording")
    sink = log or (lambda m: print(m, flush=True))
    run_dir = Path(cfg.output)
    rows, tables, levels = [], [], []
    with own_output(run_dir, log=sink):
        _write_json(run_dir / "experiment.json", cfg.to_dict())
    for rho_true in cfg.switching.recordings:
        for model in MODELS:
            sub = sub_config(cfg, rho_true, model)
            sink(f"switching: recording rho = {rho_true:g}, model {model} -> {sub.output}")
            if model != MODELS[0]:
                _share_stages(sub_dir(run_dir, rho_true, MODELS[0]), Path(sub.output))
            out = run_experiment(sub, progress=progress, force=force, log=sink)
            rows.append(recovery_row(out, rho_true, model, backend=cfg.learner.backend.value))
            tables.append(_tagged(out / "table1.csv", rho_true, model))
            levels.append(_tagged(out / "stages" / "learn" / "levels.csv", rho_true, model))
    with own_output(run_dir, log=sink):
        _write_tables(run_dir, rows, tables, levels, figures=cfg.report.figures)
    return run_dir


def _tagged(path: Path, rho_true: float, model: str) -> pd.DataFrame:
    if not path.is_file():
        return pd.DataFrame()
    df = pd.read_csv(path)
    df.insert(0, "model", model)
    df.insert(0, "rho_true", rho_true)
    return df


def recovery_row(
    run: Path, rho_true: float, model: str, *, backend: str = "fast"
) -> dict[str, Any]:
    """The ``recovery.csv`` row of one finished run (module doc)."""
    from bridge.pipeline.levels import acting_levels, level_scores, level_table, with_acting_levels
    from qlk.model import load_model

    rec = pd.read_csv(run / "recovery.csv")
    qlk = rec[rec["algorithm"] == "qlk"].iloc[0]
    path = run / "stages" / "learn" / "models" / "qlk.json"
    learned = load_model(path)
    extract = run / "stages" / "extract"
    table, marginal = level_table(path, extract, split=None, backend=backend)
    table = with_acting_levels(table, acting_levels(extract))
    every = level_scores(table, marginal)
    test = table[table["split"] == "test"]
    train = table[table["split"] == "train"]
    held = level_scores(test, {k: v for k, v in marginal.items() if k in set(test.interaction_id)})
    fit = level_scores(train, {k: v for k, v in marginal.items() if k in set(train.interaction_id)})
    rho = learned.level_switch
    return {
        "rho_true": rho_true, "model": model,
        "algorithm": "qlk-markov" if model == "markov" else "qlk",
        "rho": "" if not rho else " ".join(f"{x:.4f}" for x in rho),
        "pcc": float(qlk["pcc"]), "scc": float(qlk["scc"]),
        "level_accuracy": float(qlk["level_accuracy"]),
        "step_level_accuracy": every["step_level_accuracy"],
        "step_level_accuracy_merger": every["step_level_accuracy_merger"],
        "step_level_accuracy_target": every["step_level_accuracy_target"],
        "step_level_accuracy_test": held["step_level_accuracy"],
        "heldout_loglik_per_step": held["loglik_per_step"],
        "train_loglik_per_step": fit["loglik_per_step"],
        "n_demonstrations": int(qlk["n_demonstrations"]), "n_steps": int(every["n_steps"]),
        "n_test_steps": int(held["n_steps"]),
    }  # fmt: skip


def _write_json(path: Path, data: Any) -> None:
    import json

    write_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _csv(df: pd.DataFrame, path: Path) -> Path:
    return write_atomic(path, frame_csv(df))


def _write_tables(
    run_dir: Path,
    rows: list[dict[str, Any]],
    tables: list[pd.DataFrame],
    levels: list[pd.DataFrame],
    *,
    figures: bool,
) -> None:
    """``recovery.csv``, ``table1.csv``, ``levels.csv`` and the level figures (module doc)."""
    from bridge.pipeline.levels import plot_level_paths

    _csv(pd.DataFrame(rows), run_dir / "recovery.csv")
    _csv(pd.concat([t for t in tables if len(t)], ignore_index=True), run_dir / "table1.csv")
    lv = pd.concat([t for t in levels if len(t)], ignore_index=True)
    _csv(lv, run_dir / "levels.csv")
    if not figures:
        return
    for rho_true, group in lv[lv["model"] == "markov"].groupby("rho_true", sort=True):
        plot_level_paths(group, run_dir / "figures" / f"levels_rho{rho_true:g}.png",
                         title=f"learned level dynamics on the rho = {rho_true:g} recording "
                         "(solid: smoothed, dashed: filtered; dots: acting level)")  # fmt: skip
