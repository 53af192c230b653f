"""The merge frame where the ending lane joins at an angle: a ribbon between two lines.

On a lane drop the ending lane runs beside the target lane, and the merge frame is the
target lane's centre line with ``lat`` measured along its normal (:mod:`.merge_zone`). Where
the ending lane comes in at an angle (an on-ramp without acceleration lane, a zipper, the
ramp upstream of a short acceleration lane), a point on the ending lane's centre line would
get a ``lat`` growing with the distance between the roads and an ``s`` shortened by the
cosine of the angle. There the frame is a *ribbon*:

- *rungs* at the reference line's points ``T[k]`` (every 0.5 m of the target lane's centre
  line, ``s[k]`` its arc length minus ``s0``), each from the point ``E[k]`` of the ending
  lane's centre line at the same ``s`` (arc length along the ending lane, 0 at its end) to
  ``T[k]``;
- a point is ``p(s, lat) = E(s) + lat / W * (T(s) - E(s))`` with ``E``, ``T`` linear in ``s``
  between rungs (bilinear quads), ``W`` the lane spacing: ``lat = 0`` on the ending lane's
  centre line, ``lat = W`` on the target lane's, and ``s`` advances at the speed of a car on
  either line;
- where the ending lane runs beside the target lane (on an acceleration lane), where the
  two centre lines are closer than ``W`` (two lanes that converge into one, as lanelet maps
  draw a zipper) and downstream of its end, ``E[k]`` is the parallel of the reference line at
  ``W`` (as on a lane drop), so ``lat`` rises towards ``W`` as converging lanes close in;
  elsewhere the real centre line takes over within ``BLEND`` of ``s`` and ``BLEND_GAP`` of
  distance (it is used as it is from a distance of ``W`` on), so the ribbon is continuous
  and no rung is shorter than ``W - BLEND_GAP``. On an acceleration lane the hand-over lies
  on its first ``BLEND`` metres, where its centre line already runs at ``W`` beside the
  target lane, so that a ramp that meets it at a kink keeps ``lat = 0`` up to its end; upstream
  of its start the ending line is extended along its first segment.

:func:`ribbon_project` inverts ``p`` (the quadratic of a bilinear quad), :func:`ribbon_point`
evaluates it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BLEND", "ending_rungs", "ribbon_point", "ribbon_project"]

DECIMATE = 8  # coarse search on every 8th rung
WINDOW = 24  # quads on either side of the coarse nearest rung that are solved
BLEND = 10.0  # [m] length of s over which the real ending line takes over from the parallel
BLEND_GAP = 1.0  # [m] and the distance below W over which it does (rungs >= W - BLEND_GAP)
_EPS = 1e-9


def _arc(line: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])


def ending_rungs(
    reference: np.ndarray,
    s0: float,
    ending: np.ndarray,
    lane_offset: float,
    side: int,
    *,
    beside_from: float | None,
) -> np.ndarray:
    """``E[k]``, the ending end of each rung (module docstring), shape like ``reference``.

    Args:
        reference: Target lane centre line ``T[k] = (x, y)`` [m], shape (n, 2).
        s0: Arc length of the lane end along ``reference`` [m].
        ending: The ending lane's centre line, upstream to its end [m], shape (m, 2);
            upstream of its start it is extended along its first segment.
        lane_offset: Lane spacing ``W`` [m].
        side: +1 when the target lies to the left of the ending lane, -1 to the right.
        beside_from: ``s`` [m] from which on the ending lane runs beside the target lane
            (``None``: it only meets it at its end).
    """
    cum = _arc(reference)
    s = cum - s0
    tangent = np.gradient(reference, axis=0)
    tangent /= np.maximum(np.hypot(*tangent.T), _EPS)[:, None]
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    virtual = reference - side * lane_offset * normal
    r = _arc(ending)
    u = r[-1] + s  # arc length along the ending line at the rung's s
    real = np.column_stack([np.interp(u, r, ending[:, 0]), np.interp(u, r, ending[:, 1])])
    d0 = (ending[1] - ending[0]) / max(float(r[1]), _EPS)
    d1 = (ending[-1] - ending[-2]) / max(float(r[-1] - r[-2]), _EPS)
    before, after = u < 0.0, u > r[-1]
    real[before] = ending[0] + u[before, None] * d0
    real[after] = ending[-1] + (u[after] - r[-1])[:, None] * d1
    if beside_from is None:  # the lanes meet at the lane end: hand over within BLEND after it
        beta = np.clip(1.0 - s / BLEND, 0.0, 1.0)
    else:
        beta = np.clip((beside_from + BLEND - s) / BLEND, 0.0, 1.0)
    gap = np.hypot(*(real - reference).T)
    beta = np.minimum(beta, np.clip((gap - lane_offset) / BLEND_GAP + 1.0, 0.0, 1.0))
    out: np.ndarray = virtual + beta[:, None] * (real - virtual)
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])


def ribbon_project(
    xy: np.ndarray, reference: np.ndarray, rungs: np.ndarray, s0: float, lane_offset: float
) -> np.ndarray:
    """``(s, lat)`` [m] of points ``xy[k] = (x, y)`` in the ribbon; shape (k, 2).

    Each point is solved in the quads near it (a window of :data:`WINDOW` quads around the
    rung nearest to it, found on every :data:`DECIMATE`-th rung); the quad whose solution
    lies inside it (or, for points off the ribbon, needs the least extrapolation) wins. The
    first and last quads extend beyond the ends.
    """
    xy = np.asarray(xy, dtype=float)
    s_grid = _arc(reference) - s0
    n_quads = len(reference) - 1
    mid = 0.5 * (rungs + reference)
    coarse = np.arange(0, len(reference), DECIMATE)
    out = np.empty((len(xy), 2))
    offsets = np.arange(-WINDOW, WINDOW + 1)
    for i in range(0, len(xy), 2048):
        p = xy[i : i + 2048]
        dist = np.full((len(p), len(coarse)), np.inf)
        for line in (rungs, mid, reference):
            dist = np.minimum(dist, np.hypot(*(p[:, None, :] - line[coarse][None]).transpose(
                2, 0, 1)))
        j0 = coarse[np.argmin(dist, axis=1)]
        q = np.clip(j0[:, None] + offsets[None], 0, n_quads - 1)  # (k, w) quad indices
        out[i : i + 2048] = _solve(p, q, reference, rungs, s_grid, lane_offset)
    return out


def _solve(
    p: np.ndarray, q: np.ndarray, reference: np.ndarray, rungs: np.ndarray,
    s_grid: np.ndarray, lane_offset: float,
) -> np.ndarray:
    """Bilinear inverse of points ``p[k]`` in quads ``q[k, w]``; the best quad's ``(s, lat)``."""
    n_quads = len(reference) - 1
    p00, p10, p01, p11 = rungs[q], rungs[q + 1], reference[q], reference[q + 1]  # (k, w, 2)
    a, b, c = p10 - p00, p01 - p00, p00 - p10 - p01 + p11
    d = p[:, None, :] - p00
    qa = _cross(a, c)
    qb = _cross(c, d) + _cross(a, b)
    qc = _cross(b, d)
    disc = np.sqrt(np.maximum(qb**2 - 4 * qa * qc, 0.0))
    # the two roots without cancellation: q / qa and qc / q (qa may vanish: a parallelogram)
    qq = -0.5 * (qb + np.where(qb >= 0, disc, -disc))
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = qc / qq
        u2 = qq / qa
    u1 = np.nan_to_num(u1, nan=1e9, posinf=1e9, neginf=-1e9)
    u2 = np.nan_to_num(u2, nan=1e9, posinf=1e9, neginf=-1e9)
    u = np.where(np.abs(u1 - 0.5) <= np.abs(u2 - 0.5), u1, u2)
    g = b + u[..., None] * c
    v = np.einsum("kwj,kwj->kw", d - u[..., None] * a, g) / np.maximum(
        np.einsum("kwj,kwj->kw", g, g), _EPS)
    ds = s_grid[q + 1] - s_grid[q]
    # how far [m] the solution lies outside its quad, along s (first), then across; the
    # first quad extends upstream, the last downstream
    ext_u = np.where(q > 0, np.maximum(-u, 0.0), 0.0)
    ext_u += np.where(q < n_quads - 1, np.maximum(u - 1.0, 0.0), 0.0)
    rung = np.hypot(*b.transpose(2, 0, 1))
    along = ext_u * ds
    excess = np.where(along > 1e-9, 1e6 + along, 0.0)  # a quad that holds the point's s first
    excess = excess + np.maximum(np.maximum(-v, v - 1.0), 0.0) * rung
    j = np.argmin(excess, axis=1)
    k = np.arange(len(p))
    return np.column_stack([s_grid[q[k, j]] + u[k, j] * ds[k, j], v[k, j] * lane_offset])


def ribbon_point(
    s: float, lat: float, reference: np.ndarray, rungs: np.ndarray, s0: float,
    lane_offset: float,
) -> tuple[float, float, float]:
    """``(x, y, heading)`` of ``(s, lat)`` (the inverse of :func:`ribbon_project`).

    The heading [rad] is the direction of the line of constant ``lat`` through the point.
    """
    s_grid = _arc(reference) - s0
    j = int(np.clip(np.searchsorted(s_grid, s, side="right") - 1, 0, len(s_grid) - 2))
    u = (s - s_grid[j]) / (s_grid[j + 1] - s_grid[j])
    v = lat / lane_offset
    e = rungs[j] + u * (rungs[j + 1] - rungs[j])
    t = reference[j] + u * (reference[j + 1] - reference[j])
    p = e + v * (t - e)
    tangent = (1 - v) * (rungs[j + 1] - rungs[j]) + v * (reference[j + 1] - reference[j])
    return float(p[0]), float(p[1]), float(np.arctan2(tangent[1], tangent[0]))
