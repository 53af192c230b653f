"""Mapping between continuous merge states and grid states (:class:`MergeGrid`).

Snapping (:meth:`MergeGrid.encode`), decoding, action inference and greedy tracking of a
recorded trajectory on the grid of :class:`~qlk.games.merge_config.MergeConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qlk.games.merge_config import MergeConfig

__all__ = ["MergeGrid"]

_LATERAL = ("keep", "merge")
"""Names of car 1's lateral moves (action ``a1 = lon * 2 + lat``)."""


@dataclass(frozen=True, eq=False)
class MergeGrid:
    """Mapping between continuous merge states and grid states.

    A grid state is the C-order flat index of the cell ``(c1, y1, c2, j1, j2)`` in the
    grid of shape :attr:`MergeConfig.shape` (``c`` position cells, ``y1`` lateral cell,
    ``j`` speed levels).
    """

    config: MergeConfig
    """The grid's configuration."""
    next_state: np.ndarray = field(repr=False)
    """Joint transition table ``[S, A_1, A_2]`` (int32), shared with the Game."""

    def cell_index(self, c1: object, y1: object, c2: object, j1: object, j2: object) -> np.ndarray:
        """Flat state index(es) of cell(s) ``(c1, y1, c2, j1, j2)`` (arrays broadcast).

        Raises:
            ValueError: if a cell index is out of range.
        """
        cells = [np.asarray(c) for c in (c1, y1, c2, j1, j2)]
        for name, c, n in zip(("c1", "y1", "c2", "j1", "j2"), cells, self.config.shape):
            if np.any((c < 0) | (c >= n)):
                raise ValueError(f"{name}: cell index out of range [0, {n})")
        return np.ravel_multi_index(tuple(cells), self.config.shape)  # type: ignore[arg-type]

    def cells(self, state: object) -> tuple[np.ndarray, ...]:
        """Inverse of :meth:`cell_index`: ``(c1, y1, c2, j1, j2)`` of flat state(s).

        Raises:
            ValueError: if a state index is out of range.
        """
        s = np.asarray(state)
        if np.any((s < 0) | (s >= self.config.n_states)):
            raise ValueError(f"state: out of range [0, {self.config.n_states})")
        return tuple(np.unravel_index(s, self.config.shape))

    def encode(
        self, x1: object, lat1: object, x2: object, v1: object, v2: object
    ) -> tuple[np.ndarray, np.ndarray]:
        """Snap continuous state(s) to the nearest grid cell(s).

        Args:
            x1: Car 1 front-bumper position [m].
            lat1: Car 1 lateral offset from the ending-lane centre toward the target lane [m].
            x2: Car 2 front-bumper position [m].
            v1: Car 1 speed [m/s].
            v2: Car 2 speed [m/s].

        Returns:
            ``(state, snap_error)``: flat state index (int64, broadcast shape of the
            inputs) and the absolute snapping error per coordinate, shape ``(..., 5)`` in
            order ``(x1 [m], lat1 [m], x2 [m], v1 [m/s], v2 [m/s])``. Values outside the
            grid are clipped to its edge (the error then shows how far outside they were).

        Raises:
            ValueError: on non-finite input.
        """
        cfg = self.config
        raw = (x1, lat1, x2, v1, v2)
        vals = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in raw))
        for name, v in zip(("x1", "lat1", "x2", "v1", "v2"), vals):
            if not np.all(np.isfinite(v)):
                raise ValueError(f"{name}: non-finite value")
        origin = (cfg.x1_min, 0.0, cfg.x2_min, 0.0, 0.0)
        spacing = (cfg.dx1, cfg.dy1, cfg.dx2, cfg.dv1, cfg.dv2)
        cells = []
        errs = []
        for v, o, d, n in zip(vals, origin, spacing, cfg.shape):
            c = np.clip(np.rint((v - o) / d), 0, n - 1).astype(np.int64)
            cells.append(c)
            errs.append(np.abs(v - (o + c * d)))
        state = np.ravel_multi_index(tuple(cells), cfg.shape)
        return np.asarray(state, dtype=np.int64), np.stack(errs, axis=-1)

    def decode(self, state: object) -> tuple[np.ndarray, ...]:
        """Continuous values ``(x1 [m], lat1 [m], x2 [m], v1 [m/s], v2 [m/s])`` of state(s)."""
        cfg = self.config
        c1, y1, c2, j1, j2 = self.cells(state)
        return (
            cfg.x1_min + c1 * cfg.dx1,
            y1 * cfg.dy1,
            cfg.x2_min + c2 * cfg.dx2,
            j1 * cfg.dv1,
            j2 * cfg.dv2,
        )

    def action_cost_order(self) -> np.ndarray:
        """Joint actions ``(a1, a2)`` rows, ordered by preference for :meth:`infer_action`.

        Smallest total ``|acceleration|`` first, then keeping the lateral cell before
        merging; ties by index. Shape ``[A_1 * A_2, 2]``.
        """
        acc = np.abs(np.asarray(self.config.accelerations))
        n_acc = len(acc)
        rows = []
        for a1 in range(2 * n_acc):
            for a2 in range(n_acc):
                rows.append((acc[a1 // 2] + acc[a2], a1 % 2, a1, a2))
        rows.sort()
        return np.array([(r[2], r[3]) for r in rows], dtype=np.int64)

    def infer_action(self, s: int, s_next: int) -> tuple[int, int] | None:
        """The joint action ``(a1, a2)`` whose transition from ``s`` reproduces ``s_next``.

        When several actions reproduce it (saturated speeds, a car in its exit cell,
        car 1 already in the target lane, a terminal ``s``), the one with the smallest
        total ``|acceleration|``, keeping the lateral cell, is returned.
        Returns ``None`` if no action reproduces ``s_next``.

        Raises:
            ValueError: if a state index is out of range.
        """
        n = self.config.n_states
        for name, v in (("s", s), ("s_next", s_next)):
            if not 0 <= int(v) < n:
                raise ValueError(f"{name}: state {v} out of range [0, {n})")
        order = self._order
        hits = self.next_state[int(s)][order[:, 0], order[:, 1]] == int(s_next)
        idx = np.flatnonzero(hits)
        if idx.size == 0:
            return None
        a1, a2 = order[idx[0]]
        return int(a1), int(a2)

    def track(
        self, x1: object, lat1: object, x2: object, v1: object, v2: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Follow a recorded trajectory with grid transitions only (greedy tracking).

        An alternative to snapping every sample independently: start at the nearest cell
        of sample 0, then at each step take the joint action whose successor is nearest
        to the next sample (distance in cell units, summed over the five coordinates;
        ties as in :meth:`infer_action`). Every step is reproducible by construction; the
        returned errors show how far the grid path drifts from the recording.

        Args:
            x1: Car 1 positions ``[T]`` [m].
            lat1: Car 1 lateral offsets ``[T]`` [m].
            x2: Car 2 positions ``[T]`` [m].
            v1: Car 1 speeds ``[T]`` [m/s].
            v2: Car 2 speeds ``[T]`` [m/s].

        Returns:
            ``(states[T], actions[T-1, 2], error[T, 5])``: grid states, joint actions
            ``(a1, a2)``, and absolute errors per coordinate (units as in :meth:`encode`).

        Raises:
            ValueError: if the inputs are not 1-D arrays of one length >= 1, or non-finite.
        """
        cfg = self.config
        cols = [np.asarray(v, dtype=np.float64) for v in (x1, lat1, x2, v1, v2)]
        n = cols[0].shape
        for name, c in zip(("x1", "lat1", "x2", "v1", "v2"), cols):
            if c.ndim != 1 or c.shape != n or c.size == 0:
                raise ValueError(f"{name}: expected a 1-D array of the same length >= 1")
            if not np.all(np.isfinite(c)):
                raise ValueError(f"{name}: non-finite value")
        rec = np.stack(cols, axis=1)  # [T, 5]
        scale = np.array([cfg.dx1, cfg.dy1, cfg.dx2, cfg.dv1, cfg.dv2])
        order = self._order
        n_t = rec.shape[0]
        states = np.empty(n_t, dtype=np.int64)
        actions = np.empty((max(n_t - 1, 0), 2), dtype=np.int64)
        states[0] = self.encode(*rec[0])[0]
        for t in range(1, n_t):
            cand = self.next_state[states[t - 1]][order[:, 0], order[:, 1]]
            vals = np.stack(self.decode(cand), axis=1)
            cost = np.abs((vals - rec[t]) / scale).sum(axis=1)
            k = int(np.argmin(cost))  # first minimum = preferred action on ties
            states[t] = cand[k]
            actions[t - 1] = order[k]
        err = np.abs(np.stack(self.decode(states), axis=1) - rec)
        return states, actions, err

    @property
    def _order(self) -> np.ndarray:
        cached = self.__dict__.get("_order_cache")
        if cached is None:
            cached = self.action_cost_order()
            object.__setattr__(self, "_order_cache", cached)
        return cached

    def action_names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Names of car 1's and car 2's actions, e.g. ``"a-6/keep"``, ``"a+0/merge"``."""
        acc = self.config.accelerations
        n1 = tuple(f"a{a:+g}/{lat}" for a in acc for lat in _LATERAL)
        n2 = tuple(f"a{a:+g}" for a in acc)
        return n1, n2
