"""The Pac-Man game of the paper (zero-sum flavour) as a :class:`~qlk.game.Game`.

Tian, Tomizuka and Sun (IROS 2021), Sec. V-A: a maze with walls, pac-man and one
ghost, five actions each. State ``[x1, y1, x2, y2, dot_valid_1 .. dot_valid_nd]``.

Layout text format (one maze row per line; all lines of equal length; cells outside the
text count as walls):

* ``#`` wall, ``.`` dot, ``P`` pac-man's start, ``G`` the ghost's start, space = empty.
  Exactly one ``P`` and one ``G``; at least one dot.

Default layout (:data:`DEFAULT_LAYOUT`; 21 free cells, 4 dots, 7056 states)::

    #######
    #.   .#
    # # # #
    #P   G#
    # # # #
    #.   .#
    #######

Dynamics: actions ``up, down, left, right, stay`` (index 4 = stay, the stationary action);
a move into a wall is a stay. Both move simultaneously; if they swap cells (pass through
each other), the ghost has caught pac-man (the ghost is placed on pac-man's new cell).
Pac-man eats a dot by entering its cell. The game ends (terminal, absorbing) when all
dots are eaten or the ghost is on pac-man's cell.

State index: ``s = (p * F + g) * 2**n_d + mask`` with ``p``, ``g`` the indices of
pac-man's and the ghost's cells among the ``F`` free cells (row-major order), and bit
``j`` of ``mask`` set while dot ``j`` (row-major order of the ``.`` cells) is uneaten.

Features (per agent ``phi[s, f]``; paper Sec. V-A, with the guards and scalings that keep
every value in (0, 1] so that no value iteration overflows). ``d`` = L1 distance
pac-man to ghost, ``l`` = maze (shortest-path) distance from pac-man to the closest
uneaten dot, ``n_ud`` = number of uneaten dots, ``d_max`` = largest L1 distance between
two free cells.

* pac-man: safety ``exp(d - d_max)`` (the paper's ``exp(d)`` divided by
  ``exp(d_max)``), proximity ``1 / (1 + l)`` (the paper's ``1 / l`` guarded against
  ``l = 0``; 1 when no dot is left), winning ``1 / (1 + n_ud)`` (the paper's ``1 / n_ud``
  guarded against ``n_ud = 0``).
* ghost: closeness ``1 / (1 + d)`` (guarded ``1 / d``), the same proximity, and
  ``n_ud / n_d``.

Sign convention (identical for every algorithm and the synthetic ground truth): all
features are raw magnitudes; the weights carry the signs. Pac-man's true weights are
positive (safe, close to dots, winning); the ghost's closeness and dots-left weights are
positive and its proximity weight negative (it wants pac-man far from dots).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from qlk.game import Game

__all__ = [
    "ACTION_NAMES",
    "DEFAULT_LAYOUT",
    "Layout",
    "PacmanGame",
    "make_pacman_game",
    "parse_layout",
]

DEFAULT_LAYOUT = """\
#######
#.   .#
# # # #
#P   G#
# # # #
#.   .#
#######
"""

ACTION_NAMES: tuple[str, ...] = ("up", "down", "left", "right", "stay")
_MOVES: tuple[tuple[int, int], ...] = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
STAY = 4
MAX_DOTS = 12
MAX_STATES = 5_000_000
PACMAN_FEATURES: tuple[str, ...] = ("safety", "proximity", "winning")
GHOST_FEATURES: tuple[str, ...] = ("closeness", "proximity", "dots_left")


@dataclass(frozen=True, eq=False)
class Layout:
    """A parsed maze. Cells are ``(row, column)``, 0-based."""

    walls: np.ndarray
    """``walls[r, c]``: True for a wall (bool, shape ``[H, W]``)."""
    dots: tuple[tuple[int, int], ...]
    """Dot cells in row-major order."""
    pacman: tuple[int, int]
    """Pac-man's start cell."""
    ghost: tuple[int, int]
    """The ghost's start cell."""

    def __post_init__(self) -> None:
        w = np.asarray(self.walls, dtype=bool)
        if w.ndim != 2 or w.size == 0:
            raise ValueError(f"walls: expected a non-empty 2-D array, got shape {w.shape}")
        w = w.copy()
        w.setflags(write=False)
        object.__setattr__(self, "walls", w)
        for name, cell in (("pacman", self.pacman), ("ghost", self.ghost)):
            if not self.is_free(cell):
                raise ValueError(f"{name}: cell {cell} is a wall or outside the maze")
        if not self.dots:
            raise ValueError("dots: the layout needs at least one dot")
        if len(self.dots) > MAX_DOTS:
            raise ValueError(f"dots: at most {MAX_DOTS} dots (2**n_d states), got {len(self.dots)}")
        for cell in self.dots:
            if not self.is_free(cell):
                raise ValueError(f"dots: cell {cell} is a wall or outside the maze")
        if self.pacman == self.ghost:
            raise ValueError("ghost: starts on pac-man's cell")

    def is_free(self, cell: tuple[int, int]) -> bool:
        """True if ``cell`` is inside the maze and not a wall."""
        r, c = cell
        h, w = self.walls.shape
        return 0 <= r < h and 0 <= c < w and not bool(self.walls[r, c])

    @property
    def free_cells(self) -> tuple[tuple[int, int], ...]:
        """Free cells in row-major order (their position is the cell index of the state)."""
        return tuple((int(r), int(c)) for r, c in np.argwhere(~self.walls))


def parse_layout(text: str) -> Layout:
    """Parse a layout in the text format of the module docstring.

    Raises:
        ValueError: naming the line and column of a bad character, or what is missing.
    """
    if not isinstance(text, str):
        raise TypeError(f"layout: expected a str, got {type(text).__name__}")
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise ValueError("layout: empty")
    width = len(lines[0])
    walls = np.zeros((len(lines), width), dtype=bool)
    dots: list[tuple[int, int]] = []
    pac: list[tuple[int, int]] = []
    ghost: list[tuple[int, int]] = []
    for r, line in enumerate(lines):
        if len(line) != width:
            raise ValueError(
                f"layout line {r + 1}: expected {width} columns (as line 1), got {len(line)}"
            )
        for c, ch in enumerate(line):
            if ch == "#":
                walls[r, c] = True
            elif ch == ".":
                dots.append((r, c))
            elif ch == "P":
                pac.append((r, c))
            elif ch == "G":
                ghost.append((r, c))
            elif ch != " ":
                raise ValueError(
                    f"layout line {r + 1}, column {c + 1}: unknown character {ch!r} "
                    "(expected '#', '.', 'P', 'G' or space)"
                )
    for name, found in (("P", pac), ("G", ghost)):
        if len(found) != 1:
            where = ", ".join(f"line {r + 1} column {c + 1}" for r, c in found)
            raise ValueError(
                f"layout: expected exactly one {name!r}, found {len(found)}"
                + (f" ({where})" if where else "")
            )
    return Layout(walls=walls, dots=tuple(dots), pacman=pac[0], ghost=ghost[0])


@dataclass(frozen=True, eq=False)
class PacmanGame:
    """The Pac-Man game: the core :class:`~qlk.game.Game` and its layout."""

    game: Game
    """The game (agents pacman and ghost)."""
    layout: Layout
    """The maze."""
    initial_state: int
    """State index of the layout's start: both at their start cells, all dots uneaten."""

    @property
    def n_cells(self) -> int:
        """Number of free cells F."""
        return len(self.layout.free_cells)

    def state_index(self, pacman: tuple[int, int], ghost: tuple[int, int], mask: int) -> int:
        """State of pac-man and ghost at cells ``(row, col)`` with dot bit-mask ``mask``.

        Raises:
            ValueError: if a cell is not free or the mask is out of range.
        """
        cells = {c: i for i, c in enumerate(self.layout.free_cells)}
        n_d = len(self.layout.dots)
        for name, cell in (("pacman", pacman), ("ghost", ghost)):
            if tuple(cell) not in cells:
                raise ValueError(f"{name}: cell {cell} is not a free cell")
        if not 0 <= int(mask) < 2**n_d:
            raise ValueError(f"mask: expected 0 <= mask < {2**n_d}, got {mask}")
        f = len(cells)
        p, g = cells[tuple(pacman)], cells[tuple(ghost)]  # type: ignore[index]
        return int((p * f + g) * 2**n_d + int(mask))

    def decode(self, state: int) -> tuple[tuple[int, int], tuple[int, int], int]:
        """``(pacman cell, ghost cell, dot mask)`` of a state index.

        Raises:
            ValueError: if the state is out of range.
        """
        if not 0 <= int(state) < self.game.n_states:
            raise ValueError(f"state: {state} out of range [0, {self.game.n_states})")
        n_m = 2 ** len(self.layout.dots)
        pg, mask = divmod(int(state), n_m)
        p, g = divmod(pg, self.n_cells)
        free = self.layout.free_cells
        return free[p], free[g], mask


def _maze_distances(layout: Layout) -> np.ndarray:
    """Shortest-path distances ``dist[f, f2]`` between free cells (BFS; inf if unreachable)."""
    free = layout.free_cells
    index = {c: i for i, c in enumerate(free)}
    n = len(free)
    dist = np.full((n, n), np.inf)
    for src in range(n):
        dist[src, src] = 0.0
        queue = deque([free[src]])
        while queue:
            r, c = queue.popleft()
            d = dist[src, index[(r, c)]]
            for dr, dc in _MOVES[:4]:
                nb = (r + dr, c + dc)
                j = index.get(nb)
                if j is not None and not np.isfinite(dist[src, j]):
                    dist[src, j] = d + 1.0
                    queue.append(nb)
    return dist


def make_pacman_game(layout: str | Layout | None = None, *, gamma: float = 0.9,
                     name: str = "pacman") -> PacmanGame:
    """Build the Pac-Man game for ``layout`` (text, parsed, or ``None`` = default layout).

    Raises:
        ValueError: on a bad layout or a state space larger than ``MAX_STATES``.
    """
    lay = parse_layout(DEFAULT_LAYOUT if layout is None else layout) if not isinstance(
        layout, Layout) else layout
    free = lay.free_cells
    f = len(free)
    n_d = len(lay.dots)
    n_m = 2**n_d
    n_states = f * f * n_m
    if n_states > MAX_STATES:
        raise ValueError(
            f"layout: {f} free cells and {n_d} dots give {n_states} states (> {MAX_STATES})"
        )
    index = {c: i for i, c in enumerate(free)}
    terminal, ns = _pacman_transitions(lay, index, n_m)
    phi_p, phi_g = _pacman_features(lay, index, n_m)
    game = Game(
        next_state=ns,
        terminal=terminal,
        features=(phi_p, phi_g),
        gamma=gamma,
        stationary_actions=(STAY, STAY),
        name=name,
        agent_names=("pacman", "ghost"),
        feature_names=(PACMAN_FEATURES, GHOST_FEATURES),
        action_names=(ACTION_NAMES, ACTION_NAMES),
    )
    init = (index[lay.pacman] * f + index[lay.ghost]) * n_m + (n_m - 1)
    return PacmanGame(game=game, layout=lay, initial_state=int(init))


def _pacman_transitions(
    lay: Layout, index: dict[tuple[int, int], int], n_m: int
) -> tuple[np.ndarray, np.ndarray]:
    """Terminal flags ``[S]`` and the joint transition table ``[S, 5, 5]`` (int32).

    A state is ``(pac-man cell, ghost cell, mask of uneaten dots)``; terminal when the
    ghost catches pac-man (same cell, or the two swap cells) or no dot is left.
    """
    free = lay.free_cells
    f = len(free)
    n_states = f * f * n_m
    move = np.empty((f, len(_MOVES)), dtype=np.int64)  # move[f, a]
    for i, (r, c) in enumerate(free):
        for a, (dr, dc) in enumerate(_MOVES):
            move[i, a] = index.get((r + dr, c + dc), i)
    dot_of_cell = np.full(f, -1, dtype=np.int64)
    for j, cell in enumerate(lay.dots):
        dot_of_cell[index[cell]] = j

    # state components, broadcast dims [p, g, mask]
    p = np.arange(f).reshape(-1, 1, 1)
    g = np.arange(f).reshape(1, -1, 1)
    mask = np.arange(n_m).reshape(1, 1, -1)
    caught = p == g
    terminal = np.broadcast_to(caught | (mask == 0), (f, f, n_m)).reshape(-1).copy()

    # transitions, broadcast dims [p, g, mask, a1, a2]
    p5, g5, m5 = p[..., None, None], g[..., None, None], mask[..., None, None]
    pn = move[p5, np.arange(5).reshape(1, 1, 1, -1, 1)]
    gn = move[g5, np.arange(5).reshape(1, 1, 1, 1, -1)]
    gn = np.where((pn == g5) & (gn == p5), pn, gn)  # swapping cells = caught
    eaten = dot_of_cell[pn]
    mn = np.where(eaten >= 0, m5 & ~np.left_shift(1, np.maximum(eaten, 0)), m5)
    ns = ((pn * f + gn) * n_m + mn).astype(np.int32)
    ns = np.broadcast_to(ns, (f, f, n_m, 5, 5)).reshape(n_states, 5, 5).copy()
    t = np.flatnonzero(terminal)
    ns[t] = t.astype(np.int32)[:, None, None]
    return terminal, ns


def _pacman_features(
    lay: Layout, index: dict[tuple[int, int], int], n_m: int
) -> tuple[np.ndarray, np.ndarray]:
    """Pac-man's and the ghost's features ``[S, 3]`` (module doc)."""
    free = lay.free_cells
    f = len(free)
    n_d = len(lay.dots)
    rc = np.array(free, dtype=np.float64)
    l1 = np.abs(rc[:, None, :] - rc[None, :, :]).sum(axis=2)  # l1[p, g]
    d_max = float(l1.max())
    maze = _maze_distances(lay)
    dot_idx = np.array([index[c] for c in lay.dots])
    bits = (np.arange(n_m)[:, None] >> np.arange(n_d)[None, :]) & 1  # bits[mask, j]
    to_dot = maze[:, dot_idx]  # [p, j]
    l_min = np.where(bits[None, :, :] == 1, to_dot[:, None, :], np.inf).min(axis=2)  # [p, mask]
    proximity = np.where(np.isfinite(l_min), 1.0 / (1.0 + np.where(np.isfinite(l_min), l_min, 0)),
                         1.0)
    n_ud = bits.sum(axis=1).astype(np.float64)  # [mask]
    shape = (f, f, n_m)

    def flat(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a, shape).reshape(-1)

    d = l1[:, :, None]
    prox = proximity[:, None, :]
    phi_p = np.stack(
        [flat(np.exp(d - d_max)), flat(prox), flat(1.0 / (1.0 + n_ud)[None, None, :])], axis=1
    )
    phi_g = np.stack([flat(1.0 / (1.0 + d)), flat(prox), flat((n_ud / n_d)[None, None, :])],
                     axis=1)
    return phi_p, phi_g
