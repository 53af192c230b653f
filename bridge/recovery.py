"""Weight and level recovery of a learned model on demonstrations made by known drivers.

:func:`recovery` compares a learned model with the ground-truth model that drove the
demonstrations (``qlk-sumo model new`` writes one; ``qlk-sumo record --drivers`` records
it in SUMO traffic, ``qlk-sumo extract`` turns the recording into demonstrations):

* weights: :func:`qlk.metrics.weight_recovery` (PCC and SCC of the unit-normalised
  weights, as in the synthetic experiment, and of the raw ones), over the three original
  features only (:func:`qlk.games.merge.recovery_weights`: a crash price, if either
  model has one, is left out);
* levels: for every demonstration whose true levels are known, the MAP level of each car
  under the learned model's level posterior at its learned weights (eq. 5) against the true
  level (``level_accuracy``; ql-k models only). True levels come from ``car1_level`` /
  ``car2_level`` columns of ``interactions.csv`` (the synthetic experiment's demos), from
  the extraction's own ``controlled_pairs.csv`` (``extract --pairs controlled``: one row
  per interaction id, any number of recordings), or from a recording's
  ``controlled_pairs.csv`` (matched on both track ids: one recording only);
* log-likelihoods of the demonstrations under both models (``bridge.sim.scoring``).

:func:`write_recovery` writes the rows as CSV (``qlk-sumo recovery``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge.data.gridcheck import check_same_grid
from bridge.sim.engine import log_csv
from qlk.atomic import write_atomic

__all__ = ["RECOVERY_COLUMNS", "recovery", "true_levels", "write_recovery"]

RECOVERY_COLUMNS: tuple[str, ...] = (
    "model", "algorithm", "truth", "n_demonstrations", "n_labelled", "pcc", "scc", "pcc_raw",
    "scc_raw", "pcc_agent0", "scc_agent0", "pcc_agent1", "scc_agent1", "level_accuracy",
    "level_accuracy_merger", "level_accuracy_target", "loglik", "truth_loglik", "loglik_gap",
)  # fmt: skip


def _controlled_pairs_path(directory: Path) -> Path | None:
    """``controlled_pairs.csv`` beside the tracks the extraction read (``extract.json``)."""
    meta = json.loads((directory / "extract.json").read_text())
    prov = meta.get("provenance", meta) if isinstance(meta, dict) else {}
    for track in prov.get("tracks", []) if isinstance(prov, dict) else []:
        cand = Path(track).parent / "controlled_pairs.csv"
        if cand.is_file():
            return cand
    return None


def true_levels(
    directory: str | Path, infos: list[dict[str, Any]], controlled_pairs: str | Path | None = None
) -> list[tuple[int, int] | None]:
    """True (merger, target) level of each interaction row, ``None`` where unknown."""
    out: list[tuple[int, int] | None] = []
    if infos and all(str(i.get("car1_level", "")) not in ("", "nan") for i in infos):
        return [(int(float(i["car1_level"])), int(float(i["car2_level"]))) for i in infos]
    own = Path(directory) / "controlled_pairs.csv"  # written by extract --pairs controlled
    if controlled_pairs is None and own.is_file():
        table = pd.read_csv(own)
        if {"interaction_id", "controlled_id", "level_merger"} <= set(table.columns):
            by_id = {int(r.interaction_id): (int(r.level_merger), int(r.level_target))
                     for r in table.itertuples()}  # fmt: skip
            return [by_id.get(int(float(i["interaction_id"]))) for i in infos]
    path = Path(controlled_pairs) if controlled_pairs else _controlled_pairs_path(Path(directory))
    if path is None:
        raise ValueError(
            f"demonstrations: {directory} has no true levels (no car1_level column, no "
            f"controlled_pairs.csv beside its tracks); give --controlled-pairs"
        )
    if not path.is_file():
        raise FileNotFoundError(f"controlled pairs: {path} does not exist")
    table = pd.read_csv(path)
    known = {
        (int(r.merger_track_id), int(r.target_track_id)): (int(r.level_merger),
                                                           int(r.level_target))
        for r in table.itertuples()
        if str(r.level_merger) != "" and int(r.merger_track_id) >= 0
    }  # fmt: skip
    for info in infos:
        key = (int(float(info["car1_track_id"])), int(float(info["car2_track_id"])))
        out.append(known.get(key))
    return out


def recovery(
    model: str | Path,
    truth: str | Path,
    demonstrations: str | Path,
    *,
    split: str | None = None,
    controlled_pairs: str | Path | None = None,
    backend: str = "fast",
) -> dict[str, Any]:
    """Weight and level recovery of ``model`` against ``truth`` (module doc).

    Args:
        model: the learned model JSON.
        truth: the ground-truth model JSON (the drivers of the demonstrations).
        demonstrations: an extraction directory (``interactions.csv``, ``extract.json``).
        split: interactions of this split only (default: all).
        controlled_pairs: the recording's ``controlled_pairs.csv`` (default: found through
            ``extract.json``).
        backend: Bellman backend for the hierarchies.

    Returns:
        One row with the keys :data:`RECOVERY_COLUMNS` (``nan`` where undefined).

    Raises:
        ValueError: the grids differ, or no true levels are known (message names the file).
    """
    from bridge.data.demos import load_interactions, load_merge_config
    from bridge.sim.drivers import load_driver_model
    from bridge.sim.scoring import interaction_loglik
    from qlk.demonstration import Demonstration
    from qlk.games.merge import recovery_weights
    from qlk.inference import level_posterior
    from qlk.metrics import weight_recovery

    directory = Path(demonstrations)
    dm, dt = load_driver_model(model, backend=backend), load_driver_model(truth, backend=backend)
    grid = load_merge_config(directory)
    for what, d in ((f"--model {model}", dm), (f"--truth {truth}", dt)):
        check_same_grid(grid, d.merge.config, expected_what=f"the demonstrations' grid "
                        f"({directory / 'extract.json'})", got_what=what)  # fmt: skip
    loaded = load_interactions(directory, split=split, game=dm.merge.game)
    if not loaded:
        raise ValueError(f"demonstrations: no {split or 'any'} interactions in {directory}")
    levels = true_levels(directory, [li.info for li in loaded], controlled_pairs)
    row: dict[str, Any] = {
        "model": str(model), "algorithm": dm.model.algorithm, "truth": str(truth),
        "n_demonstrations": len(loaded), "n_labelled": sum(lv is not None for lv in levels),
        **weight_recovery(*(recovery_weights(d.model.weights, d.model.feature_names or None)
                            for d in (dm, dt))),
    }  # fmt: skip
    hits = [[], []]  # type: list[list[bool]]
    if dm.hierarchy is not None and dm.algorithm in ("qlk", "true"):
        for li, lv in zip(loaded, levels):
            if lv is None:
                continue
            demo: Demonstration = li.demonstration
            post = level_posterior(dm.hierarchy, demo, levels=dm.levels, gradients=False).final
            for i in range(2):
                hits[i].append(dm.levels[int(np.argmax(post[i]))] == lv[i])
    both = hits[0] + hits[1]
    row["level_accuracy"] = float(np.mean(both)) if both else math.nan
    row["level_accuracy_merger"] = float(np.mean(hits[0])) if hits[0] else math.nan
    row["level_accuracy_target"] = float(np.mean(hits[1])) if hits[1] else math.nan
    demos = [li.demonstration for li in loaded]
    ll = sum(interaction_loglik(dm, d.states, d.actions) for d in demos)
    ll_t = sum(interaction_loglik(dt, d.states, d.actions) for d in demos)
    row.update(loglik=float(ll), truth_loglik=float(ll_t),
               loglik_gap=float((ll - ll_t) / abs(ll_t)) if ll_t else math.nan)  # fmt: skip
    return row


def write_recovery(path: str | Path, rows: list[dict[str, Any]]) -> Path:
    """Write recovery rows as CSV (columns :data:`RECOVERY_COLUMNS`) atomically."""
    path = Path(path)
    return write_atomic(path, log_csv(RECOVERY_COLUMNS, rows))
