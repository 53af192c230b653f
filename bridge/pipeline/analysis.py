"""The ``analyse`` stage: Table I per simulation run, and the example interaction of the report.

Writes into its stage folder:

* ``table1_runs.csv``: one row per done simulation run, ``run_id, algorithm, seed, demand`` and
  the scores of ``bridge.sim``'s analysis of that run against the recorded test interactions
  (at least ``traj_score_m``, the paper's Traj. Score, and ``decision_score``, its Deci. Score);
* ``example.csv``: the test interaction drawn in the road figure (paper Fig. 5, right):
  ``source`` (``recorded`` or an algorithm), ``role`` (``merger`` / ``target``), ``time`` [s]
  from the interaction's start, ``x`` = ``s`` (front bumper along the carriageway, 0 = end of
  the ending lane) [m], ``y`` = ``lat`` (from the ending-lane centre toward the target lane)
  [m]; the regenerations are those of the first seed and demand level.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bridge.pipeline.manifest import atomic_write_text

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from bridge.pipeline.stages import Context

__all__ = ["analyse_stage", "example_frame"]

STEP = 0.5  # [s] the merge game's sampling period


def _csv(df: pd.DataFrame) -> str:
    buf = io.StringIO()
    df.to_csv(buf, index=False, lineterminator="\n")
    return buf.getvalue()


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


def _table1_rows(ctx: Context) -> pd.DataFrame:
    """Per-run Table-I rows from ``bridge.sim``'s analysis of every done run."""
    import pandas as pd

    from bridge.pipeline.batch import run_status
    from bridge.pipeline.simulation import simulate_specs
    from bridge.pipeline.stages import _api

    analyse_run = _api("bridge.sim.analysis", "table1_row")
    runs_dir = ctx.stage_dir("simulate") / "runs"
    rows: list[dict[str, Any]] = []
    for spec in simulate_specs(ctx):
        if run_status(runs_dir, spec) != "done":
            continue
        scores = dict(analyse_run(runs_dir / spec.run_id, ctx.stage_dir("extract")))
        rows.append({"run_id": spec.run_id, "algorithm": spec.model, "seed": spec.seed,
                     "demand": spec.demand, **scores})
    return pd.DataFrame(rows)


def analyse_stage(ctx: Context, out: Path) -> None:
    """Write ``table1_runs.csv`` and ``example.csv``."""
    import pandas as pd

    table = _table1_rows(ctx)
    atomic_write_text(out / "table1_runs.csv", _csv(table))
    extract = ctx.stage_dir("extract")
    inter = pd.read_csv(extract / "interactions.csv")
    test_ids = sorted(int(i) for i in inter.loc[inter["split"] == "test", "interaction_id"])
    k = ctx.config.report.example_interaction
    if k >= len(test_ids):
        raise ValueError(f"experiment.report.example_interaction: {k} is beyond the "
                         f"{len(test_ids)} test interactions")
    steps = pd.read_csv(ctx.stage_dir("simulate") / "tables" / "steps.csv")
    sim = ctx.config.simulation
    ex = example_frame(pd.read_csv(extract / "trajectories.csv"), steps, test_ids[k],
                       seed=sim.seeds[0], demand=sim.demand[0])
    atomic_write_text(out / "example.csv", _csv(ex))
    ctx.log(f"analyse: {len(table)} runs scored; example interaction {test_ids[k]}")
