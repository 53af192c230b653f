"""The curve of information: Table I against the length of the history a replay is given.

Under the replay protocol (:mod:`bridge.sim.engine`, :class:`bridge.sim.jobs.SimulationJob`)
every model sees the first ``history`` seconds of a test interaction and nothing after them,
and is scored on the rest. :func:`information_curve` replays the test split of a finished
experiment run at several history lengths with all of its models (the learned ones and, with
known drivers, the true model) and writes one Table I per protocol variant:

* ``history``: ql-k levels at the MAP of the history's level posterior; LF's follower
  answers the leader's policy (the default protocol, at each history length);
* ``history_sample``: ql-k levels drawn from that posterior (ql-k models only);
* ``lf_recorded``: LF's follower answers the other car's recorded trajectory, the paper's
  variant, which reads the future it is scored on (LF only; ``uses_future = 1``);
* ``oracle``: from the interaction's start, ql-k levels at the MAP of the whole recorded
  trajectory, LF's follower on the recorded trajectory (``uses_future = 1``).

Outputs, in the run folder: ``history_curve.csv`` (``variant``, then the columns of
:data:`bridge.sim.scoring.TABLE_COLUMNS`) and ``figures/history_curve.png``; the runs stay
in ``stages/curve/`` (a rerun keeps the finished ones).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bridge.pipeline.config import ExperimentConfig
from bridge.pipeline.context import Context, StageFailed
from bridge.sim.driver_settings import STEP
from qlk.atomic import write_atomic
from qlk.tables import frame_csv

__all__ = [
    "CURVE_FILE",
    "DEFAULT_HISTORIES",
    "Variant",
    "curve_variants",
    "information_curve",
    "plot_history_curve",
]

CURVE_FILE = "history_curve.csv"
DEFAULT_HISTORIES: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0)  # [s]
QLK_MODELS = ("qlk", "true")


@dataclass(frozen=True)
class Variant:
    """One replay protocol of the curve (module doc)."""

    name: str
    """``history``, ``history_sample``, ``lf_recorded`` or ``oracle``."""
    history: float
    """History given [s]."""
    levels: str
    """The ql-k level rule (``history`` or ``fixed``)."""
    history_levels: str
    """``map`` or ``sample``."""
    lf_follower: str
    """``policy`` or ``recorded``."""
    models: tuple[str, ...] | None
    """Models replayed (``None``: all)."""

    @property
    def tag(self) -> str:
        """Run-id prefix of the variant's runs."""
        return f"{self.name}_h{self.history:g}"


def curve_variants(histories: Sequence[float]) -> list[Variant]:
    """The protocol variants of the curve, in the order of ``history_curve.csv``."""
    out: list[Variant] = []
    for h in histories:
        out.append(Variant("history", float(h), "history", "map", "policy", None))
        out.append(Variant("history_sample", float(h), "history", "sample", "policy", QLK_MODELS))
        out.append(Variant("lf_recorded", float(h), "history", "map", "recorded", ("lf",)))
    out.append(Variant("oracle", 0.0, "fixed", "map", "recorded", None))
    return out


def _variant_config(cfg: ExperimentConfig, v: Variant) -> ExperimentConfig:
    sim = cfg.simulation.replace(history=v.history, levels=v.levels,
                                 history_levels=v.history_levels, lf_follower=v.lf_follower)
    return cfg.replace(simulation=sim)


def _specs(ctx: Context, variants: Sequence[Variant]) -> list[tuple[Variant, Any]]:
    from bridge.pipeline.simulation import simulate_specs

    out = []
    for v in variants:
        vctx = dataclasses.replace(ctx, config=_variant_config(ctx.config, v))
        for spec in simulate_specs(vctx):
            if v.models is None or spec.model in v.models:
                out.append((v, dataclasses.replace(spec, run_id=f"{v.tag}__{spec.run_id}")))
    return out


def information_curve(
    cfg: ExperimentConfig,
    *,
    histories: Sequence[float] = DEFAULT_HISTORIES,
    progress: bool = True,
    figures: bool = True,
    log: Any = print,
) -> Path:
    """Replay a finished run's test split under every variant; write the curve (module doc).

    Args:
        cfg: the experiment (its output folder must hold finished ``extract`` and ``learn``
            stages, and ``recording`` with known drivers).
        histories: the history lengths [s] (multiples of 0.5 s, shorter than every test
            interaction).
        progress: show the batch's progress bar.
        figures: also draw ``figures/history_curve.png``.
        log: where progress messages go.

    Returns:
        The path of ``history_curve.csv``.

    Raises:
        FileNotFoundError: the run has no finished extraction or models.
        ValueError: a bad history length (naming it).
        StageFailed: replays failed (the finished ones are kept; rerun to retry).
    """
    from bridge.pipeline.batch import run_batch
    from bridge.sim.driver_settings import check_history

    for h in histories:
        check_history(h)
    run_dir = Path(cfg.output)
    ctx = Context(config=cfg, run_dir=run_dir, progress=progress, log=log)
    for stage in ("extract", "learn"):
        if not (ctx.stage_dir(stage) / "manifest.json").is_file():
            raise FileNotFoundError(f"{ctx.stage_dir(stage)}: not finished; run the experiment "
                                    f"first (qlk-sumo run EXPERIMENT.toml)")
    _check_lengths(ctx, histories)
    pairs = _specs(ctx, curve_variants(histories))
    out = ctx.stage_dir("curve")
    log(f"curve: {len(pairs)} replays at histories {', '.join(f'{h:g}' for h in histories)} s")
    summary = run_batch([s for _, s in pairs], "bridge.pipeline.simulation:simulation_job", out,
                        workers=cfg.batch.workers, resume=True, backend=cfg.batch.backend,
                        address=cfg.batch.address, progress=progress)
    if summary.failed:
        raise StageFailed(f"curve: {len(summary.failed)} of {summary.total} replays failed, e.g. "
                          f"{summary.failed[0]}; log: {out / 'runs' / summary.failed[0]}; rerun "
                          f"to retry only those")
    rows = _tables(ctx, pairs)
    path = run_dir / CURVE_FILE
    write_atomic(path, _csv(rows))
    if figures:
        plot_history_curve(rows, run_dir / "figures" / "history_curve.png")
    log(f"curve: {path}")
    return path


def _check_lengths(ctx: Context, histories: Sequence[float]) -> None:
    """One line naming the shortest test interaction if a history does not fit it."""
    import pandas as pd

    inter = pd.read_csv(ctx.stage_dir("extract") / "interactions.csv")
    test = inter[inter["split"] == "test"]
    if test.empty:
        raise ValueError(f"{ctx.stage_dir('extract')}: no test interaction")
    shortest = test.loc[test["n_steps"].idxmin()]
    for h in histories:
        if round(h / STEP) >= int(shortest["n_steps"]):
            raise ValueError(f"history: {h:g} s is not shorter than test interaction "
                             f"{shortest['interaction_id']} ({shortest['n_steps'] * STEP:g} s)")


def _tables(ctx: Context, pairs: Sequence[tuple[Variant, Any]]) -> list[dict[str, Any]]:
    """Table I of each variant and history (runs of one model pooled)."""
    from bridge.sim.drivers import load_driver_model
    from bridge.sim.scoring import analyse_run, table_one

    models: dict[str, Any] = {}
    by_variant: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for v, spec in pairs:
        path = str(spec.params["model"])
        if path not in models:
            models[path] = load_driver_model(path, backend=str(spec.params["backend"]))
        a = analyse_run(ctx.stage_dir("curve") / "runs" / spec.run_id,
                        recorded=ctx.stage_dir("extract"), model=models[path], write=False)
        a["algorithm"] = spec.model  # "true" and the learned models by their batch names
        by_variant.setdefault((v.name, v.history), []).append(a)
    rows = []
    for (name, _), analyses in by_variant.items():
        for r in table_one(analyses, majority=name == "history"):
            rows.append({"variant": name, **r})
    return rows


def _csv(rows: Sequence[dict[str, Any]]) -> str:
    import pandas as pd

    from bridge.sim.scoring import TABLE_COLUMNS

    return frame_csv(pd.DataFrame(rows, columns=["variant", *TABLE_COLUMNS]))


def plot_history_curve(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Traj. Score and balanced Deci. Score against the history, one line per model.

    The ``history`` variant's rows with their standard errors across pairs; the oracle
    (levels of the whole record, from the start) as a dashed level per model.
    """
    from bridge.pipeline.report import ALGORITHM_LABELS, _plt, _save_fig

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    algs = [a for a in ("true", "qlk", "pr2", "lf")
            if any(r["algorithm"] == a for r in rows)]  # fmt: skip
    for col, ax, label in (("traj_score", axes[0], "Traj. Score [m] (lower is better)"),
                           ("deci_balanced", axes[1], "balanced Deci. Score")):
        for alg in algs:
            pts = sorted((r["history_s"], r[col], r.get(f"{col}_se", 0.0)) for r in rows
                         if r["variant"] == "history" and r["algorithm"] == alg)
            if not pts:
                continue
            xs, ys, es = zip(*pts)
            line = ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3,
                               label=ALGORITHM_LABELS.get(alg, alg))
            oracle = [r[col] for r in rows if r["variant"] == "oracle" and r["algorithm"] == alg]
            if oracle:
                ax.axhline(oracle[0], ls="--", lw=1, color=line[0].get_color())
        ax.set_xlabel("history given [s]")
        ax.set_ylabel(label)
    axes[1].set_ylim(0, 1.05)
    axes[0].legend(fontsize=7, title="dashed: oracle levels", title_fontsize=7)
    fig.tight_layout()
    return _save_fig(fig, path)
