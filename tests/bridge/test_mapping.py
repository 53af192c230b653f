"""The one continuous <-> grid mapping (bridge.mapping), without SUMO."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.mapping import (
    CENTRE_PULL,
    GridMap,
    centre_from_front,
    front_bumper,
    heading_from_sumo_angle,
)
from qlk.games.merge import make_merge_game, small_merge_config


@pytest.fixture(scope="module")
def gm() -> GridMap:
    return GridMap(make_merge_game(small_merge_config()).grid)


def test_cells_equal_the_grid_encoding(gm: GridMap) -> None:
    rng = np.random.default_rng(1)
    cfg = gm.config
    n = 2000
    vals = [
        rng.uniform(cfg.x1_min - 5, cfg.x1_max + 5, n), rng.uniform(-1, cfg.lane_width + 1, n),
        rng.uniform(cfg.x2_min - 5, cfg.x2_max + 5, n), rng.uniform(-1, cfg.v_max + 2, n),
        rng.uniform(-1, cfg.v_max + 2, n),
    ]  # fmt: skip
    # include exact half-cell values (rounding half to even must agree)
    vals[0][:50] = cfg.x1_min + (np.arange(50) % cfg.n_x1 + 0.5) * cfg.dx1
    ref, _ = gm.grid.encode(*vals)
    for j in range(n):
        state, cells = gm.cells(*(float(v[j]) for v in vals))
        assert state == int(ref[j])
        assert cells == tuple(int(c) for c in gm.grid.cells(int(ref[j])))
    with pytest.raises(ValueError, match="x2"):
        gm.cells(0.0, 0.0, float("nan"), 0.0, 0.0)


def test_front_bumper_inverts_the_recorders_centre() -> None:
    rng = np.random.default_rng(2)
    xf, yf = rng.uniform(-100, 100, 50), rng.uniform(-100, 100, 50)
    psi, length = rng.uniform(-math.pi, math.pi, 50), rng.uniform(3, 12, 50)
    xc, yc = centre_from_front(xf, yf, psi, length)
    assert np.allclose(np.hypot(xf - xc, yf - yc), length / 2)
    back = front_bumper(xc, yc, psi, length)
    np.testing.assert_allclose(back, (xf, yf), atol=1e-12)
    assert heading_from_sumo_angle(90.0) == pytest.approx(0.0)  # east
    assert heading_from_sumo_angle(np.array([0.0]))[0] == pytest.approx(math.pi / 2)  # north


def test_commands_follow_the_games_transitions(gm: GridMap) -> None:
    """Euler steps with the commanded speeds land in the successor's cells, from any offset."""
    rng = np.random.default_rng(3)
    cfg = gm.config
    game_terminal = make_merge_game(cfg).game.terminal
    n_a1, n_a2 = gm.grid.next_state.shape[1:]
    checked = 0
    for _ in range(3000):
        s = int(rng.integers(cfg.n_states))
        if game_terminal[s]:
            continue
        c1, _, c2, _, _ = (int(v) for v in gm.grid.cells(s))
        # a continuous state inside the cells of s (offsets up to 0.45 of a cell)
        x1 = cfg.x1_min + (c1 + rng.uniform(-0.45, 0.45)) * cfg.dx1
        x2 = cfg.x2_min + (c2 + rng.uniform(-0.45, 0.45)) * cfg.dx2
        a1, a2 = int(rng.integers(n_a1)), int(rng.integers(n_a2))
        cmd = gm.command(s, a1, a2, x1=x1, x2=x2)
        assert cmd.next_state == gm.successor(s, a1, a2)
        x1n, x2n = x1 + cmd.v1 * cfg.step, x2 + cmd.v2 * cfg.step  # SUMO's Euler update
        got, _ = gm.cells(x1n, cmd.lat1, x2n, cmd.v1, cmd.v2)
        assert gm.check_transition(cmd.next_state, got) == "", (s, a1, a2)
        # the speeds stay within the centring pull of the speed levels
        j1n, j2n = gm.grid.cells(cmd.next_state)[3:]
        assert abs(cmd.v1 - j1n * cfg.dv1) <= CENTRE_PULL * cfg.dv1 + 1e-9
        assert abs(cmd.v2 - j2n * cfg.dv2) <= CENTRE_PULL * cfg.dv2 + 1e-9
        checked += 1
    assert checked > 1000


def test_offsets_shrink_toward_the_cell_centre(gm: GridMap) -> None:
    cfg = gm.config
    x1 = cfg.x1_min + 1.4 * cfg.dx1  # 0.4 of a cell ahead of cell 1's centre
    x2 = cfg.x2_min + 1 * cfg.dx2
    s, _ = gm.cells(x1, 0.0, x2, cfg.dv1, cfg.dv2)
    stat1 = 2 * cfg.accelerations.index(0.0)
    stat2 = cfg.accelerations.index(0.0)
    for _ in range(2):  # cells 1 -> 2 -> 3 at speed level 1
        cmd = gm.command(s, stat1, stat2, x1=x1, x2=x2)
        x1, x2 = x1 + cmd.v1 * cfg.step, x2 + cmd.v2 * cfg.step
        s = cmd.next_state
    assert gm.grid.cells(s)[0] == 3
    off = gm.offsets(x1, 0.0, x2, cfg.dv1, cfg.dv2)
    assert off[0] == pytest.approx(0.0, abs=1e-9)  # 0.4 of a cell pulled in by 0.2 per step


def test_check_transition_names_the_coordinates(gm: GridMap) -> None:
    a = int(gm.grid.cell_index(3, 1, 4, 1, 1))
    b = int(gm.grid.cell_index(3, 2, 4, 1, 2))
    assert gm.check_transition(a, a) == ""
    assert gm.check_transition(a, b) == "lat1;v2"


def test_encode_track_is_cells_with_the_previous_step(gm: GridMap) -> None:
    rng = np.random.default_rng(4)
    cfg = gm.config
    n = 40
    x1 = cfg.x1_min + np.cumsum(rng.uniform(0, 2.5 * cfg.dx1, n))
    x2 = cfg.x2_min + np.cumsum(rng.uniform(0, 2.5 * cfg.dx2, n))
    lat1 = rng.uniform(-0.5, cfg.lane_width + 0.5, n)
    v1, v2 = rng.uniform(0, cfg.v_max, n), rng.uniform(0, cfg.v_max, n)
    states, cells, err = gm.encode_track(x1, lat1, x2, v1, v2)
    assert states[0] == gm.cells(x1[0], lat1[0], x2[0], v1[0], v2[0])[0]
    for t in range(1, n):
        s, c = gm.cells(x1[t], lat1[t], x2[t], v1[t], v2[t], prev=(x1[t - 1], x2[t - 1]))
        assert s == states[t] and c == tuple(int(v) for v in cells[t])
    assert err.shape == (n, 5) and np.all(err >= 0)
    with pytest.raises(ValueError, match="lat1"):
        gm.encode_track(x1, lat1[:-1], x2, v1, v2)


def test_target_offset_is_measured_from_the_target_lane_centre() -> None:
    m = GridMap(make_merge_game(small_merge_config()).grid)
    cfg = m.config
    np.testing.assert_allclose(
        m.target_offset([cfg.lane_width, cfg.lane_width - cfg.dy1, cfg.lane_width + 0.5 * cfg.dy1]),
        [0.0, -1.0, 0.5],
    )


def test_exited_is_the_games_exit_cell_where_the_other_car_is_no_obstacle() -> None:
    mg = make_merge_game(small_merge_config())
    gm = GridMap(mg.grid)
    cfg = gm.config
    flags = np.array([gm.exited(s) for s in range(mg.game.n_states)])
    c1, _, c2, _, _ = mg.grid.cells(np.arange(mg.game.n_states))
    assert np.array_equal(flags[:, 0], c1 == cfg.n_x1 - 1)
    assert np.array_equal(flags[:, 1], c2 == cfg.n_x2 - 1)
    # the game: a car in its exit cell collides with nothing, even on the other car's cell
    assert not mg.collision[flags.any(axis=1)].any()
    both = gm.grid.cell_index(cfg.n_x1 - 1, cfg.n_y1 - 1, cfg.n_x2 - 1, 0, 0)
    assert gm.exited(int(both)) == (True, True) and mg.game.terminal[int(both)]


def test_the_lateral_unit_is_the_merges_lane_spacing() -> None:
    """At a merge 2.8 m wide the game's lateral cells span 2.8 m, not the game's 4 m."""
    grid = make_merge_game(small_merge_config()).grid
    cfg, narrow, own = grid.config, GridMap(grid, 2.8), GridMap(grid)
    assert own.target_lat == cfg.lane_width and own.dy1 == cfg.dy1  # the default: the game's
    assert narrow.dy1 == pytest.approx(2.8 / (cfg.n_y1 - 1)) and narrow.target_lat == 2.8
    x1, x2, v = cfg.x1_min + 3 * cfg.dx1, cfg.x2_min + 4 * cfg.dx2, cfg.dv1
    for k in range(cfg.n_y1):  # every lateral cell's centre at this merge maps to that cell
        assert narrow.cells(x1, k * narrow.dy1, x2, v, v)[1][1] == k
    assert narrow.cells(x1, 2.8, x2, v, v)[1][1] == cfg.n_y1 - 1  # the target lane's centre
    assert own.cells(x1, 2.8, x2, v, v)[1][1] < cfg.n_y1 - 1  # in the game's metres: short of it
    assert narrow.target_offset(2.8) == 0.0 and abs(own.target_offset(2.8)) > 0.5
    state, _ = narrow.cells(x1, 2.8, x2, v, v)
    assert narrow.decode(state)[1] == pytest.approx(2.8)
    assert grid.decode(state)[1] == pytest.approx(cfg.lane_width)
    for a1 in range(len(cfg.accelerations) * 2):  # a command lands on this merge's cells
        cmd = narrow.command(state, a1, 0, x1=x1, x2=x2)
        assert 0.0 <= cmd.lat1 <= 2.8 + 1e-12
    with pytest.raises(ValueError, match="lane_spacing"):
        GridMap(grid, -1.0)
