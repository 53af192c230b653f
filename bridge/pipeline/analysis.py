"""The ``analyse`` stage: Table I per simulation run, and the example interaction of the report.

Writes into its stage folder:

* ``table1_runs.csv``: one row per done simulation run, ``run_id, algorithm, seed, scenario,
  demand`` and ``bridge.sim.scoring.table_one`` of that run against the recorded test
  interactions (``interactions, traj_score`` [m] (the paper's Traj. Score), ``ade, fde`` [m],
  ``deci_score`` (its Deci. Score), ``loglik_recorded_per_step, loglik_logged_per_step,
  collisions``);
* ``analysis.csv``: one row per run and test interaction (``bridge.sim.scoring.analyse_run``);
* ``table1_pooled.csv``: ``table_one`` over all runs of each algorithm pooled;
* ``example.csv``: the test interaction drawn in the road figure (paper Fig. 5, right):
  ``source`` (``recorded`` or an algorithm), ``role`` (``merger`` / ``target``), ``time`` [s]
  from the interaction's start, ``x`` = ``s`` (front bumper along the carriageway, 0 = end of
  the ending lane) [m], ``y`` = ``lat`` (from the ending-lane centre toward the target lane)
  [m]; the regenerations are those of the first seed and demand level;
* ``ssm_summary.csv``: one row per algorithm, ``algorithm`` and
  :data:`bridge.sim.scoring.SSM_SUMMARY_COLUMNS` over the interactions of all its runs (the
  batch's ``ssm_pairs.csv``, SUMO's SSM device; written when the runs carried it).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from qlk.atomic import write_atomic
from qlk.tables import frame_csv

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from bridge.pipeline.context import Context

__all__ = ["analyse_stage", "example_frame", "ssm_table"]

STEP = 0.5  # [s] the merge game's sampling period


def example_frame(recorded: pd.DataFrame, steps: pd.DataFrame, interaction_id: int, *,
                  seed: int, demand: float) -> pd.DataFrame:
    """The rows of ``example.csv`` for one interaction (see the module docstring).

    Args:
        recorded: the extraction's ``trajectories.csv`` (car 1 = merger, car 2 = target).
        steps: the batch's collected ``steps.csv`` (key columns ``model, seed, demand``).
        interaction_id: the interaction.
        seed: the simulation seed whose regenerations are drawn.
        demand: the demand level whose regenerations are drawn.
    """
    import pandas as pd

    parts = []
    rec = recorded[recorded["interaction_id"] == interaction_id]
    for car, role in ((1, "merger"), (2, "target")):
        r = rec[rec["car"] == car].sort_values("step")
        parts.append(pd.DataFrame({"source": "recorded", "role": role,
                                   "time": r["step"].to_numpy() * STEP,
                                   "x": r["s"].to_numpy(), "y": r["lat"].to_numpy()}))
    sim = steps[(steps["interaction_id"] == interaction_id) & (steps["seed"] == seed)
                & (steps["demand"] == demand) & steps["role"].isin(["merger", "target"])]
    for model, g in sim.groupby("model", sort=False):
        t0 = float(g["time"].min())
        for role in ("merger", "target"):
            r = g[g["role"] == role].sort_values("time")
            parts.append(pd.DataFrame({"source": str(model), "role": role,
                                       "time": r["time"].to_numpy() - t0,
                                       "x": r["s"].to_numpy(), "y": r["lat"].to_numpy()}))
    return pd.concat(parts, ignore_index=True)


def ssm_table(path: Path) -> pd.DataFrame | None:
    """The surrogate safety measures per algorithm of a batch's ``ssm_pairs.csv``.

    Returns:
        One row per algorithm (``model``), in the order they first appear: ``algorithm`` and
        :data:`bridge.sim.scoring.SSM_SUMMARY_COLUMNS`; ``None`` if the file does not exist.
    """
    import csv

    import pandas as pd

    from bridge.sim.scoring import ssm_summary

    if not path.is_file():
        return None
    by_alg: dict[str, list[dict[str, str]]] = {}
    with path.open(newline="") as fh:
        for r in csv.DictReader(fh):
            by_alg.setdefault(r["model"], []).append(r)
    return pd.DataFrame([{"algorithm": a, **ssm_summary(rs)} for a, rs in by_alg.items()])


def _analyse_runs(ctx: Context) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """``bridge.sim.scoring`` of every done run.

    Returns:
        Per-run Table I, per-interaction rows, and the pooled ``table_one`` per algorithm.
    """
    import pandas as pd

    from bridge.pipeline.batch import run_status
    from bridge.pipeline.simulation import simulate_specs
    from bridge.sim.drivers import load_driver_model
    from bridge.sim.scoring import SE_COLUMNS, analyse_run, majority_row, table_one

    runs_dir = ctx.stage_dir("simulate") / "runs"
    models: dict[str, Any] = {}
    per_run: list[dict[str, Any]] = []
    per_interaction: list[dict[str, Any]] = []
    analyses = []
    specs = [s for s in simulate_specs(ctx) if run_status(runs_dir, s) == "done"]
    from tqdm import tqdm

    for spec in tqdm(specs, desc="analyse", unit="run", disable=None if ctx.progress else True):
        path = str(spec.params["model"])
        if path not in models:  # solve each model's hierarchy once
            models[path] = load_driver_model(path, backend=str(spec.params["backend"]))
        a = analyse_run(runs_dir / spec.run_id, recorded=ctx.stage_dir("extract"),
                        model=models[path], write=False)
        analyses.append(a)
        row = dict(table_one([a], majority=False)[0])
        for k in ("algorithm", "runs", *SE_COLUMNS):  # errors across pairs: table1_pooled.csv
            row.pop(k, None)
        key = {"run_id": spec.run_id, "algorithm": spec.model, "seed": spec.seed,
               "scenario": spec.scenario, "demand": spec.demand}
        per_run.append({**key, **row})
        per_interaction.extend({**key, **{k: v for k, v in r.items() if k != "run_id"}}
                               for r in a["rows"])
    if per_interaction:  # the trivial rule on the same test interactions, as its own "run"
        row = majority_row(per_interaction)
        row["history_s"] = analyses[0]["protocol"]["history_s"]  # the same test futures
        for k in ("runs", *SE_COLUMNS):
            row.pop(k, None)
        per_run.append({"run_id": "majority", "scenario": "", **row})
    pooled = pd.DataFrame(table_one(analyses)) if analyses else pd.DataFrame()
    return pd.DataFrame(per_run), pd.DataFrame(per_interaction), pooled


def analyse_stage(ctx: Context, out: Path) -> None:
    """Write ``table1_runs.csv``, ``analysis.csv``, ``table1_pooled.csv`` and ``example.csv``."""
    import pandas as pd

    table, per_interaction, pooled = _analyse_runs(ctx)
    write_atomic(out / "table1_runs.csv", frame_csv(table))
    write_atomic(out / "analysis.csv", frame_csv(per_interaction))
    write_atomic(out / "table1_pooled.csv", frame_csv(pooled))
    ssm = ssm_table(ctx.stage_dir("simulate") / "tables" / "ssm_pairs.csv")
    if ssm is not None:
        write_atomic(out / "ssm_summary.csv", frame_csv(ssm))
    extract = ctx.stage_dir("extract")
    inter = pd.read_csv(extract / "interactions.csv")
    test_ids = sorted(int(i) for i in inter.loc[inter["split"] == "test", "interaction_id"])
    k = ctx.config.report.example_interaction
    if k >= len(test_ids):
        raise ValueError(f"experiment.report.example_interaction: {k} is beyond the "
                         f"{len(test_ids)} test interactions")
    steps = pd.read_csv(ctx.stage_dir("simulate") / "tables" / "steps.csv", dtype={"model": str})
    sim = ctx.config.simulation
    ex = example_frame(pd.read_csv(extract / "trajectories.csv"), steps, test_ids[k],
                       seed=sim.seeds[0], demand=sim.demand[0])
    write_atomic(out / "example.csv", frame_csv(ex))
    if ctx.config.drivers.enabled:
        from bridge.pipeline.known import TRUE_MODEL, recovery_rows

        learned = {str(a): ctx.stage_dir("learn") / "models" / f"{a}.json"
                   for a in ctx.config.learner.algorithms}  # fmt: skip
        truth = ctx.stage_dir("recording") / TRUE_MODEL
        rec = pd.DataFrame(recovery_rows(learned, truth, extract,
                                         backend=ctx.config.learner.backend))  # fmt: skip
        write_atomic(out / "recovery.csv", frame_csv(rec))
        if (extract / "fidelity.csv").exists():
            write_atomic(out / "fidelity.csv", (extract / "fidelity.csv").read_bytes())
        ctx.log("analyse: recovery " + "; ".join(
            f"{r.algorithm} PCC {r.pcc:.3f} SCC {r.scc:.3f}" for r in rec.itertuples()))
    ctx.log(f"analyse: {len(table)} runs scored; example interaction {test_ids[k]}")
