"""Report of the synthetic-agent experiment: CSV files and PNG figures (I/O only).

Writes, into one directory (every file atomically: temp file + ``os.replace``):

* ``history.csv``: algorithm, trial, iteration, objective, loglik, one column per weight.
* ``recovery.csv``: algorithm, trial, PCC, SCC (all weights; per agent too), final and
  ground-truth log-likelihood, relative gap, MAP level accuracy (ql-k only), iterations.
* ``summary.csv``: per algorithm the means over trials.
* ``confusion.csv``: true-level x MAP-level counts of ql-k IRL's posterior at the learned
  weights (``posterior = learned``, summed over trials) and at the true weights
  (``true_weights``: what the demonstrations allow at best).
* ``loglik_<game>.png``: log-likelihood of the demonstrations per iteration, mean and 95%
  band over trials (normal approximation, mean +- 1.96 standard errors; histories that
  stopped early are carried forward at their final value), ground truth as a line.
* ``correlation_<game>.png``: mean PCC and SCC per algorithm with the trials as dots.
* ``demos/``: the demonstrations in the extraction layout of ``bridge.data.demos``
  (``interactions.csv``, ``trajectories.csv``, ``extract.json``; split ``train``), so that
  ``qlk-sumo learn --demonstrations DIR/demos`` reads them. Merge rows carry the decoded
  grid values (``s`` = ``x`` [m], ``lat`` [m], ``v`` [m/s], ``a`` [m/s^2] of the step's
  action); Pac-Man rows carry the cell (``x`` = column, ``y`` = row). ``extract.json``
  names the game and its :func:`qlk.games.make_game` config (``merge_config`` for merge).
"""

from __future__ import annotations

import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qlk.atomic import write_atomic
from qlk.fit import game_config
from qlk.games import make_game
from qlk.games.merge import MergeGame
from qlk.games.pacman import PacmanGame
from qlk.synth import SynthResult, summary
from qlk.tables import csv_text

__all__ = ["DEMO_INTERACTION_COLUMNS", "DEMO_TRAJECTORY_COLUMNS", "write_demonstrations",
           "write_report"]  # fmt: skip

DEMO_INTERACTION_COLUMNS: tuple[str, ...] = (
    "interaction_id", "split", "source", "case_id", "car1_track_id", "car2_track_id",
    "car1_role", "car2_role", "car1_decision", "car2_decision", "merge_time", "start_time",
    "end_time", "n_steps", "exact_share", "on_path_share", "snap_error_cells",
    "car1_level", "car2_level",
)  # fmt: skip
"""Columns of ``interactions.csv`` (the bridge.data layout plus the true levels)."""
DEMO_TRAJECTORY_COLUMNS: tuple[str, ...] = (
    "interaction_id", "step", "time", "car", "track_id", "x", "y", "s", "lat", "v", "a",
    "lane", "state", "observed_state", "action", "grid_x", "grid_lat", "grid_v", "exact",
    "on_path",
)  # fmt: skip
"""Columns of ``trajectories.csv`` (the bridge.data layout)."""
STEP = 0.5  # [s] time per demonstration step

_LABELS = {"qlk": "ql-k IRL (ours)", "pr2": "PR2-MaxEnt", "lf": "LF-MaxEnt"}
_COLORS = {"qlk": "tab:blue", "pr2": "tab:orange", "lf": "tab:green"}


def _csv_bytes(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> bytes:
    return csv_text(columns, rows, extra="ignore").encode()


def _columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    return cols


def _curves(result: SynthResult, alg: str) -> np.ndarray:
    """``ll[trial, iteration]`` with early-stopped histories carried forward."""
    per: dict[int, list[float]] = {}
    for r in result.history:
        if r["algorithm"] == alg:
            per.setdefault(int(r["trial"]), []).append(float(r["loglik"]))
    n = max(len(v) for v in per.values())
    return np.array([v + [v[-1]] * (n - len(v)) for _, v in sorted(per.items())])


def _savefig(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata={"Software": None})
    write_atomic(path, buf.getvalue())


def _plot_loglik(result: SynthResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    lo_all = []
    for alg in result.config.algorithms:
        ll = _curves(result, alg)
        mean = ll.mean(axis=0)
        half = 1.96 * ll.std(axis=0, ddof=1) / math.sqrt(ll.shape[0]) if ll.shape[0] > 1 else 0
        it = np.arange(ll.shape[1])
        ax.plot(it, mean, color=_COLORS[alg], label=_LABELS[alg])
        ax.fill_between(it, mean - half, mean + half, color=_COLORS[alg], alpha=0.25, lw=0)
        lo_all.append(float(np.min(mean[min(2, len(mean) - 1):])))
    ax.axhline(result.gt_loglik, color="k", ls="--", lw=1, label="ground truth")
    gt = result.gt_loglik
    ax.set_ylim(min(min(lo_all), gt) - 0.05 * abs(gt), gt + 0.05 * abs(gt))
    ax.set_xlabel("iteration")
    ax.set_ylabel("log-likelihood of the demonstrations")
    ax.set_title(f"{result.config.game}: {len(result.demos)} interactions, "
                 f"{result.config.n_trials} trials (mean, 95% band)")  # fmt: skip
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    _savefig(fig, path)
    plt.close(fig)


def _plot_corr(result: SynthResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    algs = list(result.config.algorithms)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    width = 0.38
    for j, (metric, hatch) in enumerate((("pcc", ""), ("scc", "//"))):
        for a, alg in enumerate(algs):
            vals = [r[metric] for r in result.recovery if r["algorithm"] == alg]
            x = a + (j - 0.5) * width
            ax.bar(x, np.nanmean(vals), width * 0.95, color=_COLORS[alg], hatch=hatch,
                   edgecolor="k", label=metric.upper() if a == 0 else None)  # fmt: skip
            ax.plot([x] * len(vals), vals, "k.", ms=4)
    ax.set_xticks(range(len(algs)), [_LABELS[a] for a in algs])
    ax.axhline(0, color="k", lw=0.8)
    ax.set_ylim(-1.05, 1.05)
    ax.set_ylabel("correlation with the true weights")
    ax.set_title(f"{result.config.game}: weight recovery (bars: mean; dots: trials)")
    ax.legend(loc="lower left")
    ax.grid(axis="y", alpha=0.3)
    _savefig(fig, path)
    plt.close(fig)


def write_demonstrations(result: SynthResult, out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write the demonstrations of ``result`` in the extraction layout (module docstring)."""
    out = Path(out_dir)
    cfg = result.config
    wrapper = make_game(cfg.game, **dict(cfg.game_config))
    inter, traj = [], []
    for d, demo in enumerate(result.demos):
        lv = result.true_levels[d]
        inter.append({
            "interaction_id": d, "split": "train", "source": f"synth-{cfg.game}-seed{cfg.seed}",
            "case_id": d, "car1_track_id": 2 * d, "car2_track_id": 2 * d + 1,
            "car1_role": "", "car2_role": "", "car1_decision": "", "car2_decision": "",
            "merge_time": "", "start_time": 0.0, "end_time": demo.n_steps * STEP,
            "n_steps": demo.n_steps, "exact_share": 1.0, "on_path_share": 1.0,
            "snap_error_cells": 0.0, "car1_level": int(lv[0]), "car2_level": int(lv[1]),
        })  # fmt: skip
        for t, s in enumerate(demo.states):
            for car in (1, 2):
                row: dict[str, Any] = {
                    "interaction_id": d, "step": t, "time": t * STEP, "car": car,
                    "track_id": 2 * d + car - 1, "state": int(s), "observed_state": int(s),
                    "action": int(demo.actions[t, car - 1]) if t < demo.n_steps else "",
                    "exact": True, "on_path": True,
                }  # fmt: skip
                row.update(_demo_values(wrapper, int(s), car, demo, t))
                traj.append(row)
    meta = {"schema_version": 1, "game": cfg.game, "game_config": game_config(wrapper),
            "source": "qlk-sumo synth", "seed": cfg.seed}  # fmt: skip
    if isinstance(wrapper, MergeGame):
        meta["merge_config"] = game_config(wrapper)
    paths = [out / "interactions.csv", out / "trajectories.csv", out / "extract.json"]
    write_atomic(paths[0], _csv_bytes(inter, DEMO_INTERACTION_COLUMNS))
    write_atomic(paths[1], _csv_bytes(traj, DEMO_TRAJECTORY_COLUMNS))
    write_atomic(paths[2], (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode())
    return paths


def _demo_values(wrapper: Any, s: int, car: int, demo: Any, t: int) -> dict[str, Any]:
    if isinstance(wrapper, PacmanGame):
        pac, ghost, _ = wrapper.decode(s)
        r, c = pac if car == 1 else ghost
        return {"x": c, "y": r, "grid_x": c}
    assert isinstance(wrapper, MergeGame)
    x1, lat1, x2, v1, v2 = (float(v) for v in wrapper.grid.decode(s))
    x, lat, v = (x1, lat1, v1) if car == 1 else (x2, wrapper.config.lane_width, v2)
    acc: float | str = ""
    if t < demo.n_steps:
        a = int(demo.actions[t, car - 1])
        acc = wrapper.config.accelerations[a // 2 if car == 1 else a]
    n_y1 = wrapper.config.n_y1
    y1 = int(wrapper.grid.cells(s)[1])
    lane = "target" if car == 2 or y1 == n_y1 - 1 else "ending"
    return {"x": x, "s": x, "lat": lat, "v": v, "a": acc, "lane": lane, "grid_x": x,
            "grid_lat": lat, "grid_v": v}  # fmt: skip


def write_report(result: SynthResult, out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write the CSV files, figures and demonstrations of ``result`` into ``out_dir``."""
    out = Path(out_dir)
    written = write_demonstrations(result, out / "demos")
    files = {
        "history.csv": (list(result.history), _columns(result.history)),
        "recovery.csv": (list(result.recovery), _columns(result.recovery)),
    }
    summ = summary(result)
    files["summary.csv"] = (summ, _columns(summ))
    levels = result.config.levels
    conf_rows = []
    for label, conf in (("learned", result.confusion.sum(axis=0)),
                        ("true_weights", result.gt_confusion)):  # fmt: skip
        conf_rows += [{"posterior": label, "true_level": levels[t], **{
            f"map_{k}": int(conf[t, j]) for j, k in enumerate(levels)}}
            for t in range(len(levels))]  # fmt: skip
    files["confusion.csv"] = (conf_rows, _columns(conf_rows))
    for name, (rows, cols) in files.items():
        p = out / name
        write_atomic(p, _csv_bytes(rows, cols))
        written.append(p)
    game = result.config.game
    for name, plot in ((f"loglik_{game}.png", _plot_loglik),
                       (f"correlation_{game}.png", _plot_corr)):  # fmt: skip
        p = out / name
        plot(result, p)
        written.append(p)
    return written
