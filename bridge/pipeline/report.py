"""Reports: CSV tables with documented columns and PNG figures (``results/README.md``).

The report of a run folder ``RUN`` is built only from the stage outputs under
``RUN/stages/`` (so ``qlk-sumo report RUN`` regenerates it from a finished run):

* ``stages/learn/history.csv``: ``algorithm, restart, iteration, objective, loglik`` and one
  column ``w:<car>:<feature>`` per weight (the learning history of every restart);
* ``stages/analyse/table1_runs.csv``: one Table-I row per (algorithm, seed, demand) run with at
  least ``algorithm, traj_score, deci_score``;
* ``stages/analyse/example.csv``: the example test interaction, ``source`` (``recorded`` or an
  algorithm), ``role`` (``merger`` / ``target``), ``time`` [s], ``x``, ``y`` [m].

It writes ``RUN/table1.csv`` (means over runs per algorithm), ``RUN/ssm_summary.csv``
(the surrogate safety measures per algorithm, ``stages/analyse/ssm_summary.csv``, when the
runs carried SUMO's SSM device), ``RUN/history.csv``,
``RUN/weights.csv`` (final weights of each restart) and ``RUN/figures/*.png``:
``loglik_history.png``, ``weights_<algorithm>.png`` (paper Fig. 6), ``example_interaction.png``
(paper Fig. 5, right) and ``scores.png``. Missing inputs skip their figure (and say so).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from qlk.atomic import write_atomic
from qlk.tables import frame_csv

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = [
    "ALGORITHM_LABELS",
    "ReportResult",
    "REPORT_FILES",
    "aggregate_table1",
    "clear_report",
    "final_weights",
    "format_table1",
    "plot_example",
    "plot_loglik_history",
    "plot_scores",
    "plot_weight_history",
    "write_report",
]

ALGORITHM_LABELS = {"qlk": "Ours (ql-k)", "pr2": "PR2-MaxEnt IRL", "lf": "LF-MaxEnt IRL",
                    "true": "True model", "majority": "Majority decision"}
WEIGHT_PREFIX = "w:"
TABLE1_MAIN = ("traj_score", "deci_score")
"""Columns every Table-I row must have (paper Table I: Traj. Score [m], Deci. Score)."""
REPORT_FILES = ("table1.csv", "table1_runs.csv", "history.csv", "weights.csv",
                "sim_interactions.csv", "sim_runs.csv", "recovery.csv", "fidelity.csv",
                "ssm_summary.csv")
"""The tables :func:`write_report` writes into ``RUN/`` (figures go to ``RUN/figures/``)."""
FIGURES = "figures"


@dataclass(frozen=True)
class ReportResult:
    """What :func:`write_report` wrote."""

    files: tuple[Path, ...]
    """Written tables and figures."""
    skipped: tuple[str, ...]
    """Human-readable notes on parts skipped for missing inputs."""
    table1: pd.DataFrame | None
    """The aggregated Table I (``None`` if no analysis exists)."""


def _label(alg: str) -> str:
    return ALGORITHM_LABELS.get(alg, alg)


def _save_fig(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return path


def _write_csv(df: pd.DataFrame, path: Path) -> Path:
    write_atomic(path, frame_csv(df))
    return path


def _order(algs: Sequence[str]) -> list[str]:
    known = [a for a in ALGORITHM_LABELS if a in algs]
    return known + sorted(a for a in algs if a not in ALGORITHM_LABELS)


# ----------------------------------------------------------------------------- tables
def aggregate_table1(runs: pd.DataFrame, pooled: pd.DataFrame | None = None) -> pd.DataFrame:
    """Table I: per algorithm the mean (and standard deviation over runs) of every numeric column.

    Args:
        runs: One row per simulation run: ``algorithm`` and numeric score columns, at least
            ``traj_score`` and ``deci_score``; the protocol columns (``history_s``,
            ``uses_future``) are one value per algorithm and carried as they are.
        pooled: ``table1_pooled.csv`` (the runs of each algorithm pooled), whose standard
            errors across the test pairs (``traj_score_se``, ``deci_balanced_se``) are
            carried into the table; ``None``: no such columns.

    Returns:
        One row per algorithm (paper order): ``algorithm, n_runs``, each numeric column's mean
        and ``<column>_sd`` (0 for a single run), then the standard errors and the protocol.

    Raises:
        ValueError: if a required column is missing.
    """
    import pandas as pd

    from bridge.sim.scoring import PROTOCOL_COLUMNS, SE_COLUMNS

    missing = [c for c in ("algorithm", *TABLE1_MAIN) if c not in runs.columns]
    if missing:
        raise ValueError(f"table1_runs.csv: missing column(s) {', '.join(missing)}")
    skip = {"seed", "demand", "run_id", "scenario", *PROTOCOL_COLUMNS, *SE_COLUMNS}
    numeric = [c for c in runs.columns
               if c not in skip and c != "algorithm" and pd.api.types.is_numeric_dtype(runs[c])]
    errors = {} if pooled is None else {
        str(r["algorithm"]): r for r in pooled.to_dict("records")
    }  # fmt: skip
    rows = []
    for alg in _order(list(runs["algorithm"].unique())):
        g = runs[runs["algorithm"] == alg]
        row: dict[str, Any] = {"algorithm": alg, "n_runs": len(g)}
        for c in numeric:
            row[c] = float(g[c].mean())
        for c in numeric:
            row[f"{c}_sd"] = float(g[c].std(ddof=1)) if len(g) > 1 else 0.0
        if pooled is not None:
            row.update({c: float(errors.get(alg, {}).get(c, math.nan)) for c in SE_COLUMNS})
        row.update({c: g[c].iloc[0] for c in PROTOCOL_COLUMNS if c in g.columns})
        rows.append(row)
    return pd.DataFrame(rows)


def format_table1(table: pd.DataFrame) -> str:
    """The Table-I-style summary as aligned text (algorithm, Traj. Score [m], Deci. Score).

    A first line states the replay protocol (the ``history_s`` column); rows whose model
    reads the recorded future (``uses_future``) are marked ``*``.
    """
    lines = []
    if "history_s" in table.columns and len(table):
        h = float(table["history_s"].iloc[0])
        lines.append(f"replays given the first {h:g} s of each test interaction, scored on the "
                     f"rest")
    lines.append(f"{'algorithm':<18} {'Traj. Score [m]':>16} {'Deci. Score':>12} "
                 f"{'balanced':>9} {'runs':>5}")
    for _, r in table.iterrows():
        traj = (f"{r['traj_score']:.2f} +- {r['traj_score_sd']:.2f}"
                if r['traj_score'] == r['traj_score'] else "-")
        bal = r.get("deci_balanced", float("nan"))
        mark = "*" if int(r.get("uses_future", 0) or 0) else ""
        lines.append(f"{_label(str(r['algorithm'])) + mark:<18} {traj:>16} "
                     f"{r['deci_score']:>12.3f} {bal:>9.3f} {int(r['n_runs']):>5}")
    if "base_rate" in table.columns and len(table):
        lines.append(f"test split: base rate (recorded yield) {table['base_rate'].iloc[0]:.3f}")
    if "uses_future" in table.columns and (table["uses_future"].fillna(0) > 0).any():
        lines.append("* reads the recorded future it is scored on")
    return "\n".join(lines)


def final_weights(history: pd.DataFrame) -> pd.DataFrame:
    """The last iteration's weights of every (algorithm, restart), in long form.

    Returns:
        Columns ``algorithm, restart, iteration, loglik, car, feature, weight``.
    """
    import pandas as pd

    wcols = [c for c in history.columns if c.startswith(WEIGHT_PREFIX)]
    last = history.sort_values("iteration").groupby(["algorithm", "restart"], sort=False).tail(1)
    rows = []
    for _, r in last.iterrows():
        for c in wcols:
            if pd.isna(r[c]):
                continue
            _, car, feature = c.split(":", 2)
            rows.append({"algorithm": r["algorithm"], "restart": int(r["restart"]),
                         "iteration": int(r["iteration"]), "loglik": float(r["loglik"]),
                         "car": car, "feature": feature, "weight": float(r[c])})
    out = pd.DataFrame(rows, columns=["algorithm", "restart", "iteration", "loglik", "car",
                                      "feature", "weight"])
    return out.sort_values(["algorithm", "restart", "car", "feature"], kind="stable")


# ----------------------------------------------------------------------------- figures
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_loglik_history(history: pd.DataFrame, path: Path) -> Path:
    """Log-likelihood of the training demonstrations vs iteration, one panel per algorithm.

    Thin lines are restarts, the thick line their mean.
    """
    plt = _plt()
    algs = _order(list(history["algorithm"].unique()))
    fig, axes = plt.subplots(1, len(algs), figsize=(4.2 * len(algs), 3.4), squeeze=False)
    for ax, alg in zip(axes[0], algs):
        g = history[history["algorithm"] == alg]
        for _, h in g.groupby("restart"):
            ax.plot(h["iteration"], h["loglik"], lw=0.8, alpha=0.5, color="tab:blue")
        mean = g.groupby("iteration")["loglik"].mean()
        ax.plot(mean.index, mean.values, lw=2.0, color="tab:blue", label="mean over restarts")
        ax.set_title(_label(alg))
        ax.set_xlabel("iteration")
        ax.set_ylabel("log-likelihood")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save_fig(fig, path)


def plot_weight_history(history: pd.DataFrame, algorithm: str, path: Path) -> Path:
    """Feature-weight histories of one algorithm (paper Fig. 6).

    Rows = cars, columns = features, one line per random restart.
    """
    plt = _plt()
    g = history[history["algorithm"] == algorithm]
    wcols = [c for c in g.columns if c.startswith(WEIGHT_PREFIX) and g[c].notna().any()]
    cars = list(dict.fromkeys(c.split(":", 2)[1] for c in wcols))
    feats = {car: [c for c in wcols if c.split(":", 2)[1] == car] for car in cars}
    n_cols = max(len(v) for v in feats.values())
    fig, axes = plt.subplots(len(cars), n_cols, figsize=(3.2 * n_cols, 2.6 * len(cars)),
                             squeeze=False)
    for i, car in enumerate(cars):
        for j in range(n_cols):
            ax = axes[i][j]
            if j >= len(feats[car]):
                ax.axis("off")
                continue
            col = feats[car][j]
            for restart, h in g.groupby("restart"):
                ax.plot(h["iteration"], h[col], lw=1.0, label=f"restart {restart}")
            ax.set_title(f"{car}: {col.split(':', 2)[2]}", fontsize=9)
            ax.set_xlabel("iteration")
            if j == 0:
                ax.set_ylabel("weight")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"Feature weights over random restarts: {_label(algorithm)}")
    fig.tight_layout()
    return _save_fig(fig, path)


def plot_example(example: pd.DataFrame, path: Path, *, lane_width: float | None = None) -> Path:
    """One test interaction on the road: recorded (ground truth) vs each algorithm's regeneration.

    One panel per source after the recorded one; each shows the recorded paths dashed and the
    regenerated paths solid, merger and target car in different colours, markers every 1 s.
    """
    plt = _plt()
    sources = [s for s in _order(list(example["source"].unique())) if s != "recorded"]
    truth = example[example["source"] == "recorded"]
    fig, axes = plt.subplots(len(sources) or 1, 1, figsize=(9, 2.4 * max(len(sources), 1)),
                             squeeze=False, sharex=True)
    colours = {"merger": "tab:red", "target": "tab:blue"}
    for ax, src in zip(axes[:, 0], sources or ["recorded"]):
        for role, colour in colours.items():
            t = truth[truth["role"] == role]
            ax.plot(t["x"], t["y"], "--", color=colour, lw=1.2, label=f"{role} recorded")
            r = example[(example["source"] == src) & (example["role"] == role)]
            if src != "recorded" and len(r):
                ax.plot(r["x"], r["y"], "-", color=colour, lw=2.0, label=f"{role} {src}")
                marks = r[(r["time"] - r["time"].iloc[0]) % 1.0 < 1e-6]
                ax.plot(marks["x"], marks["y"], "o", color=colour, ms=3)
        if lane_width is not None:
            for y in (-lane_width / 2, lane_width / 2, 1.5 * lane_width):
                ax.axhline(y, color="grey", lw=0.6)
        ax.set_title(f"{_label(src)} vs ground truth", fontsize=9)
        ax.set_ylabel("lateral [m]")
        ax.legend(fontsize=7, ncol=4, loc="upper left")
    axes[-1, 0].set_xlabel("longitudinal position [m] (0 = end of the ending lane)")
    fig.tight_layout()
    return _save_fig(fig, path)


def plot_scores(table: pd.DataFrame, path: Path) -> Path:
    """Bar charts of the trajectory and decision scores per algorithm.

    Traj. Score [m] (lower is better) and Deci. Score (higher is better), with the standard
    deviation over runs as error bars.
    """
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8, 3.2))
    labels = [_label(str(a)) for a in table["algorithm"]]
    x = range(len(labels))
    a1.bar(x, table["traj_score"], yerr=table.get("traj_score_sd"), capsize=3,
           color="tab:blue")
    a1.set_ylabel("Traj. Score [m] (lower is better)")
    a2.bar(x, table["deci_score"], yerr=table.get("deci_score_sd"), capsize=3,
           color="tab:green")
    a2.set_ylabel("Deci. Score (higher is better)")
    a2.set_ylim(0, 1.05)
    for ax in (a1, a2):
        ax.set_xticks(list(x))
        ax.set_xticklabels(labels, rotation=15, fontsize=8)
    fig.tight_layout()
    return _save_fig(fig, path)


# ----------------------------------------------------------------------------- driver
def clear_report(run_dir: str | os.PathLike[str]) -> list[Path]:
    """Remove the report of a run folder (its tables, figures and ``stages/report``).

    Called when a stage reruns, so that ``RUN/`` never shows tables of earlier stage outputs
    beside newer ones (a failed rerun then leaves no report rather than an outdated one).

    Returns:
        The removed files.
    """
    import shutil

    run = Path(run_dir)
    names = [*REPORT_FILES]
    listing = run / "stages" / "report" / "files.txt"
    if listing.is_file():
        names += [ln.strip() for ln in listing.read_text(errors="replace").splitlines()]
    removed: list[Path] = []
    fig_dir = run / FIGURES
    targets = [run / n for n in dict.fromkeys(names) if n and ".." not in Path(n).parts]
    targets += sorted(fig_dir.glob("*.png")) if fig_dir.is_dir() else []
    for p in dict.fromkeys(targets):
        if p.is_file() and run in p.parents:
            p.unlink()
            removed.append(p)
    if fig_dir.is_dir() and not any(fig_dir.iterdir()):
        fig_dir.rmdir()
    if (run / "stages" / "report").is_dir():
        shutil.rmtree(run / "stages" / "report")
    return removed


def write_report(run_dir: str | os.PathLike[str], *, figures: bool = True,
                 lane_width: float | None = None) -> ReportResult:
    """(Re)generate the report of a run folder from its stage outputs.

    Args:
        run_dir: The run folder (``RUN/stages/...`` must exist).
        figures: Also write the PNG figures.
        lane_width: Lateral lane spacing [m] drawn in the example figure (optional).

    Raises:
        FileNotFoundError: if ``run_dir/stages`` does not exist.
    """
    import pandas as pd

    run = Path(run_dir)
    stages = run / "stages"
    if not stages.is_dir():
        raise FileNotFoundError(f"{run}: not a run folder (no stages/ inside)")
    files: list[Path] = []
    skipped: list[str] = []
    fig_dir = run / FIGURES

    hist_path = stages / "learn" / "history.csv"
    if hist_path.exists():
        history = pd.read_csv(hist_path)
        files.append(_write_csv(history, run / "history.csv"))
        files.append(_write_csv(final_weights(history), run / "weights.csv"))
        if figures and len(history):
            files.append(plot_loglik_history(history, fig_dir / "loglik_history.png"))
            for alg in _order(list(history["algorithm"].unique())):
                files.append(plot_weight_history(history, alg, fig_dir / f"weights_{alg}.png"))
    else:
        skipped.append("learning history (no stages/learn/history.csv)")

    table1 = None
    t1_path = stages / "analyse" / "table1_runs.csv"
    if t1_path.exists():
        runs = pd.read_csv(t1_path)
        pooled_path = stages / "analyse" / "table1_pooled.csv"
        table1 = aggregate_table1(
            runs, pd.read_csv(pooled_path) if pooled_path.exists() else None
        )
        files.append(_write_csv(runs, run / "table1_runs.csv"))
        files.append(_write_csv(table1, run / "table1.csv"))
        if figures:
            files.append(plot_scores(table1, fig_dir / "scores.png"))
    else:
        skipped.append("Table I and score bars (no stages/analyse/table1_runs.csv)")

    for name in ("recovery.csv", "fidelity.csv", "ssm_summary.csv"):  # known drivers; SSM device
        src = stages / "analyse" / name
        if src.exists():
            write_atomic(run / name, src.read_bytes())
            files.append(run / name)

    for name in ("interactions.csv", "runs.csv"):
        src = stages / "simulate" / ("tables" if name != "runs.csv" else "") / name
        if src.exists():
            write_atomic(run / f"sim_{name}", src.read_bytes())
            files.append(run / f"sim_{name}")

    ex_path = stages / "analyse" / "example.csv"
    if lane_width is None and (stages / "extract" / "extract.json").exists():
        try:
            from bridge.data.demos import load_merge_config

            lane_width = float(load_merge_config(stages / "extract").lane_width)
        except (ImportError, ValueError, OSError):
            lane_width = None
    if ex_path.exists() and figures:
        files.append(plot_example(pd.read_csv(ex_path), fig_dir / "example_interaction.png",
                                  lane_width=lane_width))
    elif not ex_path.exists():
        skipped.append("example interaction figure (no stages/analyse/example.csv)")
    return ReportResult(tuple(files), tuple(skipped), table1)
