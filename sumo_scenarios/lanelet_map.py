"""Read a Lanelet2 map into plain geometry: bounds, centre lines, widths, neighbours, successors.

The map is loaded with the PyPI package ``lanelet2`` in the INTERACTION dataset's own frame:
``UtmProjector(Origin(0, 0))`` (UTM, origin lat/lon 0/0, the origin's projection subtracted), so
x/y are the coordinates of the dataset's track files [m].

Topology is derived from the bounds, independent of traffic rules:

- ``B`` is the *left neighbour* of ``A`` when ``A``'s left bound is ``B``'s right bound (same
  linestring, same orientation): the two lanelets are lanes of one road cross-section.
- ``B`` is a *successor* of ``A`` when ``A``'s left and right bounds end where ``B``'s left and
  right bounds start (same point ids, or points closer than :data:`JOIN_TOL`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "DEFAULT_SPEED",
    "JOIN_TOL",
    "LaneletGeom",
    "load_lanelets",
    "mean_width",
    "resample_bounds",
    "width_profile",
]

JOIN_TOL = 0.05  # [m] end points closer than this are the same point
DEFAULT_SPEED = 50.0 / 3.6  # [m/s] when the map has no speed limit for a lanelet
SAMPLE_SPACING = 1.0  # [m] target spacing of the resampled centre line


@dataclass(frozen=True)
class LaneletGeom:
    """Geometry and topology of one lanelet, in the map frame."""

    id: int
    """Lanelet id."""
    left: np.ndarray
    """Left bound in driving direction, ``left[i] = (x, y)`` [m], shape (n_left, 2)."""
    right: np.ndarray
    """Right bound in driving direction, ``right[i] = (x, y)`` [m], shape (n_right, 2)."""
    left_bound_id: int
    """Linestring id of the left bound."""
    right_bound_id: int
    """Linestring id of the right bound."""
    left_ends: tuple[int, int]
    """Point ids of the first and last point of the left bound (driving direction)."""
    right_ends: tuple[int, int]
    """Point ids of the first and last point of the right bound (driving direction)."""
    left_inverted: bool
    """Whether the left bound is the linestring reversed."""
    right_inverted: bool
    """Whether the right bound is the linestring reversed."""
    left_dashed: bool
    """Whether the left bound may be crossed (line subtype dashed)."""
    right_dashed: bool
    """Whether the right bound may be crossed (line subtype dashed)."""
    speed: float
    """Speed limit [m/s]."""
    centerline_l2: np.ndarray
    """Centre line computed by lanelet2 itself, shape (n, 2) [m] (used by checks)."""

    def __post_init__(self) -> None:
        for name in ("left", "right", "centerline_l2"):
            a = getattr(self, name)
            if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2:
                raise ValueError(f"lanelet {self.id}: {name} must have shape (n >= 2, 2)")


def resample_bounds(
    left: np.ndarray, right: np.ndarray, *, spacing: float = SAMPLE_SPACING
) -> tuple[np.ndarray, np.ndarray]:
    """Resample both bounds at equal arc-length fractions; return centre line and widths.

    Args:
        left: Left bound, shape (n_left, 2) [m].
        right: Right bound, shape (n_right, 2) [m].
        spacing: Target spacing of the samples [m].

    Returns:
        ``center[i] = (x, y)`` [m], shape (n, 2), the mean of the resampled bounds, and
        ``width[i]`` [m], shape (n,), the distance between the resampled bounds.
    """

    def _resample(line: np.ndarray, frac: np.ndarray) -> np.ndarray:
        seg = np.hypot(*np.diff(line, axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        t = frac * cum[-1]
        return np.column_stack([np.interp(t, cum, line[:, 0]), np.interp(t, cum, line[:, 1])])

    length = 0.5 * (
        np.hypot(*np.diff(left, axis=0).T).sum() + np.hypot(*np.diff(right, axis=0).T).sum()
    )
    n = max(len(left), len(right), int(math.ceil(length / spacing)) + 1)
    frac = np.linspace(0.0, 1.0, n)
    lft, rgt = _resample(left, frac), _resample(right, frac)
    return 0.5 * (lft + rgt), np.hypot(*(lft - rgt).T)


def _polyline_distance(p: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distances [m] of points ``p[k] = (x, y)`` to polyline ``line`` (n, 2); shape (k,)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    ap = p[:, None, :] - a[None]
    t = np.clip(np.einsum("kmj,mj->km", ap, ab) / np.maximum((ab**2).sum(1), 1e-12), 0.0, 1.0)
    foot = a[None] + t[..., None] * ab[None]
    return np.asarray(np.min(np.hypot(*(p[:, None, :] - foot).transpose(2, 0, 1)), axis=1))


def width_profile(g: LaneletGeom) -> tuple[np.ndarray, np.ndarray]:
    """The lanelet's width along lanelet2's centre line.

    Returns:
        ``s[i]`` arc length of centre-line point ``i`` [m] and ``w[i]`` the distance from it
        to the left bound plus the distance to the right bound [m], both shape (n,).
    """
    c = g.centerline_l2
    w = _polyline_distance(c, g.left) + _polyline_distance(c, g.right)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(c, axis=0).T))])
    return s, w


def mean_width(g: LaneletGeom) -> float:
    """Arc-length average [m] of :func:`width_profile` (the width ``net check`` compares)."""
    s, w = width_profile(g)
    ds = np.diff(s)
    return float(np.sum(0.5 * (w[1:] + w[:-1]) * ds) / max(float(ds.sum()), 1e-12))


def _speed_of(ll: object) -> float:
    for reg in getattr(ll, "regulatoryElements", []):
        attrs = reg.attributes
        if "subtype" in attrs and attrs["subtype"] == "speed_limit" and "sign_type" in attrs:
            m = re.search(r"(\d+(?:\.\d+)?)\s*(kmh|km/h|mph)?", attrs["sign_type"])
            if m:
                v = float(m.group(1))
                return v * 0.44704 if m.group(2) == "mph" else v / 3.6
    return DEFAULT_SPEED


def _dashed(ls: object) -> bool:
    attrs = ls.attributes  # type: ignore[attr-defined]
    sub = attrs["subtype"] if "subtype" in attrs else ""
    typ = attrs["type"] if "type" in attrs else ""
    if typ in ("virtual",):
        return True
    return "dashed" in sub and not sub.startswith("solid")


def load_lanelets(path: str | Path) -> tuple[LaneletGeom, ...]:
    """Load every lanelet of a Lanelet2 ``.osm`` map in the dataset frame.

    Args:
        path: The Lanelet2 map.

    Returns:
        The lanelets sorted by id.

    Raises:
        ValueError: The file is missing, is not a Lanelet2 map, or has no lanelets.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"map {path}: no such file")
    with open(path, "rb") as fh:
        head = fh.read(4096)
    if b"<osm" not in head:
        raise ValueError(f"map {path}: not a Lanelet2 (OSM XML) file: no <osm> element")
    import lanelet2  # lazy: heavy C++ extension
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector

    try:
        lmap, errors = lanelet2.io.loadRobust(str(path), UtmProjector(Origin(0.0, 0.0)))
    except Exception as exc:  # lanelet2 raises its own exception types
        raise ValueError(f"map {path}: lanelet2 cannot read it: {exc}") from exc
    out: list[LaneletGeom] = []
    for ll in lmap.laneletLayer:
        lb, rb = ll.leftBound, ll.rightBound
        left = np.array([(p.x, p.y) for p in lb], dtype=float)
        right = np.array([(p.x, p.y) for p in rb], dtype=float)
        if len(left) < 2 or len(right) < 2:
            raise ValueError(f"map {path}: lanelet {ll.id} has a bound with fewer than 2 points")
        out.append(
            LaneletGeom(
                id=int(ll.id),
                left=left,
                right=right,
                left_bound_id=int(lb.id),
                right_bound_id=int(rb.id),
                left_ends=(int(lb[0].id), int(lb[-1].id)),
                right_ends=(int(rb[0].id), int(rb[-1].id)),
                left_inverted=bool(lb.inverted()),
                right_inverted=bool(rb.inverted()),
                left_dashed=_dashed(lb),
                right_dashed=_dashed(rb),
                speed=_speed_of(ll),
                centerline_l2=np.array([(p.x, p.y) for p in ll.centerline], dtype=float),
            )
        )
    if not out:
        detail = f" ({len(errors)} load errors, first: {errors[0]})" if errors else ""
        raise ValueError(f"map {path}: no lanelets found{detail}")
    return tuple(sorted(out, key=lambda g: g.id))


def is_left_neighbour(a: LaneletGeom, b: LaneletGeom) -> bool:
    """Whether ``b`` runs beside ``a`` on its left in the same direction (shared bound)."""
    return a.left_bound_id == b.right_bound_id and a.left_inverted == b.right_inverted


def _same_point(ida: int, idb: int, pa: np.ndarray, pb: np.ndarray) -> bool:
    return ida == idb or float(np.hypot(*(pa - pb))) < JOIN_TOL


def is_successor(a: LaneletGeom, b: LaneletGeom) -> bool:
    """Whether ``b`` continues ``a``: both bounds of ``a`` end where those of ``b`` start."""
    return _same_point(a.left_ends[1], b.left_ends[0], a.left[-1], b.left[0]) and _same_point(
        a.right_ends[1], b.right_ends[0], a.right[-1], b.right[0]
    )
