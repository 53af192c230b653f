"""``qlk-sumo model new`` and ``qlk-sumo recovery``: ground-truth models and their recovery.

``model new`` writes a ground-truth merge model (weights and levels given, no training),
labelled ``true``: ``simulate`` and ``record --drivers`` drive it as ql-k drivers, and
``analyse`` labels its runs ``true``. ``recovery`` measures how well a learned model
recovers the weights and levels of the known drivers of a recording
(:func:`bridge.recovery.recovery`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from bridge.cli.common import owns

__all__ = ["register"]


def _weights(text: str) -> tuple[tuple[float, ...], ...]:
    try:
        out = tuple(tuple(float(x) for x in part.split(",")) for part in text.split(";"))
    except ValueError:
        msg = f"--weights: expected 'w1,w2,w3;w1,w2,w3' (numbers), got {text!r}"
        raise ValueError(msg) from None
    if len(out) != 2:
        raise ValueError(f"--weights: expected the merger's and the target's weights separated "
                         f"by ';', got {len(out)} group(s)")  # fmt: skip
    return out


def _new(args: argparse.Namespace) -> int:
    from qlk.fit import game_config
    from qlk.games import make_merge_game
    from qlk.games.merge import MergeConfig
    from qlk.model import LearnedModel, save_model
    from qlk.smoothmax import SmoothMax

    fields: dict[str, Any] = {}
    if args.merge_config is not None:
        try:
            data = json.loads(Path(args.merge_config).read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"--merge-config: no such file {args.merge_config}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            msg = f"--merge-config: {args.merge_config} is not valid JSON ({exc})"
            raise ValueError(msg) from None
        if not isinstance(data, dict):
            raise ValueError(f"--merge-config: {args.merge_config}: expected a JSON object")
        fields = dict(data.get("merge_config") or data.get("game_config") or data)
        if "accelerations" in fields:
            fields["accelerations"] = tuple(fields["accelerations"])
    try:
        merge = make_merge_game(MergeConfig(**fields))
    except TypeError as exc:
        raise ValueError(f"--merge-config: {exc}") from None
    weights = _weights(args.weights)
    names = merge.game.feature_names
    for i, w in enumerate(weights):
        if len(w) != len(names[i]):
            raise ValueError(f"--weights: car {i + 1} needs {len(names[i])} weights "
                             f"({', '.join(names[i])}), got {len(w)}")  # fmt: skip
    from bridge.cli.learn import _levels

    try:
        levels = _levels(args.levels)
    except argparse.ArgumentTypeError as exc:
        raise ValueError(f"--levels: {exc}") from None
    model = LearnedModel(
        algorithm="true", game_name=merge.game.name, game_config=game_config(merge),
        weights=weights, rationality=(args.rationality, args.rationality), levels=levels,
        smooth=SmoothMax(), agent_names=merge.game.agent_names, feature_names=names,
        extra={"ground_truth": True, "command": "qlk-sumo model new"},
    )  # fmt: skip
    path = save_model(args.out, model)
    print(f"model new: ground-truth model (weights {args.weights}, levels "
          f"{','.join(map(str, levels))}, grid {merge.config.shape}) -> {path}")  # fmt: skip
    return 0


def _recovery(args: argparse.Namespace) -> int:
    from bridge.recovery import recovery, write_recovery

    for flag, p in (("--model", args.model), ("--truth", args.truth)):
        for one in p:
            if not Path(one).is_file():
                raise FileNotFoundError(f"{flag}: {one} does not exist")
    truth = args.truth[0]
    rows = [
        recovery(m, truth, args.demonstrations, split=None if args.split == "all" else args.split,
                 controlled_pairs=args.controlled_pairs, backend=args.backend)
        for m in args.model
    ]  # fmt: skip
    path = write_recovery(args.out, rows)
    for r in rows:
        print(f"{r['algorithm']}: PCC {r['pcc']:.3f}, SCC {r['scc']:.3f}, level accuracy "
              f"{r['level_accuracy']:.3f} ({r['n_labelled']} of {r['n_demonstrations']} "
              f"demonstrations with known levels), log-likelihood gap "
              f"{100 * r['loglik_gap']:+.2f}%")  # fmt: skip
    print(f"recovery: {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``model new`` and ``recovery``."""
    m = subparsers.add_parser("model", help="ground-truth models (weights and levels given)")
    sub = m.add_subparsers(dest="model_command", metavar="MODEL_COMMAND", required=True)
    n = sub.add_parser(
        "new", help="write a ground-truth merge model labelled 'true'",
        description="A merge model with given weights and levels (no training), labelled "
        "'true'; simulate and record --drivers drive it as ql-k, analyse labels its runs true.",
    )  # fmt: skip
    n.add_argument("--weights", required=True, metavar="W",
                   help="merger's then target's weights (progress,comfort,safety), e.g. "
                        "'1,-0.5,2;1,-0.5,2'")  # fmt: skip
    n.add_argument("--levels", default="0,1,2", help="level set K (default 0,1,2)")
    n.add_argument("--rationality", type=float, default=1.0, help="lambda (default 1)")
    n.add_argument("--merge-config", metavar="JSON", default=None,
                   help="MergeConfig fields (JSON object, extract.json or a model JSON); "
                        "default: the paper's grid")  # fmt: skip
    n.add_argument("--out", required=True, metavar="MODEL.json")
    n.set_defaults(func=owns("out", file=True)(_new))

    r = subparsers.add_parser(
        "recovery", help="weight and level recovery against the known drivers of a recording",
        description="PCC/SCC of learned vs true weights and MAP level accuracy on "
        "demonstrations recorded with known drivers (record --drivers, then extract).",
    )  # fmt: skip
    r.add_argument("--model", required=True, nargs="+", metavar="M.json", help="learned model(s)")
    r.add_argument("--truth", required=True, nargs=1, metavar="T.json",
                   help="the ground-truth model that drove the recording")
    r.add_argument("--demonstrations", required=True, metavar="DIR", help="extraction directory")
    r.add_argument("--controlled-pairs", default=None, metavar="CSV",
                   help="the recording's controlled_pairs.csv (default: beside its tracks)")
    r.add_argument("--split", choices=("train", "test", "spare", "all"), default="all")
    r.add_argument("--backend", choices=("reference", "fast"), default="fast")
    r.add_argument("--out", required=True, metavar="CSV")
    r.set_defaults(func=owns("out", file=True)(_recovery))
