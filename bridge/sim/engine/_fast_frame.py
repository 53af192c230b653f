"""Fast merge-frame projection for a handful of cars per step.

The co-simulation maps a few positions per step; the general-purpose projection
(``sumo_scenarios.MergeZone.project``) costs a fraction of a millisecond per call in numpy
overhead. This gives the same numbers (the grid snapping is :mod:`bridge.mapping`'s):

* :class:`FastFrame` projects onto the zone's reference line exactly as
  ``MergeZone.project`` does (nearest point of the polyline, the first and last segment
  extended; ``s = arc length - s0``, ``lat = lane_offset + signed left distance``), with
  fewer array operations, all points of a step in one call: the nearest of every 8th
  vertex first, then the exact nearest segment within 10 segments of it (a road's
  reference line does not fold back within that distance).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

__all__ = ["FastFrame", "fast_frame"]

_DECIMATE = 8  # coarse-search stride [vertices]; the exact search covers +-(stride + 2)


@njit(cache=True)
def _project(
    xy: np.ndarray,
    cx: np.ndarray,
    cy: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    bx: np.ndarray,
    by: np.ndarray,
    inv2: np.ndarray,
    seg: np.ndarray,
    cum: np.ndarray,
    d: int,
    s0: float,
    lane_offset: float,
    out: np.ndarray,
) -> None:  # pragma: no cover
    """The projection of :meth:`FastFrame.project`, point by point (same arithmetic).

    Coarse search over every ``d``-th vertex (first minimum), then the exact
    closest-segment rule on the segments within ``d + 2`` of it; the first and last
    segments extend beyond their ends.
    """
    last = seg.size - 1
    for k in range(xy.shape[0]):
        px = xy[k, 0]
        py = xy[k, 1]
        best = np.inf
        near = 0
        for c in range(cx.size):
            e = (px - cx[c]) ** 2 + (py - cy[c]) ** 2
            if e < best:
                best = e
                near = c
        near *= d
        best = np.inf
        j = 0
        t_j = 0.0
        for w in range(-d - 2, d + 3):
            i = min(max(near + w, 0), last)
            apx = px - ax[i]
            apy = py - ay[i]
            t = (apx * bx[i] + apy * by[i]) * inv2[i]
            tc = min(max(t, 0.0), 1.0)
            dx = apx - tc * bx[i]
            dy = apy - tc * by[i]
            e = dx * dx + dy * dy
            if e < best:
                best = e
                j = i
                t_j = t if (i == 0 and t < 0) or (i == last and t > 1) else tc
        apx = px - ax[j]
        apy = py - ay[j]
        out[k, 0] = cum[j] + t_j * seg[j] - s0
        out[k, 1] = lane_offset + (bx[j] * apy - by[j] * apx) / seg[j]


class FastFrame:
    """Merge-frame projection onto a reference polyline (same results as ``MergeZone``).

    Args:
        reference: reference line ``[m, 2]`` (x, y) [m].
        s0: arc length of the lane-end projection [m].
        lane_offset: lat of the reference line [m].
        zone: the original zone (for :meth:`to_merge_frame` lane ids and ``from_merge_frame``).
    """

    def __init__(self, reference: np.ndarray, s0: float, lane_offset: float, zone: Any = None):
        ref = np.asarray(reference, dtype=np.float64)
        if ref.ndim != 2 or ref.shape[1] != 2 or len(ref) < 2:
            raise ValueError(f"reference: expected shape [m >= 2, 2], got {ref.shape}")
        self._ax, self._ay = ref[:-1, 0].copy(), ref[:-1, 1].copy()
        ab = np.diff(ref, axis=0)
        self._bx, self._by = ab[:, 0].copy(), ab[:, 1].copy()
        self._seg = np.hypot(self._bx, self._by)
        self._inv2 = 1.0 / self._seg**2
        self._cum = np.concatenate([[0.0], np.cumsum(self._seg)])
        # coarse search on every D-th vertex, then the exact rule in a window around it
        self._d = _DECIMATE
        self._cx, self._cy = self._ax[:: self._d].copy(), self._ay[:: self._d].copy()
        self.s0 = float(s0)
        self.lane_offset = float(lane_offset)
        self.zone = zone

    def project(self, xy: np.ndarray) -> np.ndarray:
        """``sl[k] = (s, lat)`` [m] of points ``xy[k] = (x, y)``."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.empty((len(xy), 2))
        _project(
            xy, self._cx, self._cy, self._ax, self._ay, self._bx, self._by, self._inv2,
            self._seg, self._cum, self._d, self.s0, self.lane_offset, out,
        )  # fmt: skip
        return out

    def to_merge_frame(self, x: float, y: float) -> tuple[float, float, str]:
        """``(s, lat, lane_id)``; the lane id comes from the zone (``""`` without one)."""
        s, lat = self.project(np.array([[x, y]]))[0]
        lane = self.zone.lane_id(x, y) if self.zone is not None else ""
        return float(s), float(lat), lane

    def from_merge_frame(self, s: float, lat: float) -> tuple[float, float, float]:
        """The zone's inverse mapping ``(x, y, heading)``."""
        if self.zone is None:
            raise ValueError("from_merge_frame: FastFrame built without a zone")
        out = self.zone.from_merge_frame(s, lat)
        return float(out[0]), float(out[1]), float(out[2])


def fast_frame(frame: Any) -> Any:
    """A :class:`FastFrame` for a ``MergeZone``; other frames are returned unchanged.

    A zone is anything with ``reference``, ``s0`` and ``lane_offset``; a zone whose frame is
    not the single-line one (``single_line`` false: a ribbon, or the target on the right) is
    returned unchanged.
    """
    if isinstance(frame, FastFrame) or not getattr(frame, "single_line", True):
        return frame
    if all(hasattr(frame, a) for a in ("reference", "s0", "lane_offset")):
        return FastFrame(frame.reference, frame.s0, frame.lane_offset, zone=frame)
    return frame
