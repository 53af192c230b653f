import numpy as np
import pytest

from qlk.games import GAMES, make_game
from qlk.games.pacman import DEFAULT_LAYOUT, make_pacman_game, parse_layout

TINY = """\
#####
#P.G#
# # #
#. .#
#####
"""


@pytest.fixture(scope="module")
def default():
    return make_pacman_game()


def test_default_layout(default):
    lay = default.layout
    assert len(lay.free_cells) == 21
    assert len(lay.dots) == 4
    g = default.game
    assert g.n_states == 21 * 21 * 16
    assert g.n_actions == (5, 5)
    assert g.stationary_actions == (4, 4)
    assert g.feature_names == (
        ("safety", "proximity", "winning"),
        ("closeness", "proximity", "dots_left"),
    )
    assert not g.terminal[default.initial_state]
    p, gh, mask = default.decode(default.initial_state)
    assert p == (3, 1) and gh == (3, 5) and mask == 15


def test_moves_walls_and_eating():
    pg = make_pacman_game(TINY)
    g = pg.game
    s = pg.state_index((1, 1), (1, 3), 0b111)
    # dots row-major: (1,2)=bit0, (3,1)=bit1, (3,3)=bit2
    up, down, left, right, stay = range(5)
    s2 = int(g.next_state[s, right, stay])
    assert pg.decode(s2) == ((1, 2), (1, 3), 0b110)
    # into a wall is a stay
    assert pg.decode(int(g.next_state[s, up, stay])) == ((1, 1), (1, 3), 0b111)
    assert pg.decode(int(g.next_state[s, left, up])) == ((1, 1), (1, 3), 0b111)
    # ghost moves down into (2,3)
    assert pg.decode(int(g.next_state[s, stay, down])) == ((1, 1), (2, 3), 0b111)
    # swapping cells: caught
    s = pg.state_index((1, 1), (1, 2), 0b110)
    s2 = int(g.next_state[s, right, left])
    assert pg.decode(s2)[0] == pg.decode(s2)[1] == (1, 2)
    assert g.terminal[s2]


def test_terminal_and_absorbing():
    pg = make_pacman_game(TINY)
    g = pg.game
    assert g.terminal[pg.state_index((1, 1), (1, 1), 0b111)]
    assert g.terminal[pg.state_index((1, 1), (3, 3), 0)]
    assert not g.terminal[pg.state_index((1, 1), (3, 3), 1)]
    t = np.flatnonzero(g.terminal)
    assert np.all(g.next_state[t] == t[:, None, None])
    # eating the last dot ends the game
    s = pg.state_index((1, 1), (3, 3), 0b001)
    assert g.terminal[int(g.next_state[s, 3, 4])]


def test_features_values():
    pg = make_pacman_game(TINY)
    phi_p, phi_g = pg.game.features
    assert np.all(phi_p > 0) and np.all(phi_p <= 1)
    assert np.all(phi_g >= 0) and np.all(phi_g <= 1)
    s = pg.state_index((1, 1), (3, 3), 0b110)  # dots (3,1) and (3,3) left
    d_max = 4.0  # (1,1)-(3,3)
    d = 4.0
    assert phi_p[s] == pytest.approx([np.exp(d - d_max), 1 / (1 + 2), 1 / (1 + 2)])
    assert phi_g[s] == pytest.approx([1 / (1 + d), 1 / 3, 2 / 3])
    # maze distance, not L1: from (1,3) to dot (3,1) the path is 4 long (L1 also 4),
    # to (1,2)... use a mask with only (3,1) left from (1,2): path (1,2)->(1,1)->(2,1)->(3,1)=3
    s = pg.state_index((1, 2), (3, 3), 0b010)
    assert phi_p[s, 1] == pytest.approx(1 / (1 + 3))
    # no dot left: proximity 1, winning 1
    s = pg.state_index((1, 2), (3, 3), 0)
    assert phi_p[s, 1:] == pytest.approx([1.0, 1.0])


def test_transitions_brute_force():
    pg = make_pacman_game(TINY)
    g, lay = pg.game, pg.layout
    moves = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
    for s in range(g.n_states):
        p, gh, mask = pg.decode(s)
        for a1 in range(5):
            for a2 in range(5):
                got = int(g.next_state[s, a1, a2])
                if g.terminal[s]:
                    assert got == s
                    continue
                pn = (p[0] + moves[a1][0], p[1] + moves[a1][1])
                pn = pn if lay.is_free(pn) else p
                gn = (gh[0] + moves[a2][0], gh[1] + moves[a2][1])
                gn = gn if lay.is_free(gn) else gh
                if pn == gh and gn == p:
                    gn = pn
                m = mask
                if pn in lay.dots:
                    m &= ~(1 << lay.dots.index(pn))
                assert got == pg.state_index(pn, gn, m)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("###\n#P#\n#G#\n###\n", "at least one dot"),
        ("####\n#P.#\n####\n", "exactly one 'G'"),
        ("#####\n#PP.G#\n#####\n", "line 2: expected 5 columns"),
        ("#####\n#P.G#\n#x  #\n#####\n", "line 3, column 2: unknown character 'x'"),
        (
            "#####\n#P.P#\n#G  #\n#####\n",
            r"exactly one 'P', found 2 \(line 2 column 2, line 2 column 4\)",
        ),
        ("", "empty"),
    ],
)
def test_layout_errors(text, match):
    with pytest.raises(ValueError, match=match):
        parse_layout(text)


def test_registry():
    assert set(GAMES) == {"merge", "merge-small", "pacman"}
    pg = make_game("pacman", layout=TINY, gamma=0.8)
    assert pg.game.gamma == 0.8
    mg = make_game("merge-small", gamma=0.5)
    assert mg.game.n_states == 3600 and mg.game.gamma == 0.5
    named = make_game("merge-zs", n_x1=10, n_x2=10, x1_min=-12.0, x2_min=-12.0)
    assert named.config.name == "merge-zs" and named.game.name == "merge-zs"
    with pytest.raises(ValueError, match="unknown name 'tetris'"):
        make_game("tetris")
    assert parse_layout(DEFAULT_LAYOUT).pacman == (3, 1)
