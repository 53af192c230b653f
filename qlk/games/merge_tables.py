"""The merge game's state tables: terminal flags, features and the joint transition table.

Built vectorised over the grid of :class:`~qlk.games.merge_config.MergeConfig`; the rules
(collisions, running out of the lane, the features and their scaling for absorbing
terminal states, the Euler update with the new speed) are described in
:mod:`qlk.games.merge`.
"""

from __future__ import annotations

import numpy as np

from qlk.games.merge_config import MergeConfig

__all__ = ["terminal_and_features", "transitions"]


def _cell_values(cfg: MergeConfig) -> dict[str, np.ndarray]:
    """Per-cell continuous values, broadcastable over the grid shape ``[c1, y1, c2, j1, j2]``."""
    c1 = np.arange(cfg.n_x1).reshape(-1, 1, 1, 1, 1)
    y1 = np.arange(cfg.n_y1).reshape(1, -1, 1, 1, 1)
    c2 = np.arange(cfg.n_x2).reshape(1, 1, -1, 1, 1)
    j1 = np.arange(cfg.n_v1).reshape(1, 1, 1, -1, 1)
    j2 = np.arange(cfg.n_v2).reshape(1, 1, 1, 1, -1)
    return dict(
        c1=c1, y1=y1, c2=c2, j1=j1, j2=j2,
        x1=cfg.x1_min + c1 * cfg.dx1, lat1=y1 * cfg.dy1, x2=cfg.x2_min + c2 * cfg.dx2,
        v1=j1 * cfg.dv1, v2=j2 * cfg.dv2,
    )


def _required_decel(v: np.ndarray, gap: np.ndarray, a_max: float) -> np.ndarray:
    """``min(v**2 / (2 gap), a_max)``; 0 at rest; ``a_max`` at zero gap with ``v > 0``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(v > 0, v * v / (2.0 * gap), 0.0)
    return np.minimum(np.nan_to_num(a, nan=0.0, posinf=a_max), a_max)


def terminal_and_features(
    cfg: MergeConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Terminal flags, features, collision and ran-out flags of every state (module doc).

    Returns ``terminal[S]``, ``phi_1[S, F]``, ``phi_2[S, F]`` (``F = 3``, or 4 with
    :attr:`MergeConfig.crash_feature`), ``collision[S]`` and ``ran_out[S]``.
    """
    g = _cell_values(cfg)
    shape = cfg.shape
    exited1 = g["c1"] == cfg.n_x1 - 1
    exited2 = g["c2"] == cfg.n_x2 - 1
    merged = g["y1"] == cfg.n_y1 - 1
    either_exited = exited1 | exited2
    dlon = np.abs(g["x1"] - g["x2"])
    dlat = np.abs(cfg.lane_width - g["lat1"])
    overlap_lat = dlat < cfg.car_width
    collision = (dlon < cfg.car_length) & overlap_lat & ~either_exited
    ran_out = ~merged & (g["x1"] > cfg.lane_end)
    terminal = collision | ran_out | (exited1 & exited2)

    inf = np.inf
    gap_lon = np.maximum(dlon - cfg.car_length, 0.0)
    gap_lat = np.maximum(dlat - cfg.car_width, 0.0)
    d12 = np.where(either_exited, inf, np.hypot(gap_lon, gap_lat))
    d_end = np.where(merged, inf, np.maximum(cfg.lane_end - g["x1"], 0.0))

    def safe(d: np.ndarray) -> np.ndarray:
        return (np.minimum(d, cfg.d_safe) / cfg.d_safe) ** 2

    safety1 = safe(d12) + safe(d_end)
    safety2 = safe(d12)

    ahead2 = (g["x2"] > g["x1"]) & overlap_lat & ~either_exited  # car 2 ahead of car 1
    ahead1 = (g["x1"] > g["x2"]) & overlap_lat & ~either_exited
    gap1 = np.minimum(d_end, np.where(ahead2, gap_lon, inf))
    gap2 = np.where(ahead1, gap_lon, inf)
    comfort1 = (_required_decel(g["v1"], gap1, cfg.a_max) / cfg.a_max) ** 2
    comfort2 = (_required_decel(g["v2"], gap2, cfg.a_max) / cfg.a_max) ** 2

    progress1 = (g["v1"] / cfg.v_max) ** 2 + (g["lat1"] / cfg.lane_width) ** 2
    progress2 = (g["v2"] / cfg.v_max) ** 2

    def flat(*arrs: np.ndarray) -> np.ndarray:
        return np.stack([np.broadcast_to(a, shape).reshape(-1) for a in arrs], axis=1).astype(
            np.float64
        )

    term = np.broadcast_to(terminal, shape).reshape(-1).copy()
    cols1, cols2 = [progress1, comfort1, safety1], [progress2, comfort2, safety2]
    if cfg.crash_feature:  # the same failure indicator for both cars
        failure = (collision | ran_out).astype(np.float64)
        cols1.append(failure)
        cols2.append(failure)
    phi1, phi2 = flat(*cols1), flat(*cols2)
    if cfg.terminal_reward == "absorbing":  # R(s) / (1 - gamma): the reward kept for ever
        for phi in (phi1, phi2):
            phi[term] /= 1.0 - cfg.gamma
    masks = [np.broadcast_to(m, shape).reshape(-1).copy() for m in (collision, ran_out)]
    for m in masks:
        m.setflags(write=False)
    return term, phi1, phi2, masks[0], masks[1]


def transitions(cfg: MergeConfig, terminal: np.ndarray) -> np.ndarray:
    """Joint transition table ``next_state[s, a1, a2]`` (int32), built vectorised.

    Broadcast dims: ``[c1, y1, c2, j1, j2, lon1, lat1, lon2]``; ``a1 = lon1 * 2 + lat1``.
    Terminal states are absorbing.
    """
    n_acc = len(cfg.accelerations)
    d1 = np.asarray(cfg.level_changes(1)).reshape(1, 1, 1, 1, 1, -1, 1, 1)
    d2 = np.asarray(cfg.level_changes(2)).reshape(1, 1, 1, 1, 1, 1, 1, -1)
    lat = np.arange(2).reshape(1, 1, 1, 1, 1, 1, -1, 1)
    c1 = np.arange(cfg.n_x1, dtype=np.int32).reshape(-1, 1, 1, 1, 1, 1, 1, 1)
    y1 = np.arange(cfg.n_y1, dtype=np.int32).reshape(1, -1, 1, 1, 1, 1, 1, 1)
    c2 = np.arange(cfg.n_x2, dtype=np.int32).reshape(1, 1, -1, 1, 1, 1, 1, 1)
    j1 = np.arange(cfg.n_v1, dtype=np.int32).reshape(1, 1, 1, -1, 1, 1, 1, 1)
    j2 = np.arange(cfg.n_v2, dtype=np.int32).reshape(1, 1, 1, 1, -1, 1, 1, 1)
    j1n = np.clip(j1 + d1, 0, cfg.n_v1 - 1)
    j2n = np.clip(j2 + d2, 0, cfg.n_v2 - 1)
    c1n = np.minimum(c1 + j1n, cfg.n_x1 - 1)  # Euler with the new speed: x' = x + v' dt
    c2n = np.minimum(c2 + j2n, cfg.n_x2 - 1)
    y1n = np.minimum(y1 + lat, cfg.n_y1 - 1)
    _, n_y1, n_x2, n_v1, n_v2 = cfg.shape
    s_next = (((c1n * n_y1 + y1n) * n_x2 + c2n) * n_v1 + j1n) * n_v2 + j2n
    full = (*cfg.shape, n_acc, 2, n_acc)
    ns = np.broadcast_to(s_next, full).astype(np.int32).reshape(cfg.n_states, 2 * n_acc, n_acc)
    if terminal.any():
        t = np.flatnonzero(terminal)
        ns[t] = t.astype(np.int32)[:, None, None]
    return ns
