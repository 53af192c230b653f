"""``qlk-sumo extract``: merge-pair demonstrations from INTERACTION-layout track files.

Track files (a recording or the INTERACTION dataset's own) become merge-game
demonstrations (``bridge.data.extract``, ``bridge.data.demos``); with ``--pairs
controlled`` the pairs a ``record --drivers`` run drove, checked against the controllers'
own log (``bridge.data.controlled``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from bridge.cli.data_options import EXTRACT_OPTIONS, command_line, read_merge_config

__all__ = ["run_extract"]


def _check_drivers_grid(tracks: str, cfg: object) -> None:
    """Refuse a grid other than that of the ``--drivers`` model a recording was made with."""
    from bridge.data.gridcheck import check_same_grid

    where = Path(tracks)
    meta = (where if where.is_dir() else where.parent) / "recording.json"
    if not meta.is_file():
        return
    try:
        drivers = json.loads(meta.read_text()).get("drivers") or {}
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
        return
    grid = drivers.get("merge_config") if isinstance(drivers, dict) else None
    if isinstance(grid, dict):
        check_same_grid(grid, cfg, expected_what=f"the grid of the drivers that made {meta} "
                        "(give it as --merge-config)", got_what="--merge-config")  # fmt: skip


def run_extract(args: argparse.Namespace) -> int:
    """``qlk-sumo extract``: merge-pair demonstrations from track files (exit code 0)."""
    import numpy as np

    from bridge.data.demos import write_extraction
    from bridge.data.extract import extract_interactions, pairing_for_grid, parse_split_size
    from bridge.data.tracks import read_tracks
    from qlk.games.merge import MergeConfig, make_merge_game
    from sumo_scenarios.merge_zone import merge_zone

    cfg = read_merge_config(args.merge_config)
    assert isinstance(cfg, MergeConfig)
    _check_drivers_grid(args.tracks, cfg)
    tracks, track_report = read_tracks(args.tracks, max_speed=args.max_speed)
    print(track_report.summary())
    if track_report.rows_used == 0:
        raise ValueError(f"--tracks: no usable track rows in {args.tracks}")
    zone = merge_zone(args.net, merge_id=args.merge, ending_lane=args.ending_lane)
    pairing = pairing_for_grid(
        cfg,
        max_gap=args.max_gap,
        contact_gap=args.contact_gap,
        window=args.window,
        post_steps=args.post_steps,
        min_steps_before=args.min_steps_before,
    )
    mg = make_merge_game(cfg)
    search = None
    controlled = None
    if args.pairs == "controlled":
        from bridge.data.controlled import controlled_pair_search, read_controlled

        controlled = read_controlled(sorted(set(tracks["source"].astype(str))))

        def search(mapped: Any) -> Any:
            assert controlled is not None
            return controlled_pair_search(mapped, controlled[0])

    interactions, report = extract_interactions(
        tracks,
        zone,
        merge_game=mg,
        pairing=pairing,
        n_train=parse_split_size(args.n_train, "--n-train"),
        n_test=parse_split_size(args.n_test, "--n-test"),
        rng=np.random.default_rng(args.seed),
        pair_search=search,
    )
    provenance = {
        "command": command_line("extract", args, EXTRACT_OPTIONS),
        "tracks": list(track_report.files_used),
        "skipped": [s.path for s in track_report.files_skipped],
        "rows_used": track_report.rows_used,
        "net": str(args.net),
        "ending_lane": zone.ending_lanes[-1],
        "merge": zone.merge_id,
        "merge_kind": zone.kind,
        "seed": args.seed,
    }
    paths: tuple[Path, ...] = write_extraction(
        interactions, report, args.out, grid=mg.grid, pairing=pairing, provenance=provenance,
        lane_spacing=zone.lane_offset,
    )
    print(report.summary())
    if controlled is not None:
        from bridge.data.controlled import write_fidelity

        fig, more = write_fidelity(Path(args.out), interactions, controlled, mg.grid)
        paths += more
        print(fig.summary())
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
