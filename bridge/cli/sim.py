"""``qlk-sumo simulate`` and ``qlk-sumo analyse``: the co-simulation bridge (``bridge.sim``).

``simulate`` runs SUMO with learned drivers taking over merge pairs (replay of recorded
interactions, or live pairs in traffic) and writes ``steps.csv``, ``interactions.csv`` and
``run.json`` into the run directory. ``analyse`` compares runs with the recorded
interactions and writes per-run analyses and a Table-I CSV.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bridge.settings import add_flags
from bridge.sim.driver_settings import DriverSettings
from bridge.sim.jobs import SimulationJob

__all__ = ["FLAG_FIELDS", "register"]

CONNECTIONS = ("libsumo", "traci")
FLAG_FIELDS: tuple[str, ...] = (
    *DriverSettings.model_fields, "seed", "scenario", "merge", "duration", "warmup",
    "drivers", "run_id", "backend", "ssm",
)
"""The job's settings given as ``simulate`` flags, derived from their one definition."""


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``simulate`` and ``analyse``."""
    p = subparsers.add_parser(
        "simulate", help="run SUMO with learned drivers taking over merge pairs",
        description="Co-simulation: learned ql-k / PR2 / LF drivers take over merge pairs in "
        "SUMO traffic (replay of recorded interactions, or live pairs).",
    )  # fmt: skip
    p.add_argument("--model", required=True, type=Path, help="learned model JSON")
    p.add_argument("--interactions", type=Path, help="extraction directory (replay mode)")
    p.add_argument("--out", required=True, type=Path, help="run directory")
    add_flags(p, SimulationJob, FLAG_FIELDS)
    p.add_argument("--connection", choices=CONNECTIONS, default="libsumo",
                   help="how SUMO is driven (libsumo in this process, or traci)")
    p.add_argument("--split", choices=("train", "test", "spare", "all"), default="test",
                   help="split to replay (default test; 'all' for every one)")
    p.add_argument("--net", type=Path, help="SUMO network instead of the scenario's")
    p.add_argument("--routes", type=Path, help="SUMO routes (with --net)")
    p.add_argument("--force", action="store_true",
                   help="replace the contents of a non-empty --out that is not a simulate run "
                   "folder (without it, such a folder is refused)")
    p.add_argument("--gui", action="store_true",
                   help="watch it in sumo-gui (over traci): mergers red, target cars blue, "
                        "darker for a higher inferred level; vehicle parameters qlk.role, "
                        "qlk.level, qlk.inferred_level")  # fmt: skip
    p.set_defaults(func=_simulate)

    a = subparsers.add_parser(
        "analyse", help="likelihoods, trajectory and decision similarity of runs (Table I)",
        description="Analyse run directories against the recorded interactions: per-run "
        "analysis/*.csv and a Table-I table1.csv (one row per algorithm).",
    )  # fmt: skip
    a.add_argument("run_dirs", nargs="+", type=Path, metavar="RUN_DIR")
    a.add_argument("--recorded", type=Path, help="extraction directory (default: the run's)")
    a.add_argument("--out", type=Path, help="where table1.csv goes (default: first RUN_DIR)")
    a.set_defaults(func=_analyse)


def _simulate(args: argparse.Namespace) -> int:
    from bridge.pipeline.ownership import own_output
    from bridge.sim.engine import SumoError
    from bridge.sim.jobs import SimulationJob, run_simulation

    if not args.model.is_file():
        raise FileNotFoundError(f"--model: {args.model} does not exist")
    if args.mode == "replay" and args.interactions is None:
        raise ValueError("--interactions: required in replay mode")
    job = SimulationJob(
        model=args.model, out=args.out, interactions=args.interactions,
        connection="traci" if args.gui else args.connection, gui=args.gui,
        split=None if args.split == "all" else args.split, net=args.net, routes=args.routes,
        **{name: getattr(args, name) for name in FLAG_FIELDS},
    )  # fmt: skip
    _check_target(args.out, force=args.force)
    with own_output(args.out):
        try:
            result = run_simulation(job)  # writes its files only when the run succeeded
        except SumoError as exc:
            raise SumoError(f"{exc} (nothing new written to {args.out})") from exc
        _remove_older_files(args.out)
    n_col = sum(int(d["pair_collision"]) for d in result.interactions)
    n_over = sum(int(d["safety_overrides"]) for d in result.interactions)
    print(f"simulate: {len(result.interactions)} interactions, {result.n_steps} SUMO steps, "
          f"{n_col} pair collisions, {n_over} safety overrides -> {args.out}")  # fmt: skip
    return 0


def _is_run_folder(path: Path) -> bool:
    """Whether ``path`` holds a run written by ``simulate`` (its ``run.json``)."""
    import json

    try:
        meta = json.loads((path / "run.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and "n_sumo_steps" in meta and "files" in meta


def _visible(path: Path) -> list[str]:
    return sorted(p.name for p in path.iterdir() if not p.name.startswith("."))


def _check_target(out: Path, *, force: bool) -> None:
    """Refuse a non-empty ``--out`` that is not a run folder of ``simulate`` (unless forced)."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ValueError(f"--out: {out} is a file; expected a run folder")
    names = _visible(out)
    if names and not force and not _is_run_folder(out):
        shown = ", ".join(names[:4]) + (", ..." if len(names) > 4 else "")
        raise ValueError(f"--out: {out} is not empty and not a simulate run folder (holds "
                         f"{shown}); choose an empty folder, or --force to replace its "
                         f"contents")


def _remove_older_files(out: Path) -> None:
    """After a successful run: remove what the earlier contents left (e.g. ``analysis/``)."""
    import shutil

    from bridge.sim.engine import RUN_FILES, SSM_FILES

    for name in _visible(out):
        if name not in (*RUN_FILES, *SSM_FILES):
            p = out / name
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()


def _analyse(args: argparse.Namespace) -> int:
    import contextlib

    from bridge.pipeline.ownership import own_output
    from bridge.sim.scoring import analyse_run, table_one, write_table_one

    with contextlib.ExitStack() as owned:  # analyse writes RUN_DIR/analysis/ and table1.csv
        for d in dict.fromkeys([*args.run_dirs, args.out or args.run_dirs[0]]):
            if d == args.out or Path(d).is_dir():
                owned.enter_context(own_output(d))
        analyses = [analyse_run(d, recorded=args.recorded) for d in args.run_dirs]
        table = table_one(analyses)
        out = write_table_one(args.out or args.run_dirs[0], table)
    for r in table:
        print(f"{r['algorithm']}: {r['interactions']} interactions, Traj. Score "
              f"{r['traj_score']:.3f} m, ADE {r['ade']:.3f} m, FDE {r['fde']:.3f} m, "
              f"Deci. Score {r['deci_score']:.3f}")  # fmt: skip
    print(f"analyse: {out}")
    return 0
