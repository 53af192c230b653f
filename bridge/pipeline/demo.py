"""``qlk-sumo demo`` (= ``make demo``): the main job, small and fast, on the shipped data.

Runs ``experiments/demo.toml`` through every stage (shipped network, shipped SUMO recording,
extraction of 30 + 15 merge pairs, learning with ours, PR2-MaxEnt and LF-MaxEnt, replay of every
test interaction in SUMO with each learned model, analysis, report into ``results/demo/``),
prints where it departs from the paper, the Table-I-style summary, the wall time and where the
files are. It refuses to write into ``results/paper/``.

Stages whose APIs are not in the project yet are reported as such and not run (the demo never
fakes outputs); the stages before them still run.
"""

from __future__ import annotations

import time
from pathlib import Path

from bridge.pipeline.config import ExperimentConfig, load_config
from bridge.pipeline.ownership import own_output
from bridge.pipeline.stages import STAGES, run_experiment, stage_available

__all__ = ["demo_config", "run_demo"]

_REPO = Path(__file__).resolve().parents[2]


def demo_config(out: str | None = None) -> ExperimentConfig:
    """The demo experiment (``experiments/demo.toml``), optionally with another output folder.

    Raises:
        FileNotFoundError: if the experiment file is not found.
        ValueError: if the output folder is ``results/paper``.
    """
    for base in (_REPO, Path.cwd()):
        path = base / "experiments" / "demo.toml"
        if path.exists():
            break
    else:
        raise FileNotFoundError("experiments/demo.toml: not found (run from the repository)")
    cfg = load_config(path)
    if out is not None:
        cfg = cfg.replace(output=out)
    target = Path(cfg.output).resolve()
    paper = (Path.cwd() / "results" / "paper").resolve()
    if target == paper or paper in target.parents or target == (_REPO / "results" / "paper"):
        raise ValueError(f"output: the demo never writes into {paper}")
    return cfg


def run_demo(*, out: str | None = None, progress: bool = True) -> int:
    """Run the demo and print its summary; return the exit code."""
    t0 = time.perf_counter()
    cfg = demo_config(out)
    print(f"qlk-sumo demo: experiment {cfg.name!r} -> {cfg.output}/")
    print("Departures from the paper (to run in about a minute on 2 cores):")
    for d in cfg.departures:
        print(f"  - {d}")
    missing = {}
    for name in STAGES:
        why = stage_available(name)
        if why is not None:
            missing[name] = why
    runnable = list(STAGES)
    if missing:
        first = next(n for n in STAGES if n in missing)
        runnable = list(STAGES[: STAGES.index(first)])
        print("NOT COMPLETE: these stages cannot run yet, their APIs are not in the project:")
        for n, why in missing.items():
            print(f"  - {n}: {why}")
        if runnable:
            print(f"Running what exists: {', '.join(runnable)}")
    with own_output(cfg.output):  # one owner for the whole demo, not stage by stage
        for name in runnable:
            run_experiment(cfg, stage=name, progress=progress)
    if not missing:
        import pandas as pd

        from bridge.pipeline.report import format_table1

        table = Path(cfg.output) / "table1.csv"
        if table.exists():
            print("\nTable I (demo; means over runs, +- standard deviation):")
            print(format_table1(pd.read_csv(table)))
    wall = time.perf_counter() - t0
    print(f"\nwall time: {wall / 60:.1f} min ({wall:.0f} s)")
    print(f"files: {Path(cfg.output).resolve()}/ (tables *.csv, figures/*.png; "
          f"see results/README.md)")
    return 0
