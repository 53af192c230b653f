"""``qlk-sumo learn`` and ``qlk-sumo synth``: reward learning and the synthetic experiment.

``learn`` fits one of the three algorithms (``qlk``, ``pr2``, ``lf``; :func:`qlk.fit.fit`)
to demonstrations on disk (an extraction directory of ``bridge.data.demos``:
``interactions.csv``, ``trajectories.csv``, ``extract.json``; or the ``demos/`` directory
written by ``qlk-sumo synth``) and saves the learned model as JSON.

``synth`` runs the synthetic-agent experiment (:mod:`qlk.synth`) and writes its report
(:mod:`qlk.synth_report`: ``history.csv``, ``recovery.csv``, ``summary.csv``,
``confusion.csv``, figures, ``demos/``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["register"]


def _levels(text: str) -> tuple[int, ...]:
    try:
        levels = tuple(int(x) for x in text.replace(" ", "").split(",") if x)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated ints, got {text!r}") from None
    if not levels:
        raise argparse.ArgumentTypeError("expected at least one level")
    return levels


def _load_game_and_demos(directory: Path, game_name: str, split: str | None) -> tuple[Any, list]:
    """The game wrapper (from ``extract.json``) and the demonstrations of ``directory``."""
    from bridge.data.demos import load_demonstrations, load_merge_config, read_extract_json
    from qlk.games import make_game, make_merge_game

    meta_path = directory / "extract.json"
    meta = read_extract_json(directory, what="--demonstrations")
    stored = meta.get("game", "merge") if isinstance(meta, dict) else "merge"
    if stored != game_name:
        raise ValueError(f"--game: {game_name!r}, but {meta_path} holds {stored!r} demonstrations")
    wrapper: Any
    if game_name == "merge":
        wrapper = make_merge_game(load_merge_config(directory))
    else:
        cfg = meta.get("game_config")
        if not isinstance(cfg, dict):
            raise ValueError(f"{meta_path}: game_config: expected an object")
        wrapper = make_game(game_name, **cfg)
    demos = load_demonstrations(directory, split=split, game=wrapper.game)
    if not demos:
        raise ValueError(f"--demonstrations: no {split or 'any'} interactions in {directory}")
    return wrapper, demos


def _with_merge_config(wrapper: Any, path: str | None, directory: Path) -> Any:
    """The merge game with ``--merge-config`` fields applied (the grid must stay the demos')."""
    import dataclasses

    from bridge.cli.data_options import merge_config_fields
    from bridge.data.demos import merge_config_from
    from bridge.data.gridcheck import check_same_grid
    from qlk.games import make_merge_game

    if path is None:
        return wrapper
    fields = merge_config_fields(path)
    known = {f.name for f in dataclasses.fields(wrapper.config)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ValueError(f"--merge-config: {path}: unknown field(s) {', '.join(unknown)}")
    cfg = merge_config_from(fields, f"--merge-config: {path}", wrapper.config)
    check_same_grid(wrapper.config, cfg, expected_what=f"the demonstrations' grid "
                    f"({directory / 'extract.json'}); extract them again on that grid",
                    got_what=f"--merge-config {path}")  # fmt: skip
    return make_merge_game(cfg)


def _learn(args: argparse.Namespace) -> int:
    from bridge.pipeline.interrupts import interrupt_at_safe_points
    from bridge.pipeline.ownership import own_output

    if args.seed < 0:
        raise ValueError(f"--seed: expected >= 0, got {args.seed}")
    if args.restarts < 1:
        raise ValueError(f"--restarts: expected >= 1, got {args.restarts}")
    if args.merge_config is not None and args.game != "merge":
        raise ValueError("--merge-config: only for --game merge")
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"--out: {out} is a folder; expected the model file (MODEL.json)")
    # hold the output (and so check that it can be written) before the fit, not after it
    with own_output(out, file=True), interrupt_at_safe_points() as poll:
        return _learn_owned(args, out, poll)


def _learn_owned(args: argparse.Namespace, out: Path, poll: Callable[[], None]) -> int:
    import numpy as np

    from qlk.fit import fit
    from qlk.hierarchy import QLKSettings

    split = None if args.split == "all" else args.split
    directory = Path(args.demonstrations)
    wrapper, demos = _load_game_and_demos(directory, args.game, split)
    if args.game == "merge":
        wrapper = _with_merge_config(wrapper, args.merge_config, directory)
    settings = QLKSettings(levels=args.levels, rationality=args.rationality,
                           backend=args.backend, tol=args.tol)  # fmt: skip
    models = []
    for r in range(args.restarts):  # restart r of N > 1 starts from default_rng([seed, r])
        rng = np.random.default_rng(args.seed if args.restarts == 1 else [args.seed, r])
        models.append(fit(
            args.algorithm, wrapper, demos, rng=rng, settings=settings,
            max_iter=60 if args.iterations is None else args.iterations, method=args.method,
            learning_rate=args.learning_rate,
            l2=args.l2, progress=not args.quiet,
            extra={"seed": args.seed, "demonstrations": str(args.demonstrations),
                   "split": args.split, "n_demonstrations": len(demos),
                   **({"restart": r} if args.restarts > 1 else {})},
            callback=lambda _rec: poll(),  # Ctrl-C between two evaluations
        ))  # fmt: skip
        if args.restarts > 1:
            ll = models[-1].history["marginal_loglik"][-1]
            print(f"  restart {r + 1}/{args.restarts}: log-likelihood {ll:.4f}")
    finals = [m.history["marginal_loglik"][-1] for m in models]
    model = models[int(np.argmax(finals))]  # ties: the first
    path = _save_or_rescue(out, model)
    final = model.history["marginal_loglik"][-1]
    n = sum(d.n_steps for d in demos)
    if args.restarts > 1:
        print(f"best of {args.restarts} restarts: restart {int(np.argmax(finals)) + 1}")
    print(f"learned {model.algorithm} from {len(demos)} demonstrations ({n} steps): "
          f"log-likelihood {final:.4f} ({final / max(n, 1):.4f} per step), "
          f"{len(model.history['objective']) - 1} iterations, {model.extra.get('reason')}")
    for name, feats, w in zip(model.agent_names, model.feature_names, model.weights):
        print(f"  {name}: " + ", ".join(f"{f}={x:+.4f}" for f, x in zip(feats, w)))
    print(f"wrote {path}")
    return 0


def _save_or_rescue(out: Path, model: Any) -> Path:
    """Save the model; if that fails (e.g. the disk filled up), keep the fit in a temp folder.

    Raises:
        CommandError: exit code 74, naming the output and where the fitted model went.
    """
    import tempfile

    from bridge.cli.errors import CommandError, ExitCode
    from qlk.model import save_model

    try:
        return save_model(out, model)
    except OSError as exc:
        why = exc.strerror or str(exc)
        try:
            rescue = save_model(Path(tempfile.mkdtemp(prefix="qlk-sumo-learn-")) / out.name,
                                model)
            kept = f"the fitted model is saved in {rescue}"
        except OSError:
            kept = "the fitted model could not be saved anywhere"
        raise CommandError(f"{out}: cannot write ({why}); {kept}", ExitCode.IO) from exc


def _synth(args: argparse.Namespace) -> int:
    from qlk.synth import SynthConfig, run_synth, summary
    from qlk.synth_report import write_report

    if args.seed < 0:
        raise ValueError(f"--seed: expected >= 0, got {args.seed}")
    game_cfg: dict[str, Any] = {}
    if args.game_config:
        try:
            game_cfg = json.loads(args.game_config)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--game-config: not valid JSON ({exc})") from None
        if not isinstance(game_cfg, dict):
            raise ValueError("--game-config: expected a JSON object")
    cfg = SynthConfig(
        game=args.game, game_config=game_cfg, n_interactions=args.interactions,
        n_trials=args.trials,
        max_iter=-1 if args.iterations is None else args.iterations, levels=args.levels,
        seed=args.seed, backend=args.backend,
        algorithms=tuple(args.algorithms), method=args.method, restarts=args.restarts,
        screen_iter=args.screen_iterations,
    )  # fmt: skip
    from bridge.pipeline.ownership import own_output

    with own_output(args.out):
        result = run_synth(cfg, progress=not args.quiet)
        paths = write_report(result, args.out)
    print(f"synth {cfg.game}: {len(result.demos)} interactions, "
          f"{sum(d.n_steps for d in result.demos)} steps, ground-truth log-likelihood "
          f"{result.gt_loglik:.4f}, level accuracy at the true weights "
          f"{result.gt_level_accuracy:.3f}")  # fmt: skip
    for row in summary(result):
        acc = row["level_accuracy"]
        acc_s = "" if acc != acc else f", level accuracy {acc:.3f}"
        print(f"  {row['algorithm']:>4}: PCC {row['pcc']:.3f}, SCC {row['scc']:.3f}, "
              f"log-likelihood {row['final_loglik']:.4f} (gap {100 * row['loglik_gap']:+.2f}%)"
              f"{acc_s}")  # fmt: skip
    for p in paths:
        print(f"wrote {p}", file=sys.stderr if args.quiet else sys.stdout)
    return 0


def register(subparsers: Any) -> None:
    """Add the ``learn`` and ``synth`` sub-commands."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--levels", type=_levels, default=(0, 1, 2),
                        help="level set K, comma-separated (default 0,1,2)")  # fmt: skip
    common.add_argument("--iterations", type=int, default=None,
                        help="max optimiser iterations (learn: 60; synth: the game's default)")
    common.add_argument("--method", choices=("lbfgs", "gd"), default="lbfgs",
                        help="optimiser (default lbfgs)")  # fmt: skip
    common.add_argument("--backend", choices=("reference", "fast"), default="fast",
                        help="Bellman backend (default fast)")  # fmt: skip
    common.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    common.add_argument("--quiet", action="store_true", help="no progress bar")

    p = subparsers.add_parser(
        "learn", parents=[common], help="learn reward weights from demonstrations",
        description="Learn reward weights (qlk, pr2 or lf) from demonstrations on disk.",
    )  # fmt: skip
    p.add_argument("--game", choices=("merge", "pacman"), default="merge")
    p.add_argument("--demonstrations", required=True, metavar="DIR",
                   help="extraction directory (interactions.csv, trajectories.csv, "
                        "extract.json)")  # fmt: skip
    p.add_argument("--algorithm", choices=("qlk", "pr2", "lf"), default="qlk")
    p.add_argument("--out", required=True, metavar="MODEL.json")
    p.add_argument("--split", choices=("train", "test", "spare", "all"), default="train")
    p.add_argument("--rationality", type=float, default=1.0, help="lambda (default 1)")
    p.add_argument("--tol", type=float, default=1e-8, help="value-iteration tolerance")
    p.add_argument("--learning-rate", type=float, default=0.5, help="gd step (default 0.5)")
    p.add_argument("--l2", type=float, default=0.0, help="L2 penalty (default 0)")
    p.add_argument("--restarts", type=int, default=1,
                   help="random starts; the one with the highest final log-likelihood is "
                        "saved (default 1; restart r of N > 1 draws from seed [SEED, r])")
    p.add_argument("--merge-config", metavar="JSON", default=None,
                   help="MergeConfig fields (a JSON object or an extract.json) overriding the "
                        "reward-side fields (gamma, d_safe, a_max, car sizes); grid fields "
                        "must equal the demonstrations' grid")  # fmt: skip
    p.set_defaults(func=_learn)

    s = subparsers.add_parser(
        "synth", parents=[common], help="synthetic-agent experiment (paper Sec. V)",
        description="Ground-truth ql-k agents, learning with qlk, pr2 and lf, report.",
    )  # fmt: skip
    s.add_argument("--game", choices=("pacman", "merge"), default="pacman")
    s.add_argument("--out", required=True, metavar="DIR")
    s.add_argument("--interactions", type=int, default=30, help="interactions (default 30)")
    s.add_argument("--trials", type=int, default=3, help="learning trials (default 3)")
    s.add_argument("--restarts", type=int, default=0,
                   help="random starts per trial, screened by the learner's objective "
                        "(default: 3 Pac-Man, 5 merge)")
    s.add_argument("--screen-iterations", type=int, default=-1,
                   help="iterations of each screening run (default: 8 Pac-Man, 20 merge)")
    s.add_argument("--game-config", metavar="JSON", default="",
                   help="make_game keywords as a JSON object (default: the synth default grid)")
    s.add_argument("--algorithms", nargs="+", choices=("qlk", "pr2", "lf"),
                   default=["qlk", "pr2", "lf"])  # fmt: skip
    s.set_defaults(func=_synth)
