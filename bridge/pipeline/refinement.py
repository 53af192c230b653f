"""The grid-refinement study: what the merge grid's resolution does to every result.

``qlk-sumo run experiments/grid_refinement.toml`` runs this module when the TOML has an
``[experiment.refinement]`` table (:class:`RefinementConfig`). For every experiment file of
``experiments`` (ordinary experiments: the known-level one, the paper one) and every grid
of ``grids`` it runs that experiment as an ordinary run in ``RUN/stages/<name>_x<n_x>/``,
with both cars on ``n_x`` longitudinal cells and ``n_v`` speed levels, the study's
``restarts`` and ``simulation_seeds``, and (with known drivers) ``known_driver_algorithms``
(:func:`sub_config`). A grid's cell is ``dv * step`` long (``dv = v_max / (n_v - 1)``,
:class:`qlk.games.MergeConfig`), so grids whose ``(n_x - 1) / (n_v - 1)`` is the same span
the same road and differ only in resolution; the accelerations refine with the speeds
(:meth:`RefinementGrid.accelerations`): a car's speed can change by one level per step.
The learn stage runs in a child process whose wall time and peak resident memory are the
learner's cost (:func:`learn_cost`).

Written into ``RUN/``:

* ``refinement.csv``: one row per experiment and grid (:func:`refinement_row`):
  ``experiment``, ``n_x``, ``n_v``, ``cell_m`` [m], ``speed_step`` [m/s], ``n_states``;
  ``discretisation_m`` [m], the mean distance between a recorded car's position (merge
  frame) and its grid cell's, over every extracted step of both cars, and
  ``discretisation_speed`` [m/s], the same for speeds; the learner's ``learn_seconds``
  [s], ``iterations`` (all algorithms and restarts), ``seconds_per_iteration`` [s] and
  ``learn_peak_gib`` [GiB]; with known drivers, the round trip's ``state_match`` and
  ``on_grid`` (``fidelity.csv``) and ours' ``pcc``, ``scc`` and ``level_accuracy``
  (``recovery.csv``); every run's Table I score of each algorithm
  (``<algorithm>_traj_score`` [m], ``<algorithm>_deci_balanced``);
* ``table1.csv``: every run's Table I with ``experiment``, ``n_x`` and ``n_v`` in front;
* ``figures/refinement.png``: each figure of ``refinement.csv`` against the cell length.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar

import numpy as np
import pandas as pd
from pydantic import Field, Strict, StrictInt

from bridge.pipeline.config import (
    Algorithm,
    AlgorithmList,
    ExperimentConfig,
    Positive,
    load_config,
)
from bridge.settings import Settings, StandaloneSettings, setting
from qlk.atomic import write_atomic
from qlk.tables import frame_csv

__all__ = [
    "RefinementConfig",
    "RefinementGrid",
    "discretisation_error",
    "has_refinement_section",
    "learn_cost",
    "refinement_row",
    "run_refinement",
    "sub_config",
]


class RefinementGrid(Settings):
    """One resolution of the study: both cars' longitudinal cells and speed levels."""

    SECTION: ClassVar[str] = "experiment.refinement.grids"
    n_x: Annotated[StrictInt, Field(ge=2)] = setting(25, "Longitudinal cells of each car.")
    n_v: Annotated[StrictInt, Field(ge=2)] = setting(3, "Speed levels of each car.")

    def accelerations(self, v_max: float, a_max: float) -> tuple[float, ...]:
        """Every multiple of the grid's speed change per step ``dv / step`` within ``a_max``.

        The accelerations refine with the speeds: the demo's 3 speed levels give -12/0/12
        m/s^2, the paper's 5 give its -12/-6/0/6/12 (``v_max = 12`` m/s, ``a_max = 12``
        m/s^2).
        """
        from qlk.games.merge_config import STEP

        unit = v_max / (self.n_v - 1) / STEP
        k = int(np.floor(a_max / unit + 1e-9))
        return tuple(float(unit * j) for j in range(-k, k + 1))


class RefinementConfig(StandaloneSettings):
    """A grid-refinement study, ``[experiment.refinement]`` (module doc)."""

    SECTION: ClassVar[str] = "experiment.refinement"
    TABLE: ClassVar[str] = "refinement"
    name: str = setting("grid_refinement", "Study name.")
    output: str = setting("results/grid_refinement", "Output folder.")
    experiments: Annotated[tuple[Annotated[str, Strict()], ...], Field(min_length=1)] = setting(
        ("experiments/known_levels.toml", "experiments/paper.toml"),
        "Experiment files run at every grid (relative to the working directory).")
    grids: Annotated[tuple[RefinementGrid, ...], Field(min_length=1)] = setting(
        (RefinementGrid(n_x=25, n_v=3), RefinementGrid(n_x=50, n_v=5),
         RefinementGrid(n_x=75, n_v=7)),
        "The resolutions, coarsest first: inline tables of `n_x` (longitudinal cells) and "
        "`n_v` (speed levels) of each car.")
    max_acceleration: Positive = setting(
        12.0, "Both cars' accelerations at a grid are every multiple of its speed change per "
        "step within this bound.", unit="m/s^2")
    known_driver_algorithms: AlgorithmList = setting(
        (Algorithm.QLK,), "Algorithms learned in an experiment with known drivers (its "
        "figures are ours' recovery and the round trip's fidelity); the others learn their "
        "own `[experiment.learner] algorithms`.")
    restarts: Annotated[StrictInt, Field(ge=1)] = setting(
        1, "Learner restarts of every run (replaces the experiment's).")
    simulation_seeds: Annotated[tuple[Annotated[StrictInt, Field(ge=0)], ...],
                                Field(min_length=1)] = setting(
        (0, 1), "Replay seeds of every run (replace the experiment's).")


def has_refinement_section(path: str | Path) -> bool:
    """Whether a TOML file is a grid-refinement study; False if unreadable."""
    return RefinementConfig.in_file(path)


def sub_config(base: ExperimentConfig, study: RefinementConfig, grid: RefinementGrid,
               run_dir: Path) -> ExperimentConfig:  # fmt: skip
    """The ordinary run of experiment ``base`` at ``grid`` (module doc)."""
    from qlk.games import MergeConfig

    v_max = MergeConfig(**base.grid.merge_kwargs()).v_max
    acc = grid.accelerations(v_max, study.max_acceleration)
    learner = base.learner.replace(restarts=study.restarts)
    if base.drivers.enabled:
        learner = learner.replace(algorithms=study.known_driver_algorithms)
    return base.replace(
        name=f"{base.name}_x{grid.n_x}",
        output=str(run_dir / "stages" / f"{base.name}_x{grid.n_x}"),
        departures=(*base.departures,
                    f"grid-refinement study: {grid.n_x} cells and {grid.n_v} speed levels per "
                    f"car, accelerations {list(acc)} m/s^2, {study.restarts} restart(s), "
                    f"algorithms {[a.value for a in learner.algorithms]}, seeds "
                    f"{list(study.simulation_seeds)}"),
        grid=base.grid.replace(n_x1=grid.n_x, n_x2=grid.n_x, n_v1=grid.n_v, n_v2=grid.n_v,
                               accelerations=acc),
        learner=learner,
        simulation=base.simulation.replace(seeds=study.simulation_seeds),
    )


def discretisation_error(trajectories: pd.DataFrame) -> tuple[float, float]:
    """Mean position [m] and speed [m/s] distance between recorded cars and their cells.

    ``trajectories`` is an extraction's ``trajectories.csv``: per car and step the merge
    frame position ``s``, ``lat`` and speed ``v`` and the grid cell's ``grid_x``,
    ``grid_lat`` and ``grid_v``.
    """
    t = trajectories
    pos = np.hypot(t["s"] - t["grid_x"], t["lat"] - t["grid_lat"])
    return float(pos.mean()), float((t["v"] - t["grid_v"]).abs().mean())


def learn_cost(sub: ExperimentConfig, out: Path, *, force: bool = False) -> dict[str, float]:
    """Run ``sub``'s learn stage in a child process; its wall time [s] and peak memory [GiB].

    The child first learns every algorithm of ``sub`` for one iteration on the small merge
    game (so that no grid pays the numba kernels' compilation), then times the learn stage
    and reads its own resident high-water mark (``VmHWM``: exec starts it afresh, unlike the
    ``ru_maxrss`` a forked child inherits). The figures go to ``out/learn_cost.json`` and are
    kept while the learn stage is up to date (a rerun that finds it so returns them
    unchanged); ``force`` relearns.

    Raises:
        RuntimeError: the child failed (its exit status named).
    """
    cfg_file, cost_file = out / "refinement_config.json", out / "learn_cost.json"
    write_atomic(cfg_file, json.dumps(sub.to_dict(), indent=2, sort_keys=True) + "\n")
    manifest = Path(sub.output) / "stages" / "learn" / "manifest.json"
    before = manifest.read_bytes() if manifest.is_file() else b""
    measured = out / "learn_cost.new.json"
    code = subprocess.call([sys.executable, "-m", "bridge.pipeline.refinement",
                            "--learn-forced" if force else "--learn", str(cfg_file),
                            str(measured)])  # fmt: skip
    if code:
        raise RuntimeError(f"{sub.output}: the learn stage failed (exit {code})")
    if manifest.read_bytes() == before and cost_file.is_file():
        measured.unlink(missing_ok=True)
        return dict(json.loads(cost_file.read_text()))
    os.replace(measured, cost_file)
    return dict(json.loads(cost_file.read_text()))


def _peak_gib() -> float:
    """This process's resident high-water mark [GiB] (``/proc/self/status``, else rusage)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 2**20  # kB
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def _warm_up(algorithms: tuple[str, ...], backend: str) -> None:
    """One iteration of each algorithm on the small merge game (compiles the kernels)."""
    from qlk import QLKSettings, fit, sample_demonstration, solve_hierarchy
    from qlk.games import make_game

    merge = make_game("merge-small")
    settings = QLKSettings(backend=backend)
    theta = merge.game.join_weights([[1.0, -0.5, 1.0], [1.0, -0.5, 1.0]])
    truth = solve_hierarchy(merge.game, theta, settings, gradients=False)
    rng = np.random.default_rng(0)
    demo = sample_demonstration(merge.game, truth, (1, 0), start=0, max_steps=5, rng=rng)
    for alg in algorithms:
        fit(alg, merge, [demo], rng=rng, settings=settings, max_iter=1)


def refinement_row(sub: ExperimentConfig, grid: RefinementGrid, experiment: str,
                   cost: Mapping[str, float]) -> dict[str, Any]:  # fmt: skip
    """The ``refinement.csv`` row of one finished run (module doc)."""
    from qlk.games import MergeConfig

    run = Path(sub.output)
    mc = MergeConfig(**sub.grid.merge_kwargs())
    pos, speed = discretisation_error(pd.read_csv(run / "stages" / "extract" /
                                                  "trajectories.csv"))  # fmt: skip
    restarts = pd.read_csv(run / "stages" / "learn" / "restarts.csv")
    iterations = int(restarts["iterations"].sum())
    row: dict[str, Any] = {
        "experiment": experiment, "n_x": grid.n_x, "n_v": grid.n_v, "cell_m": mc.dx1,
        "speed_step": mc.dv1, "n_states": sub.grid.n_states, "discretisation_m": pos,
        "discretisation_speed": speed, "learn_seconds": cost["learn_seconds"],
        "iterations": iterations,
        "seconds_per_iteration": cost["learn_seconds"] / max(iterations, 1),
        "learn_peak_gib": cost["learn_peak_gib"],
    }  # fmt: skip
    if (run / "fidelity.csv").is_file():
        fid = pd.read_csv(run / "fidelity.csv").iloc[0]
        rec = pd.read_csv(run / "recovery.csv").set_index("algorithm").loc["qlk"]
        row |= {"state_match": fid["state_match"], "on_grid": fid["on_grid"],
                "pcc": rec["pcc"], "scc": rec["scc"], "level_accuracy": rec["level_accuracy"]}
    for _, r in pd.read_csv(run / "table1.csv").iterrows():
        row[f"{r['algorithm']}_traj_score"] = r["traj_score"]
        row[f"{r['algorithm']}_deci_balanced"] = r["deci_balanced"]
    return row


def run_refinement(
    path: str | Path,
    *,
    out: str | Path | None = None,
    progress: bool = True,
    force: bool = False,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Run the study of the TOML file ``path`` (module doc); returns its folder.

    Every run is an ordinary experiment run: a rerun keeps its up-to-date stages.

    Raises:
        ValueError: bad TOML (file and key named), or a bad experiment file.
        StageFailed: a stage of a run failed.
        RuntimeError: a learn stage's child process failed.
    """
    from bridge.pipeline.ownership import own_output
    from bridge.pipeline.stages import STAGES, run_experiment

    path = Path(path)
    study = RefinementConfig.read(path)
    run_dir = Path(out or study.output)
    sink = log or (lambda m: print(m, flush=True))
    bases = [load_config(p) for p in study.experiments]
    with own_output(run_dir, log=sink):
        write_atomic(run_dir / "experiment.json",
                     json.dumps(study.to_dict(), indent=2, sort_keys=True) + "\n")
    rows, tables = [], []
    for base in bases:
        for grid in study.grids:
            sub = sub_config(base, study, grid, run_dir)
            sink(f"refinement: {base.name} at {grid.n_x} cells, {grid.n_v} speed levels -> "
                 f"{sub.output}")
            run_experiment(sub, stage="extract", upstream=True, progress=progress,
                           force=force, log=sink)  # fmt: skip
            cost = learn_cost(sub, Path(sub.output), force=force)
            for stage in STAGES[STAGES.index("learn") + 1:]:
                run_experiment(sub, stage=stage, progress=progress, force=force, log=sink)
            rows.append(refinement_row(sub, grid, base.name, cost))
            t1 = pd.read_csv(Path(sub.output) / "table1.csv")
            t1.insert(0, "n_v", grid.n_v)
            t1.insert(0, "n_x", grid.n_x)
            t1.insert(0, "experiment", base.name)
            tables.append(t1)
    with own_output(run_dir, log=sink):
        table = pd.DataFrame(rows)
        write_atomic(run_dir / "refinement.csv", frame_csv(table))
        write_atomic(run_dir / "table1.csv", frame_csv(pd.concat(tables, ignore_index=True)))
        plot_refinement(table, run_dir / "figures" / "refinement.png")
    return run_dir


_PANELS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("discretisation", ("discretisation_m",), "mean |recorded - cell| [m]"),
    ("known drivers: recovery", ("pcc", "scc", "level_accuracy", "state_match"), ""),
    ("Table I: trajectory score", ("qlk_traj_score", "pr2_traj_score", "lf_traj_score",
                                   "true_traj_score"), "[m]"),
    ("Table I: balanced decision score", ("qlk_deci_balanced", "pr2_deci_balanced",
                                          "lf_deci_balanced", "true_deci_balanced"), ""),
    ("learner: time per iteration", ("seconds_per_iteration",), "[s]"),
    ("learner: peak memory", ("learn_peak_gib",), "[GiB]"),
)  # fmt: skip
"""The figure's panels: title, ``refinement.csv`` columns, y label."""


_COLOURS = {"qlk": "C0", "pr2": "C1", "lf": "C2", "true": "C3", "pcc": "C0", "scc": "C1",
            "level": "C2", "state": "C3"}  # fmt: skip
"""One colour per algorithm (or figure) across the panels: the column name's first word."""


def _colour(column: str) -> str:
    return _COLOURS.get(column.split("_")[0], "C0")


def plot_refinement(table: pd.DataFrame, path: Path) -> Path:
    """Every figure of ``refinement.csv`` against the cell length, one line per experiment."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7), squeeze=False)
    for ax, (title, columns, ylabel) in zip(axes.flat, _PANELS, strict=True):
        for ls, (name, g) in zip(("-", "--", ":"), table.groupby("experiment", sort=False),
                                 strict=False):  # fmt: skip
            g = g.sort_values("cell_m")
            for col in (c for c in columns if c in g and g[c].notna().any()):
                ax.plot(g["cell_m"], g[col], ls, marker="o", color=_colour(col),
                        label=f"{name}: {col}")  # fmt: skip
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("cell length [m]", fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.invert_xaxis()  # finer to the right
        ax.legend(fontsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _learn_child(config_file: str, force: bool, cost_file: str) -> int:
    """The child process of :func:`learn_cost`: warm-up, then the timed learn stage."""
    from bridge.pipeline.stages import run_experiment

    cfg = ExperimentConfig(**json.loads(Path(config_file).read_text()))
    _warm_up(tuple(a.value for a in cfg.learner.algorithms), cfg.learner.backend)
    start = time.perf_counter()
    run_experiment(cfg, stage="learn", progress=False, force=force)
    cost = {"learn_seconds": time.perf_counter() - start, "learn_peak_gib": _peak_gib()}
    write_atomic(Path(cost_file), json.dumps(cost, indent=2) + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover - the child of learn_cost
    if len(sys.argv) != 4 or sys.argv[1] not in ("--learn", "--learn-forced"):
        raise SystemExit("usage: python -m bridge.pipeline.refinement --learn CONFIG.json "
                         "COST.json")
    raise SystemExit(_learn_child(sys.argv[2], sys.argv[1] == "--learn-forced", sys.argv[3]))
