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
date; ``--force`` reruns them once, in the ``fixed`` run).

Written into ``RUN/``:

* ``recovery.csv``: one row per recording and model (:func:`recovery_row`): ``rho_true``,
  ``model``, ``algorithm`` (``qlk`` or ``qlk-markov``), ``rho`` (learned; empty for the
  fixed model), ``pcc``, ``scc``, ``level_accuracy`` (per interaction, eq. 5 at the learned
  weights), ``step_level_accuracy`` (the share of steps whose smoothed MAP level is the
  level the car acted at, over every extracted interaction) and its test-split value,
  ``heldout_loglik_per_step`` (the test interactions' log-likelihood with the level paths
  summed out, per step) and ``train_loglik_per_step``; and what the data allow
  (:func:`oracle_scores`, the true model of the recording given): ``rho_oracle`` (the
  maximum-likelihood shared ``rho`` of the training split at the true weights),
  ``step_level_accuracy_oracle`` (the smoothed MAP level at the true weights and
  ``rho_true``), ``distinct_share`` (the share of steps at which the acting level's policy
  differs from every other level's, KL above :data:`EQUIVALENT_KL`), the step accuracy on
  those steps (``step_level_accuracy_distinct``, ``..._distinct_oracle``) and the step
  accuracy up to equivalent levels (``step_level_accuracy_equivalent``, ``..._oracle``: a
  MAP level counts when it acts like the acting level at the step's state, KL at most
  :data:`EQUIVALENT_KL`; KL between the true model's policies);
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

import numpy as np
import pandas as pd

from bridge.pipeline.config import ExperimentConfig
from qlk.atomic import write_atomic
from qlk.tables import frame_csv

__all__ = [
    "EQUIVALENT_KL",
    "MODELS",
    "oracle_scores",
    "recovery_row",
    "run_switching",
    "sub_config",
    "sub_dir",
]

MODELS: tuple[str, ...] = ("fixed", "markov")
"""The two models learned on every recording: fixed levels, and level dynamics."""
_SHARED = ("network", "recording", "extract")
"""The stages both models of one recording share."""
EQUIVALENT_KL = 0.01
"""[nats] Two levels act alike at a state when ``KL(pi_acting || pi_other)`` is at most this."""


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


def _share_stages(src: Path, dst: Path, *, replace: bool = False) -> None:
    """Copy the recording's shared stages of the ``fixed`` run into the ``markov`` run.

    A stage the ``markov`` run has already is kept unless ``replace``.
    """
    for name in _SHARED:
        s, d = src / "stages" / name, dst / "stages" / name
        if s.is_dir() and (replace or not (d / "manifest.json").is_file()):
            shutil.rmtree(d, ignore_errors=True)
            shutil.copytree(s, d)


def _run_model(
    sub: ExperimentConfig, *, shares: bool, progress: bool, force: bool,
    log: Callable[[str], None],
) -> Path:  # fmt: skip
    """One model's run.

    With ``force``, a run that ``shares`` the first model's recording reruns every stage but
    the shared ones (copied from that run, rerun in the same command).
    """
    from bridge.pipeline.stages import STAGES, run_experiment

    if not (force and shares):
        return run_experiment(sub, progress=progress, force=force, log=log)
    for name in STAGES:
        out = run_experiment(sub, stage=name, progress=progress, force=name not in _SHARED,
                             log=log)  # fmt: skip
    return out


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
            shares = model != MODELS[0]
            if shares:
                _share_stages(sub_dir(run_dir, rho_true, MODELS[0]), Path(sub.output),
                              replace=force)  # fmt: skip
            out = _run_model(sub, shares=shares, progress=progress, force=force, log=sink)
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
        **oracle_scores(run / "stages" / "recording" / "true.json", extract, table, rho_true,
                        backend=backend),
    }  # fmt: skip


def _true_hierarchy(path: Path, backend: str) -> Any:
    from qlk.games import make_game
    from qlk.hierarchy import solve_hierarchy
    from qlk.model import load_model

    model = load_model(path)
    game: Any = make_game(model.game_name, **model.game_config)
    core = getattr(game, "game", game)
    return model, solve_hierarchy(core, model.theta, model.settings(backend=backend),
                                  gradients=False)  # fmt: skip


def _kl_rows(pi: Any, states: np.ndarray, acting: np.ndarray) -> np.ndarray:
    """``kl[t, l] = KL(pi[acting_t][s_t] || pi[l][s_t])`` for one car (``pi[k][s, a]``)."""
    p = np.stack([np.asarray(pi[k])[states] for k in range(len(pi))])  # [k, t, a]
    logp = np.log(np.maximum(p, 1e-300))
    own = np.arange(len(states))
    return np.einsum("ta,lta->tl", p[acting, own], logp[acting, own][None] - logp)


def oracle_scores(
    true_model: Path, extract: Path, table: pd.DataFrame, rho_true: float, *, backend: str
) -> dict[str, float]:
    """What the data allow: the level scores of the true model of the recording (module doc).

    Args:
        true_model: the recording's ``true.json``.
        extract: the extraction.
        table: the learned model's :func:`bridge.pipeline.levels.level_table` with
            ``acting_level`` (every split).
        rho_true: the recording's switch probability.
        backend: Bellman backend.
    """
    from bridge.data.demos import load_interactions
    from qlk.inference import step_logliks
    from qlk.level_dynamics import forward_backward, max_likelihood_switch, switch_matrix

    model, hier = _true_hierarchy(true_model, backend)
    levels = tuple(model.levels)
    known = table.dropna(subset=["acting_level"])
    acting = {(int(r.interaction_id), int(r.step), int(r.car)):  # level indices
              (levels.index(int(r.acting_level)), levels.index(int(r.map_smoothed)))
              for r in known.itertuples()}  # fmt: skip
    trans = switch_matrix(np.full(2, rho_true), len(levels))
    hits: dict[str, list[bool]] = {"oracle": [], "equiv": [], "equiv_oracle": [], "distinct": [],
                                   "distinct_oracle": [], "is_distinct": []}  # fmt: skip
    train = []
    for it in load_interactions(extract, split=None):
        ll, _ = step_logliks(hier, it.demonstration, levels, gradients=False)
        if it.split == "train":
            train.append(ll)
        oracle = np.argmax(forward_backward(ll, trans)[1], axis=2)  # [t, i]
        states = it.demonstration.states[:-1]
        for i in range(2):
            rows = [(t, *acting[key]) for t in range(len(states))
                    if (key := (it.interaction_id, t, i + 1)) in acting]  # fmt: skip
            if not rows:
                continue
            t, k, m = (np.array(c) for c in zip(*rows, strict=True))
            kl = _kl_rows([hier.pi[i][lv] for lv in levels], states[t], k)
            apart = np.where(np.eye(len(levels), dtype=bool)[k], np.inf, kl)  # the others
            distinct = apart.min(axis=1) > EQUIVALENT_KL
            o = oracle[t, i]
            hits["oracle"].extend(o == k)
            hits["equiv"].extend(kl[np.arange(len(t)), m] <= EQUIVALENT_KL)
            hits["equiv_oracle"].extend(kl[np.arange(len(t)), o] <= EQUIVALENT_KL)
            hits["distinct"].extend((m == k)[distinct])
            hits["distinct_oracle"].extend((o == k)[distinct])
            hits["is_distinct"].extend(distinct)
    mean = {name: float(np.mean(v)) if v else float("nan") for name, v in hits.items()}
    return {
        "rho_oracle": max_likelihood_switch(train, len(levels))[0] if train else float("nan"),
        "step_level_accuracy_oracle": mean["oracle"],
        "distinct_share": mean["is_distinct"],
        "step_level_accuracy_distinct": mean["distinct"],
        "step_level_accuracy_distinct_oracle": mean["distinct_oracle"],
        "step_level_accuracy_equivalent": mean["equiv"],
        "step_level_accuracy_equivalent_oracle": mean["equiv_oracle"],
    }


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
