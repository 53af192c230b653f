"""The ``extract`` and ``learn`` stages: merge pairs, then models per algorithm and restart.

``extract`` writes the extraction folder of :mod:`bridge.data.demos` (``interactions.csv``,
``trajectories.csv``, ``extract.json``) on the experiment's merge grid.

``learn`` writes into its stage folder:

* ``models/<algorithm>_r<restart>.json``: every restart's model (``qlk.model.save_model``);
* ``models/<algorithm>.json``: the restart with the highest final training log-likelihood;
* ``history.csv``: ``algorithm, restart, iteration, objective, loglik, grad_norm`` and one
  column ``w:<car>:<feature>`` per weight (``loglik`` = the marginal log-likelihood of the
  training demonstrations, ``sum_xi log sum_k P(xi | w, k) P(k)``; for PR2 and LF it equals
  their plain likelihood);
* ``restarts.csv``: ``algorithm, restart, iterations, final_loglik, converged, reason, chosen``
  (and ``rho``, the switch probability of each car, with ``[experiment.learner]
  level_switch``; a restart whose level recursions break down numerically is logged,
  listed with ``reason = failed: ...`` and skipped);
* ``levels.csv``: ours' per-step filtered and smoothed level posteriors of every test
  interaction (:mod:`bridge.pipeline.levels`; with known drivers, the level each car acted
  at).

``[experiment.learner] level_switch`` gives ours level dynamics (``qlk.fit.fit``'s
``level_switch``: fixed, learned per car or shared); PR2 and LF keep their fixed levels.

Restart ``r`` of algorithm number ``j`` draws its initial weights from
``np.random.default_rng([learner.seed, j, r])``.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bridge.pipeline.interrupts import interrupt_at_safe_points
from qlk.atomic import write_atomic
from qlk.tables import frame_csv

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    from bridge.pipeline.context import Context

__all__ = ["extract_stage", "history_rows", "learn_stage", "write_levels"]


def extract_stage(ctx: Context, out: Path) -> None:
    """Extract the merge pairs of the recording onto the experiment's grid (``bridge.data``)."""
    from bridge.data.demos import write_extraction
    from bridge.data.extract import extract_interactions, pairing_for_grid
    from bridge.data.tracks import read_tracks
    from qlk.games.merge import MergeConfig, make_merge_game
    from sumo_scenarios import get

    cfg = ctx.config
    tracks_dir = ctx.stage_dir("recording") / "tracks"
    tracks, track_report = read_tracks(tracks_dir)
    ctx.log(track_report.summary())
    if track_report.rows_used == 0:
        raise ValueError(f"{tracks_dir}: no usable track rows")
    scenario = get(cfg.scenario.names[0])
    zone = scenario.merge_zone(merge_id=cfg.scenario.merge or None)
    mc = MergeConfig(**cfg.grid.merge_kwargs())
    mg = make_merge_game(mc)
    pairing = pairing_for_grid(mc)
    search = controlled = None
    if cfg.data.pairs == "controlled":
        from bridge.data.controlled import controlled_pair_search, read_controlled

        controlled = read_controlled(sorted(set(tracks["source"].astype(str))))

        def search(mapped: Any) -> Any:
            assert controlled is not None
            return controlled_pair_search(mapped, controlled[0])

    interactions, report = extract_interactions(
        tracks, zone, merge_game=mg, pairing=pairing, n_train=cfg.data.n_train,
        n_test=cfg.data.n_test, rng=np.random.default_rng(cfg.data.split_seed),
        pair_search=search,
    )
    ctx.log(report.summary())
    write_extraction(interactions, report, out, grid=mg.grid, pairing=pairing,
                     lane_spacing=zone.lane_offset, provenance={
        "stage": "extract", "tracks": [str(p) for p in track_report.files_used],
        "rows_used": track_report.rows_used, "net": str(scenario.net), "merge": zone.merge_id,
        "split_seed": cfg.data.split_seed,
    })
    if controlled is not None:
        from bridge.data.controlled import write_fidelity

        fig, _ = write_fidelity(out, interactions, controlled, mg.grid)
        ctx.log(fig.summary())


def history_rows(model: Any, algorithm: str, restart: int) -> list[dict[str, Any]]:
    """Rows of ``history.csv`` from a :class:`qlk.model.LearnedModel`'s history."""
    h = model.history
    names = [f"w:{car}:{feat}" for car, feats in zip(model.agent_names, model.feature_names)
             for feat in feats]
    rows = []
    for it, (obj, ll, gn, w) in enumerate(zip(h["objective"], h["marginal_loglik"],
                                              h["grad_norm"], h["weights"])):
        row: dict[str, Any] = {"algorithm": algorithm, "restart": restart, "iteration": it,
                               "objective": obj, "loglik": ll, "grad_norm": gn}
        row.update(zip(names, w))
        rows.append(row)
    return rows


def learn_stage(ctx: Context, out: Path) -> None:
    """Learn every algorithm x restart on the training split (``qlk.fit.fit``).

    A Ctrl-C stops the stage between two evaluations of a fit
    (:func:`~bridge.pipeline.interrupts.interrupt_at_safe_points`).
    """
    with interrupt_at_safe_points() as poll:
        _learn(ctx, out, poll)


def _learn(ctx: Context, out: Path, poll: Callable[[], None]) -> None:
    import pandas as pd

    from bridge.data.demos import load_demonstrations, load_merge_config
    from qlk.fit import fit
    from qlk.games.merge import make_merge_game
    from qlk.hierarchy import QLKSettings
    from qlk.model import save_model

    cfg = ctx.config.learner
    extract_dir = ctx.stage_dir("extract")
    mg = make_merge_game(load_merge_config(extract_dir))
    demos = load_demonstrations(extract_dir, split="train", game=mg.game)
    settings = QLKSettings(levels=cfg.levels, rationality=cfg.rationality, backend=cfg.backend)
    ctx.log(f"learn: {len(demos)} training demonstrations, {sum(d.n_steps for d in demos)} "
            f"steps, grid {mg.config.shape} ({mg.game.n_states} states)")
    history: list[dict[str, Any]] = []
    summary: list[dict[str, Any]] = []
    models = out / "models"
    models.mkdir(parents=True, exist_ok=True)
    for j, alg in enumerate(cfg.algorithms):
        best: tuple[float, int] | None = None
        for r in range(cfg.restarts):
            ctx.log(f"learn: {alg}, restart {r + 1}/{cfg.restarts}")
            dynamics = {"level_switch": _spec(cfg.level_switch)} if alg == "qlk" else {}
            try:
                model = fit(
                    alg, mg, demos, rng=np.random.default_rng([cfg.seed, j, r]),
                    settings=settings, learning_rate=cfg.learning_rate, l2=cfg.l2,
                    max_iter=cfg.max_iter, tol_grad=cfg.tol_grad,
                    method=cfg.method,  # type: ignore[arg-type]
                    progress=ctx.progress, extra={"restart": r, "experiment": ctx.config.name},
                    callback=lambda _rec: poll(), **dynamics,
                )  # fmt: skip
            except RuntimeError as exc:  # the level dynamics' recursions broke down
                if not dynamics or dynamics["level_switch"] == 0.0:
                    raise
                ctx.log(f"learn: {alg}, restart {r + 1}: failed ({exc}); skipped")
                summary.append({"algorithm": alg, "restart": r, "iterations": 0,
                                "final_loglik": float("nan"), "converged": False,
                                "reason": f"failed: {exc}", "chosen": False, "rho": ""})
                continue
            save_model(models / f"{alg}_r{r}.json", model)
            rows = history_rows(model, alg, r)
            history.extend(rows)
            final = float(rows[-1]["loglik"])
            summary.append({"algorithm": alg, "restart": r, "iterations": len(rows) - 1,
                            "final_loglik": final,
                            "converged": bool(model.extra.get("converged", False)),
                            "reason": str(model.extra.get("reason", "")), "chosen": False,
                            **({"rho": " ".join(f"{x:.6g}" for x in model.rho)}
                               if cfg.level_switch != 0.0 else {})})  # fmt: skip
            if best is None or final > best[0]:
                best = (final, r)
        if best is None:
            raise RuntimeError(f"learn: {alg}: every restart failed (restarts.csv)")
        shutil.copyfile(models / f"{alg}_r{best[1]}.json", models / f"{alg}.json")
        for row in summary:
            if row["algorithm"] == alg and row["restart"] == best[1]:
                row["chosen"] = True
        ctx.log(f"learn: {alg}: best restart {best[1]}, training log-likelihood {best[0]:.2f}")
    for name, rows in (("history.csv", history), ("restarts.csv", summary)):
        write_atomic(out / name, frame_csv(pd.DataFrame(rows)))
    if "qlk" in cfg.algorithms:
        write_levels(models / "qlk.json", extract_dir, out, backend=cfg.backend.value)


def _spec(value: Any) -> Any:
    """``[experiment.learner] level_switch`` as ``qlk.fit.fit``'s ``level_switch``."""
    return "learn" if value == "learn" else value


def write_levels(model: Path, extract_dir: Path, out: Path, *, backend: str = "fast") -> Path:
    """Write ``out/levels.csv``: ``model``'s per-step level posteriors of the test split."""
    from bridge.pipeline.levels import LEVELS_FILE, acting_levels, level_table, with_acting_levels

    table, _ = level_table(model, extract_dir, split="test", backend=backend)
    table = with_acting_levels(table, acting_levels(extract_dir))
    return write_atomic(out / LEVELS_FILE, frame_csv(table))
