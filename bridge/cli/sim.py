"""``qlk-sumo simulate`` and ``qlk-sumo analyse``: the co-simulation bridge (``bridge.sim``).

``simulate`` runs SUMO with learned drivers taking over merge pairs (replay of recorded
interactions, or live pairs in traffic) and writes ``steps.csv``, ``interactions.csv`` and
``run.json`` into the run directory. ``analyse`` compares runs with the recorded
interactions and writes per-run analyses and a Table-I CSV.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register"]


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
    p.add_argument("--mode", choices=("replay", "live"), default="replay")
    p.add_argument("--seed", type=int, default=0, help="seed of SUMO and of the drivers")
    p.add_argument("--connection", choices=("libsumo", "traci"), default="libsumo")
    p.add_argument("--action", choices=("sample", "argmax"), default="sample")
    p.add_argument(
        "--levels",
        choices=("auto", "history", "prior", "online", "fixed", "common", "belief"),
        default="auto",
        help="auto (default): history in replay, online in live mode; history: each pair's "
        "levels are the MAP (or a draw, --history-levels sample) of the level posterior of its "
        "recorded history (--history), with the model's population of level pairs as prior, "
        "held fixed; prior: each pair's two levels are drawn at take-over from the model's "
        "population of level pairs (its training posteriors) and kept; online (default, as "
        "the pipeline): each car acts one level above the other's current MAP level, inferred "
        "from its actions so far (paper eq. 5); two such cars escalate to level 2 each; "
        "fixed: each pair's levels are the MAP of its own recorded test trajectory, which "
        "uses the answer the run is scored against (live mode: the most frequent training "
        "MAP level); common: every pair at each car's most frequent level of the model's "
        "population (training MAP levels; a true model's known level pairs), as PR2 drives "
        "every pair at level 1; belief: each car weighs its actions by their values against "
        "every level the other may be, with the posterior of its actions so far, and answers "
        "that (the quantal best response to the posterior)",
    )
    p.add_argument("--history", type=float, default=1.0, metavar="SECONDS",
                   help="replay: the first SECONDS of each interaction are given to the models "
                   "and not scored; the pair is inserted at its recorded state at their end "
                   "(a multiple of 0.5; default 1.0, 0 = from the start)")
    p.add_argument("--history-levels", choices=("map", "sample"), default="map",
                   help="--levels history: drive at the MAP level pair of the history's "
                   "posterior (default) or at one drawn from it")
    p.add_argument("--lf-follower", choices=("policy", "recorded"), default="policy",
                   help="LF models: the follower answers the leader's policy (default) or the "
                   "other car's recorded trajectory (the paper's variant; it reads the future "
                   "the replay is scored on)")
    p.add_argument("--level-switch", type=float, default=0.0, metavar="P",
                   help="online and belief levels: the probability that the other car's level "
                   "changes between steps, in each car's belief (0, default: the paper's fixed "
                   "level)")
    p.add_argument("--split", choices=("train", "test", "spare", "all"), default="test",
                   help="split to replay (default test; 'all' for every one)")
    p.add_argument("--scenario", default="dr_chn_merging_zs")
    p.add_argument("--net", type=Path, help="SUMO network instead of the scenario's")
    p.add_argument("--routes", type=Path, help="SUMO routes (with --net)")
    p.add_argument("--merge", default=None, metavar="ID[,ID...]",
                   help="merge whose pairs are driven (qlk-sumo net merges; default: the "
                   "network's default merge); live mode: several, comma-separated, at once")
    p.add_argument("--duration", type=float, default=600.0, help="live mode: time [s]")
    p.add_argument("--warmup", type=float, default=60.0, help="replay: time before pair 1 [s]")
    p.add_argument("--replay-clearance", type=float, default=1.0, metavar="SECONDS",
                   help="replay: time headway cleared of background cars around an inserted "
                   "pair (0 keeps them all; default 1.0)")
    p.add_argument("--safety", choices=("on", "off"), default="on",
                   help="safety layer around the learned pair: bound its commands by the other "
                   "traffic (on, default) or apply the model's commands unchanged (off)")
    p.add_argument("--drivers", choices=("model", "sumo"), default="model",
                   help="live mode: 'sumo' detects the pairs on the model's grid and leaves "
                   "them to SUMO's own drivers (the baseline)")
    p.add_argument("--run-id", default="run")
    p.add_argument("--force", action="store_true",
                   help="replace the contents of a non-empty --out that is not a simulate run "
                   "folder (without it, such a folder is refused)")
    p.add_argument("--backend", choices=("reference", "fast"), default="fast",
                   help="Bellman backend for solving the model (default fast)")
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
    from bridge.sim.connection import SumoError
    from bridge.sim.jobs import SimulationJob, run_simulation

    if not args.model.is_file():
        raise FileNotFoundError(f"--model: {args.model} does not exist")
    if args.mode == "replay" and args.interactions is None:
        raise ValueError("--interactions: required in replay mode")
    job = SimulationJob(
        model=args.model, out=args.out, interactions=args.interactions, mode=args.mode,
        seed=args.seed, connection="traci" if args.gui else args.connection,
        action=args.action, levels=args.levels, level_switch=args.level_switch, gui=args.gui,
        history=args.history, history_levels=args.history_levels,
        lf_follower=args.lf_follower,
        split=None if args.split == "all" else args.split, scenario=args.scenario,
        net=args.net, routes=args.routes, duration=args.duration, warmup=args.warmup,
        run_id=args.run_id, backend=args.backend, replay_clearance=args.replay_clearance,
        safety=args.safety == "on", drivers=args.drivers,
        merge=args.merge,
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

    from bridge.sim.logs import RUN_FILES

    for name in _visible(out):
        if name not in RUN_FILES:
            p = out / name
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()


def _analyse(args: argparse.Namespace) -> int:
    import contextlib

    from bridge.pipeline.ownership import own_output
    from bridge.sim.analysis import analyse_run, table_one, write_table_one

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
