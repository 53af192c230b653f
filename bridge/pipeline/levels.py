"""Per-step level posteriors of a learned model: ``levels.csv``, its figure and its scores.

Under a model with level dynamics (``LearnedModel.level_switch``, :mod:`qlk.level_dynamics`)
each car's level may change between steps; under a fixed-level model (``rho = 0``) it is
the paper's one level per interaction. For every interaction of an extraction and each car,
:func:`level_table` writes the forward filter ``P(k_t | a_0..t)`` (the online belief; at
``rho = 0`` the running eq. 5 posterior) and the forward-backward smoother
``P(k_t | a_0..T-1)`` (the offline answer; at ``rho = 0`` eq. 5's final posterior at every
step), with a uniform level prior at step 0.

``levels.csv`` columns: ``algorithm, interaction_id, split, step, time, car`` (1 merger,
2 target-lane car), ``filtered_<k>`` and ``smoothed_<k>`` per level ``k`` of the model, and
``map_filtered``, ``map_smoothed``; with known drivers also ``acting_level``, the level the
car acted at in that step (the controllers' log, :func:`acting_levels`).

:func:`level_scores` gives a model's ``step_level_accuracy`` (the share of steps whose
smoothed MAP level is the acting level) and its log-likelihood per step
(``sum log P(a^1) + log P(a^2)`` with the level paths summed out, over the steps).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "LEVELS_FILE",
    "acting_levels",
    "level_scores",
    "level_table",
    "plot_level_paths",
    "with_acting_levels",
]

LEVELS_FILE = "levels.csv"
"""File name of the per-step level posteriors."""


def _hierarchy(model: Any, backend: str) -> Any:
    from qlk.games import make_game
    from qlk.hierarchy import solve_hierarchy

    game: Any = make_game(model.game_name, **model.game_config)
    core = getattr(game, "game", game)
    return solve_hierarchy(core, model.theta, model.settings(backend=backend), gradients=False)


def level_table(
    model_path: str | Path,
    extract_dir: str | Path,
    *,
    split: str | None = "test",
    label: str = "qlk",
    backend: str = "fast",
) -> tuple[pd.DataFrame, dict[int, float]]:
    """The per-step level posteriors of ``model_path`` on one split (module doc).

    Args:
        model_path: a ql-k model (with or without level dynamics).
        extract_dir: the extraction folder.
        split: ``train``, ``test`` or ``None`` (all).
        label: the ``algorithm`` column.
        backend: Bellman backend.

    Returns:
        ``(table, marginal)``: the rows, and each interaction's log-likelihood with the level
        paths summed out (both cars).
    """
    from bridge.data.demos import load_interactions
    from qlk.level_dynamics import markov_level_posterior
    from qlk.model import load_model

    model = load_model(model_path)
    hier = _hierarchy(model, backend)
    levels = tuple(model.levels)
    rows: list[dict[str, Any]] = []
    marginal: dict[int, float] = {}
    for it in load_interactions(extract_dir, split=split):
        post = markov_level_posterior(hier, it.demonstration, levels=levels,
                                      level_switch=model.rho)  # fmt: skip
        marginal[it.interaction_id] = float(post.marginal.sum())
        times = it.trajectory[it.trajectory["car"] == 1]["time"].to_numpy(dtype=float)
        for t in range(post.smoothed.shape[0]):
            for i in range(2):
                row: dict[str, Any] = {"algorithm": label, "interaction_id": it.interaction_id,
                                       "split": it.split, "step": t, "time": round(times[t], 6),
                                       "car": i + 1}  # fmt: skip
                row.update({f"filtered_{k}": post.filtered[t, i, j] for j, k in enumerate(levels)})
                row.update({f"smoothed_{k}": post.smoothed[t, i, j] for j, k in enumerate(levels)})
                row["map_filtered"] = levels[int(np.argmax(post.filtered[t, i]))]
                row["map_smoothed"] = levels[int(np.argmax(post.smoothed[t, i]))]
                rows.append(row)
    return pd.DataFrame(rows), marginal


def acting_levels(extract_dir: str | Path) -> pd.DataFrame:
    """The level each car of a controlled pair acted at, per extracted interaction and time.

    Reads the extraction's ``controlled_pairs.csv`` (``extract --pairs controlled``) and the
    recordings' ``controlled_steps.csv`` beside their tracks.

    Returns:
        Columns ``interaction_id, time, car, acting_level`` (empty without known drivers).
    """
    from bridge.data.controlled import CONTROLLED_STEPS_FILE

    own = Path(extract_dir) / "controlled_pairs.csv"
    cols = ["interaction_id", "time", "car", "acting_level"]
    if not own.is_file():
        return pd.DataFrame(columns=cols)
    pairs = pd.read_csv(own)
    out = []
    for src, group in pairs.groupby("source", sort=True):
        steps = pd.read_csv(Path(str(src)).parent / CONTROLLED_STEPS_FILE)
        ids = dict(zip(group["controlled_id"].astype(str), group["interaction_id"]))
        steps = steps[steps["interaction_id"].astype(str).isin(ids)]
        for car, col in ((1, "level_merger"), (2, "level_target")):
            out.append(pd.DataFrame({
                "interaction_id": steps["interaction_id"].astype(str).map(ids).astype(int),
                "time": steps["time"].astype(float).round(6), "car": car,
                "acting_level": pd.to_numeric(steps[col], errors="coerce"),
            }).dropna(subset=["acting_level"]))  # fmt: skip
    return pd.concat(out, ignore_index=True) if out else pd.DataFrame(columns=cols)


def level_scores(table: pd.DataFrame, marginal: dict[int, float]) -> dict[str, float]:
    """The scores of a :func:`level_table` (module doc).

    Returns:
        ``step_level_accuracy`` (against ``acting_level``; ``nan`` without it), the same per
        car, ``loglik_per_step`` and ``n_steps``.
    """
    steps = int((table["car"] == 1).sum()) if len(table) else 0
    out = {"loglik_per_step": sum(marginal.values()) / steps if steps else float("nan"),
           "n_steps": float(steps)}  # fmt: skip
    if "acting_level" not in table:
        table = table.assign(acting_level=np.nan)
    known = table.dropna(subset=["acting_level"])
    hit = known["map_smoothed"].astype(int) == known["acting_level"].astype(int)
    out["step_level_accuracy"] = float(hit.mean()) if len(known) else float("nan")
    for car, name in ((1, "merger"), (2, "target")):
        sel = hit[known["car"] == car]
        out[f"step_level_accuracy_{name}"] = float(sel.mean()) if len(sel) else float("nan")
    return out


def with_acting_levels(table: pd.DataFrame, acting: pd.DataFrame) -> pd.DataFrame:
    """``table`` with the ``acting_level`` column joined on interaction, time and car."""
    if acting.empty or table.empty:
        return table
    return table.merge(acting, on=["interaction_id", "time", "car"], how="left")


def plot_level_paths(
    table: pd.DataFrame, path: Path, *, interactions: int = 3, title: str = ""
) -> Path:
    """The filtered and smoothed level posteriors of the first ``interactions`` interactions.

    One row of panels per interaction, one column per car; lines are ``P(level)`` per step
    (solid: smoothed, dashed: filtered); the acting level, where known, is drawn as dots.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ids = list(dict.fromkeys(table["interaction_id"]))[:interactions]
    levels = [c.removeprefix("smoothed_") for c in table.columns if c.startswith("smoothed_")]
    fig, axes = plt.subplots(max(len(ids), 1), 2, figsize=(9, 2.3 * max(len(ids), 1)),
                             squeeze=False, sharex="row")  # fmt: skip
    for r, iid in enumerate(ids):
        sub = table[table["interaction_id"] == iid]
        for c, car in enumerate((1, 2)):
            ax, g = axes[r][c], sub[sub["car"] == car]
            for j, k in enumerate(levels):
                ax.plot(g["step"], g[f"smoothed_{k}"], color=f"C{j}", label=f"level {k}")
                ax.plot(g["step"], g[f"filtered_{k}"], color=f"C{j}", ls="--", lw=0.8)
            if "acting_level" in g and g["acting_level"].notna().any():
                ax2 = ax.twinx()
                ax2.plot(g["step"], g["acting_level"], "k.", ms=5)
                ax2.set_yticks([int(k) for k in levels])
                ax2.set_ylabel("acting level", fontsize=7)
            ax.set_ylim(-0.05, 1.05)
            ax.set_title(f"interaction {iid}, car {car}", fontsize=8)
            ax.set_ylabel("P(level)", fontsize=7)
    axes[0][0].legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("step (0.5 s)")
    fig.suptitle(title or "level posteriors (solid: smoothed, dashed: filtered)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
