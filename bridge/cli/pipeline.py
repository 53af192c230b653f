"""``qlk-sumo run | batch | report | demo``: experiments end to end (:mod:`bridge.pipeline`)."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["register"]


def _run(args: argparse.Namespace) -> int:
    from bridge.pipeline.config import load_config
    from bridge.pipeline.live import has_live_section, run_live
    from bridge.pipeline.refinement import has_refinement_section, run_refinement
    from bridge.pipeline.stages import STAGES, run_experiment

    if has_live_section(args.experiment):  # [experiment.live]: bridge.pipeline.live
        if args.stage is not None:
            raise ValueError("--stage: a live experiment has no stages")
        out = run_live(args.experiment, out=args.out, progress=not args.quiet,
                       force=args.force)
        print(f"live: {out / 'live.csv'}")
        return 0
    if has_refinement_section(args.experiment):  # [experiment.refinement]
        if args.stage is not None:
            raise ValueError("--stage: a grid-refinement study runs its runs whole (no --stage)")
        out = run_refinement(args.experiment, out=args.out, progress=not args.quiet,
                             force=args.force)
        print(f"refinement: {out / 'refinement.csv'}")
        print((out / "refinement.csv").read_text())
        return 0

    cfg = load_config(args.experiment)
    if cfg.switching.enabled:  # [experiment.switching]: bridge.pipeline.switching
        return _run_switching(args, cfg)
    if args.stage is not None and args.stage not in STAGES:
        raise ValueError(f"--stage: expected one of {', '.join(STAGES)}, got {args.stage!r}")
    if args.out:
        cfg = cfg.replace(output=args.out)
    run_dir = run_experiment(cfg, stage=args.stage, progress=not args.quiet, force=args.force,
                             upstream=True)
    _print_table1(run_dir)
    return 0


def _run_switching(args: argparse.Namespace, cfg: Any) -> int:
    """``qlk-sumo run`` of a switching experiment (:mod:`bridge.pipeline.switching`)."""
    from bridge.pipeline.switching import run_switching

    if args.stage is not None:
        raise ValueError("--stage: a switching experiment runs its own runs whole (no --stage)")
    if args.out:
        cfg = cfg.replace(output=args.out)
    out = run_switching(cfg, progress=not args.quiet, force=args.force)
    print(f"switching: {out / 'recovery.csv'}")
    print((out / "recovery.csv").read_text())
    return 0


def _print_table1(run_dir: Any) -> None:
    from pathlib import Path

    table = Path(run_dir) / "table1.csv"
    if table.exists():
        import pandas as pd

        from bridge.pipeline.report import format_table1

        print(f"\nTable I ({table}):")
        print(format_table1(pd.read_csv(table)))


def _batch(args: argparse.Namespace) -> int:
    from bridge.pipeline.config import load_config
    from bridge.pipeline.stages import run_experiment

    cfg = load_config(args.experiment)
    batch = cfg.batch
    if args.workers is not None:
        batch = batch.replace(workers=args.workers)
    if args.backend is not None:
        batch = batch.replace(backend=args.backend)
    if args.address is not None:
        batch = batch.replace(address=args.address)
    cfg = cfg.replace(batch=batch)
    if args.out:
        cfg = cfg.replace(output=args.out)
    run_experiment(cfg, stage="simulate", progress=not args.quiet, resume=args.resume,
                   upstream=True)
    return 0


def _curve(args: argparse.Namespace) -> int:
    from bridge.pipeline.config import load_config
    from bridge.pipeline.curve import information_curve
    from bridge.pipeline.ownership import own_output

    cfg = load_config(args.experiment)
    if args.out:
        cfg = cfg.replace(output=args.out)
    histories = _floats(args.history, "--history")
    with own_output(cfg.output):
        information_curve(cfg, histories=histories, progress=not args.quiet)
    return 0


def _floats(text: str, flag: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"{flag}: expected comma-separated numbers, got {text!r}") from None


def _report(args: argparse.Namespace) -> int:
    from bridge.pipeline.stages import regenerate_report

    regenerate_report(args.run_dir)
    return 0


def _demo(args: argparse.Namespace) -> int:
    from bridge.pipeline.demo import run_demo

    return run_demo(out=args.out, progress=not args.quiet)


def register(subparsers: Any) -> None:
    """Add the ``run``, ``batch``, ``curve``, ``report`` and ``demo`` sub-commands."""
    p = subparsers.add_parser("run", help="run an experiment (all stages, or one with --stage)")
    p.add_argument("experiment", help="experiment TOML file (see experiments/)")
    p.add_argument("--stage", default=None,
                   help="run up to this stage (network, recording, extract, learn, simulate, "
                        "analyse, report); up-to-date earlier stages are skipped")
    p.add_argument("--out", default=None, help="override [experiment] output")
    p.add_argument("--force", action="store_true",
                   help="rerun the stage (all stages without --stage) even if up to date")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_run)

    p = subparsers.add_parser(
        "batch", help="run the co-simulation batch (seeds x scenarios x models x demand levels)")
    p.add_argument("experiment", help="experiment TOML file")
    p.add_argument("--workers", type=int, default=None, help="parallel worker processes")
    p.add_argument("--resume", action="store_true", help="rerun only missing or failed runs")
    p.add_argument("--backend", choices=("process", "ray"), default=None,
                   help="process pool on this machine (default) or a Ray cluster")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (default: a local Ray instance)")
    p.add_argument("--out", default=None, help="override [experiment] output")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_batch)

    p = subparsers.add_parser(
        "curve", help="Table I against the history given to the replays (a finished run)",
        description="Replay the test split of a finished experiment run at several history "
        "lengths with all its models (and the true model, with known drivers), plus the "
        "sampled-level, LF-recorded and oracle variants; writes RUN/history_curve.csv and "
        "RUN/figures/history_curve.png (runs in RUN/stages/curve, kept on a rerun).")
    p.add_argument("experiment", help="experiment TOML file of the finished run")
    p.add_argument("--history", default="0,0.5,1,2", metavar="S[,S...]",
                   help="history lengths [s], multiples of 0.5 (default 0,0.5,1,2)")
    p.add_argument("--out", default=None, help="override [experiment] output")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_curve)

    p = subparsers.add_parser("report", help="regenerate the report (CSV, PNG) of a finished run")
    p.add_argument("run_dir", help="run folder (the experiment's output)")
    p.set_defaults(func=_report)

    p = subparsers.add_parser(
        "demo", help="the main job on the shipped data, small and fast (writes results/demo)")
    p.add_argument("--out", default=None, help="output folder (default results/demo)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_demo)
