from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bridge.data.extract import (
    extract_interactions,
    pairing_for_grid,
    snap_pair,
    split_interactions,
)
from bridge.data.pairs import (
    LANE_ENDING,
    LANE_TARGET,
    PairingConfig,
    find_merge_pairs,
    map_to_merge_frame,
)
from bridge.data.tracks import read_tracks
from qlk.demonstration import validate_demonstration
from qlk.games.merge import MergeConfig, make_merge_game
from tests.bridge.data import synthetic as syn


@pytest.fixture(scope="module")
def game():  # type: ignore[no-untyped-def]
    return make_merge_game()


def _extract(path: Path, game, **kw):  # type: ignore[no-untyped-def]
    tracks, _ = read_tracks(path)
    return extract_interactions(
        tracks,
        syn.straight_zone(),
        merge_game=game,
        rng=np.random.default_rng(0),
        n_train=kw.pop("n_train", 1),
        n_test=kw.pop("n_test", 0),
        **kw,
    )


def test_lanes_in_the_merge_frame(tmp_path: Path) -> None:
    tracks, _ = read_tracks(syn.write(tmp_path / "t.csv", syn.merge_ahead_rows()))
    m = map_to_merge_frame(tracks, syn.straight_zone())
    assert m["is_vehicle"].all()  # the pedestrian is dropped here
    car2 = m[m["track_id"] == "2"]
    assert (car2["lane"] == LANE_TARGET).all()
    np.testing.assert_allclose(car2["lat"], 4.0, atol=1e-3)
    np.testing.assert_allclose(car2["s_front"], -58.0 + 6.0 * car2["t_ms"] / 1000.0, atol=1e-3)
    car1 = m[m["track_id"] == "1"].set_index("t_ms")
    assert car1.loc[4100, "lane"] == LANE_ENDING and car1.loc[4200, "lane"] == LANE_TARGET
    # past the end of the ending lane nothing is "ending"
    car4 = m[m["track_id"] == "4"]
    assert (car4[car4["s"] > 0]["lane"] != LANE_ENDING).all()


def test_hand_made_merge_ahead_yields_exactly_that_pair(tmp_path: Path, game) -> None:  # type: ignore[no-untyped-def]
    inters, report = _extract(syn.write(tmp_path / "ahead.csv", syn.merge_ahead_rows()), game)
    assert report.mergers == 1 and report.pairs_found == 1 and len(inters) == 1
    (it,) = inters
    p = it.pair
    assert (p.merger, p.target) == ("1", "2")
    assert p.merger_decision == "merge-ahead" and p.target_decision == "yield"
    # centre crosses the lane boundary (lat 4 - 3.5/2 = 2.25 m) at t = 4.125 s -> frame 4.2 s
    assert (p.merge_ms, p.merge_step_ms, p.start_ms, p.end_ms) == (4200, 4500, 0, 6500)
    demo = it.demonstration
    assert demo.n_steps == 13 and it.split == "train"
    validate_demonstration(game.game, demo)
    assert report.exact_share == 1.0 and report.on_path_share == 1.0
    # the snapped states decode to the hand-made positions (within half a cell)
    x1, lat1, x2, v1, v2 = game.grid.decode(demo.states)
    t = np.arange(14) * 0.5
    assert np.all(np.abs(x1 - (-50.0 + 9.0 * t)) <= game.config.dx1 / 2 + 1e-9)
    assert np.all(np.abs(x2 - (-58.0 + 6.0 * t)) <= game.config.dx2 / 2 + 1e-9)
    np.testing.assert_allclose(v2, 6.0)
    assert lat1[0] == 0.0 and lat1[-1] == game.config.lane_width
    # car 2 accelerates never, car 1 merges: the inferred lateral actions move exactly 3 cells
    assert int(np.sum(demo.actions[:, 0] % 2)) == 3
    assert list(it.trajectory["lane1"][:3]) == ["ending"] * 3


def test_hand_made_merge_behind(tmp_path: Path, game) -> None:  # type: ignore[no-untyped-def]
    inters, report = _extract(syn.write(tmp_path / "behind.csv", syn.merge_behind_rows()), game)
    assert len(inters) == 1
    p = inters[0].pair
    assert (p.merger, p.target) == ("11", "12")
    assert p.merger_decision == "merge-behind" and p.target_decision == "not-yield"
    assert report.decisions == {"merge-behind": 1}


def test_partner_beyond_max_gap_is_dropped(tmp_path: Path, game) -> None:  # type: ignore[no-untyped-def]
    rows = syn.track_rows(1, syn.uniform(-50.0, 9.0), syn.lat_ramp(3.0, 5.0))
    rows += syn.track_rows(3, syn.uniform(40.0, 9.0), syn.const(4.0))
    tracks, _ = read_tracks(syn.write(tmp_path / "far.csv", rows))
    search = find_merge_pairs(map_to_merge_frame(tracks, syn.straight_zone()))
    assert search.mergers == 1 and not search.pairs
    assert search.dropped == {"nearest target-lane car beyond max_gap": 1}
    wide = find_merge_pairs(
        map_to_merge_frame(tracks, syn.straight_zone()), config=PairingConfig(max_gap=100.0)
    )
    assert len(wide.pairs) == 0  # car 3 is outside the grid (s_front > 13.5 m)
    assert wide.dropped == {"outside the grid at the merge step": 1}


def test_pedestrian_is_never_a_partner(tmp_path: Path, game) -> None:  # type: ignore[no-untyped-def]
    rows = syn.track_rows(1, syn.uniform(-50.0, 9.0), syn.lat_ramp(3.0, 5.0))
    rows += syn.track_rows(
        "P1", lambda t: -13.0 + 0.5 * t, syn.const(4.0), agent_type="pedestrian/bicycle"
    )
    tracks, report = read_tracks(syn.write(tmp_path / "ped.csv", rows))
    assert report.vulnerable_rows == 81
    search = find_merge_pairs(map_to_merge_frame(tracks, syn.straight_zone()))
    assert search.mergers == 1 and not search.pairs


def test_too_few_interactions_for_the_split(tmp_path: Path, game) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=r"30 \+ 15 interactions requested, only 1"):
        _extract(
            syn.write(tmp_path / "ahead.csv", syn.merge_ahead_rows()), game, n_train=30, n_test=15
        )


def test_split_is_seeded() -> None:
    a = split_interactions(50, rng=np.random.default_rng(3))
    b = split_interactions(50, rng=np.random.default_rng(3))
    assert (a == b).all()
    assert (a == "train").sum() == 30 and (a == "test").sum() == 15 and (a == "spare").sum() == 5
    assert not (a == split_interactions(50, rng=np.random.default_rng(4))).all()


def test_snap_pair_levels_from_displacement(game) -> None:  # type: ignore[no-untyped-def]
    grid = game.grid
    # 4.4 m/s: 2.2 m per step = 1.47 cells; the level alternates 1 and 2 and every step is
    # reproducible; the measured speed rounds to level 1 (3 m/s) or 2 (6 m/s) inconsistently
    t = np.arange(12) * 0.5
    x = -40.0 + 4.4 * t
    states, cells, err = snap_pair(
        grid, x, np.zeros_like(t), x - 10.0, np.full_like(t, 4.4), np.full_like(t, 4.4)
    )
    assert set(cells[:, 3].tolist()) == {1, 2}
    assert cells[0, 3] == round(4.4 / grid.config.dv1)  # step 0: nearest level to the speed
    for k in range(len(t) - 1):
        assert grid.infer_action(int(states[k]), int(states[k + 1])) is not None
    assert np.all(err[:, 0] <= grid.config.dx1 / 2 + 1e-9)
    # naive per-sample snapping of the measured speed is not reproducible here
    naive, _ = grid.encode(
        x, np.zeros_like(t), x - 10.0, np.full_like(t, 4.4), np.full_like(t, 4.4)
    )
    misses = sum(
        grid.infer_action(int(naive[k]), int(naive[k + 1])) is None for k in range(len(t) - 1)
    )
    assert misses > 0


def test_snap_pair_bad_input(game) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="lat1: expected a 1-D array"):
        snap_pair(game.grid, np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="v2: non-finite"):
        snap_pair(
            game.grid, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.array([0, np.nan])
        )


def test_pairing_config_validation() -> None:
    with pytest.raises(ValueError, match="max_gap"):
        PairingConfig(max_gap=0.0)
    with pytest.raises(ValueError, match="post_steps"):
        PairingConfig(post_steps=-1)
    with pytest.raises(ValueError, match="x_min"):
        PairingConfig(x_min=5.0, x_max=1.0)
    cfg = pairing_for_grid(MergeConfig(), window=5.0)
    assert (cfg.x_min, cfg.x_max, cfg.window) == (-60.0, 13.5, 5.0)


def test_case_layout_pairs_stay_within_their_case(tmp_path: Path, game) -> None:  # type: ignore[no-untyped-def]
    from bridge.data.tracks import CASE_COLUMNS

    ahead = [f"1.0,{r}" for r in syn.merge_ahead_rows()]
    # case 2 reuses track ids 1 and 2 for a merge-behind at the same times
    behind = [
        f"2.0,{r}".replace("2.0,11,", "2.0,1,", 1).replace("2.0,12,", "2.0,2,", 1)
        for r in syn.merge_behind_rows()
    ]
    path = tmp_path / "train.csv"
    path.write_text("\n".join([",".join(CASE_COLUMNS), *ahead, *behind]) + "\n")
    inters, report = _extract(path, game, n_train=2)
    assert [(i.pair.case_id, i.pair.merger, i.pair.target) for i in inters] == [
        (1, "1", "2"),
        (2, "1", "2"),
    ]
    assert [i.pair.merger_decision for i in inters] == ["merge-ahead", "merge-behind"]


def test_grid_fit_reports_what_the_grid_cannot_hold() -> None:
    """Shares of samples near a grid value, car 2's lane centre included, and the warnings."""
    from types import SimpleNamespace

    import pandas as pd

    from bridge.data.extract import grid_fit, grid_fit_warnings
    from qlk.games.merge import make_merge_game, small_merge_config

    grid = make_merge_game(small_merge_config()).grid
    cfg = grid.config  # dx 1.5 m, dy 4/3 m, dv 3 m/s, target lane centre at lat 4
    tr = pd.DataFrame({
        "s1": [-12.0, -10.5, -9.0 + 0.5, -7.5],      # 1 of 4 off by a third of a cell
        "lat1": [0.0, 0.0, cfg.dy1, cfg.dy1],        # all on a lateral cell
        "s2": [-12.0, -12.0, -12.0, -12.0],
        "v1": [1.0, 1.4, 1.6, 0.5],                  # all far below the first level (3 m/s)
        "v2": [0.0, 0.0, 0.0, 0.0],
        "lat2": [4.0, 4.1, 3.2, 4.0],                # 3.2: 0.6 cells off the lane centre
    })  # fmt: skip
    fit = grid_fit([SimpleNamespace(trajectory=tr)], grid)  # type: ignore[list-item]
    assert fit["near_x1"] == 0.75 and fit["near_lat1"] == 1.0 and fit["near_x2"] == 1.0
    assert fit["near_v1"] == 0.25 and fit["near_v2"] == 1.0
    assert fit["near_lat2"] == 0.75
    assert fit["median_speed_steps"] < 1.0
    warnings = " ".join(grid_fit_warnings(fit, cfg))
    assert "median speed" in warnings and "v1 samples" in warnings
    assert "v2 samples" not in warnings


def test_the_partner_is_the_nearest_car_within_max_gap_the_first_of_equals() -> None:
    from bridge.data.pairs import nearest_partner
    from bridge.sim.engine._merge_pairs import _paired

    cars = [("a", 10.0), ("b", -4.0), ("c", 4.0)]
    assert nearest_partner(0.0, cars, max_gap=5.0) == ("b", 4.0)
    assert nearest_partner(0.0, cars, max_gap=3.9) is None
    assert nearest_partner(0.0, [], max_gap=5.0) is None
    # live traffic: mergers in turn, each with the nearest target left over
    assert _paired([("m1", 0.0), ("m2", 1.0)], cars, 5.0) == [("m1", "b"), ("m2", "c")]
