"""SUMO's surrogate safety measures of a run (its SSM device): ``ssm.csv`` and ``ssm_pairs.csv``.

Every vehicle of a run carries SUMO's SSM device (:func:`ssm_args`): for each *conflict*
(an encounter of two vehicles within :data:`SSM_RANGE` in which a measure passed its
logging threshold, :data:`SSM_THRESHOLDS`) it writes the minimum time to collision (TTC
[s]: the gap between the leader's rear and the follower's front over the closing speed,
speeds held constant), the maximum deceleration rate to avoid a crash (DRAC [m/s^2]: the
closing speed squared over twice the gap) and the post-encroachment time (PET [s]: the
time between the first vehicle leaving a junction's conflict area and the second entering
it; SUMO computes it at junction conflict areas only, so a merge by a lane change, as at a
lane drop, has none). Both vehicles carry a device, so SUMO writes each conflict twice
(once per ego); :func:`read_ssm_log` makes them one.

``ssm.csv`` (:data:`SSM_COLUMNS`) has one row per conflict: the two cars (``ego``: the
follower where the device says which), ``begin``/``end`` [s], each measure's extreme value
with its time [s] and place (the merge frame's ``s`` and ``lat`` [m], via the run's frame),
the device's encounter type code, and ``pair_car`` (1 if a controlled car of the run is in
it), ``interaction_id`` (the pair(s) its controlled cars belong to) and ``pair_conflict`` (1
if its two cars are one pair's merger and target).

``ssm_pairs.csv`` (:data:`PAIR_COLUMNS`) has one row per interaction: over the conflicts of
its two cars whose extreme lies within the interaction's control (``start_time`` to
``end_time`` of ``steps.csv``'s clock; the device's times are one step earlier for the same
state, :data:`DEVICE_LAG`), the number of conflicts, the minimum TTC (``inf``: no closing encounter
below the TTC threshold), the minimum TTC between the two pair cars, the maximum DRAC
(0: none above its threshold), the minimum device PET (empty: none) and ``merge_pet``
(ours, :func:`merge_pet`: the PET at the point where the merger's front crosses into the
target lane, empty if it does not within the control).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "PAIR_COLUMNS",
    "SSM_COLUMNS",
    "SSM_FILES",
    "SSM_MEASURES",
    "SSM_RANGE",
    "SSM_THRESHOLDS",
    "merge_pet",
    "pair_measures",
    "read_ssm_log",
    "ssm_args",
    "ssm_rows",
]

SSM_MEASURES = ("TTC", "DRAC", "PET")
"""The measures the device logs (``--device.ssm.measures``)."""
SSM_THRESHOLDS = (100.0, 3.0, 10.0)
"""Logging thresholds of :data:`SSM_MEASURES`: TTC below 100 s (every closing encounter
in range, so that an interaction's minimum TTC is known, not only whether it is below 3 s),
DRAC above 3 m/s^2 and PET below 10 s."""
SSM_RANGE = 50.0
"""[m] The device's detection range (SUMO's default)."""
SSM_FILES = ("ssm.csv", "ssm_pairs.csv")
"""The tables a run with the device writes besides its logs."""
SSM_COLUMNS: tuple[str, ...] = (
    "run_id", "conflict", "ego", "foe", "begin", "end", "ttc_min", "ttc_time", "ttc_s",
    "ttc_lat", "ttc_type", "drac_max", "drac_time", "drac_s", "pet", "pet_time", "pet_s",
    "pair_car", "interaction_id", "pair_conflict",
)  # fmt: skip
PAIR_COLUMNS: tuple[str, ...] = (
    "run_id", "interaction_id", "merger_id", "target_id", "start_time", "end_time",
    "conflicts", "ttc_min", "ttc_min_pair", "drac_max", "pet_min", "merge_pet", "merge_s",
)  # fmt: skip
_ELEMENTS = (("minTTC", "ttc", "ttc_min"), ("maxDRAC", "drac", "drac_max"),
             ("PET", "pet", "pet"))
_FOLLOWER_TYPES = {"2", "7", "11"}  # the device's codes for an ego that follows the foe


def ssm_args(xml: Path) -> list[str]:
    """SUMO options that equip every vehicle with the SSM device, writing to ``xml``.

    ``xml`` is made absolute: SUMO reads a relative output path against its configuration
    file's folder.
    """
    return [
        "--device.ssm.probability", "1",
        "--device.ssm.measures", " ".join(SSM_MEASURES),
        "--device.ssm.thresholds", " ".join(f"{t:g}" for t in SSM_THRESHOLDS),
        "--device.ssm.range", f"{SSM_RANGE:g}",
        "--device.ssm.trajectories", "false",
        "--device.ssm.file", str(Path(xml).resolve()),
    ]  # fmt: skip


def _value(el: ET.Element | None, key: str) -> float | None:
    text = None if el is None else el.get(key)
    if text is None or text == "NA":
        return None
    return float(text)


def _place(el: ET.Element | None, frame: Any) -> tuple[float | None, float | None]:
    text = None if el is None else el.get("position")
    if text is None or text == "NA":
        return None, None
    x, y = (float(v) for v in text.split(",")[:2])
    s, lat, _ = frame.to_merge_frame(x, y)
    return float(s), float(lat)


def read_ssm_log(path: str | Path, frame: Any) -> list[dict[str, Any]]:
    """The conflicts of an SSM device log, one per pair of cars and episode.

    Both cars carry a device, so SUMO writes an episode once per ego, and the two records
    need not begin or end at the same step (each device opens and closes its encounter on
    its own scan): records of the same two cars whose times overlap are one conflict, with
    the earliest begin, the latest end and each measure's extreme.

    Args:
        path: the device's XML output (``--device.ssm.file``).
        frame: the merge frame (``to_merge_frame(x, y) -> (s, lat, lane)``) for the places;
            a sequence of frames (several merges) uses the first.

    Returns:
        Dicts with the :data:`SSM_COLUMNS` of the device (``None``: no value), by begin.
    """
    if isinstance(frame, Sequence):
        frame = frame[0]
    records: dict[frozenset[str], list[dict[str, Any]]] = {}
    for c in ET.parse(path).getroot().iter("conflict"):
        ego, foe = str(c.get("ego")), str(c.get("foe"))
        row: dict[str, Any] = {"ego": ego, "foe": foe, "begin": float(c.get("begin", "nan")),
                               "end": float(c.get("end", "nan"))}  # fmt: skip
        for tag, key, value in _ELEMENTS:
            el = c.find(tag)
            row[value] = _value(el, "value")
            row[f"{key}_time"] = _value(el, "time")
            row[f"{key}_s"], row[f"{key}_lat"] = _place(el, frame)
            row[f"{key}_type"] = None if el is None else el.get("type")
        records.setdefault(frozenset((ego, foe)), []).append(row)
    out = []
    for rows in records.values():
        rows.sort(key=lambda r: (r["begin"], r["end"]))
        current = rows[0]
        for r in rows[1:]:
            if r["begin"] <= current["end"]:
                current = _merged(current, r)
            else:
                out.append(current)
                current = r
        out.append(current)
    return sorted(out, key=lambda r: (r["begin"], r["ego"], r["foe"]))


def _merged(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """One conflict of two overlapping records of the same two cars (the follower as ego)."""
    first = b if str(b["ttc_type"]) in _FOLLOWER_TYPES and a["ego"] != b["ego"] else a
    out = {**first, "begin": min(a["begin"], b["begin"]), "end": max(a["end"], b["end"])}
    for key, value, sign in (("ttc", "ttc_min", 1.0), ("drac", "drac_max", -1.0),
                             ("pet", "pet", 1.0)):  # fmt: skip
        best = min((a, b), key=lambda r: math.inf if r[value] is None else sign * r[value])
        for k in (value, f"{key}_time", f"{key}_s", f"{key}_lat", f"{key}_type"):
            out[k] = best[k]
    return out


def _window(d: dict[str, Any], dt: float) -> tuple[float, float]:
    t0 = float(d["start_time"])
    return t0, t0 + int(d["n_steps"]) * dt


DEVICE_LAG = 1
"""Steps by which the device's times precede ours for the same state: it labels a state
with the time its SUMO step began, ``steps.csv`` with the time it ended (measured, 1.28)."""


def ssm_rows(
    conflicts: Sequence[dict[str, Any]],
    interactions: Sequence[dict[str, Any]],
    run_id: str,
) -> list[dict[str, Any]]:
    """The ``ssm.csv`` rows (:data:`SSM_COLUMNS`; missing values empty) of a run's conflicts."""
    owner = {d[k]: str(d["interaction_id"]) for d in interactions
             for k in ("merger_id", "target_id")}  # fmt: skip
    pairs = {frozenset((d["merger_id"], d["target_id"])) for d in interactions}
    rows = []
    for j, c in enumerate(conflicts):
        ids = sorted({owner[v] for v in (c["ego"], c["foe"]) if v in owner})
        row = {**c, "run_id": run_id, "conflict": j, "pair_car": int(bool(ids)),
               "interaction_id": ";".join(ids),
               "pair_conflict": int(frozenset((c["ego"], c["foe"])) in pairs)}  # fmt: skip
        rows.append({k: ("" if row.get(k) is None else row[k]) for k in SSM_COLUMNS})
    return rows


def _inside(t: float | None, lo: float, hi: float) -> bool:
    return t is not None and lo <= t <= hi


def pair_measures(
    conflicts: Sequence[dict[str, Any]],
    interactions: Sequence[dict[str, Any]],
    step_rows: Sequence[Sequence[Any]],
    columns: Sequence[str],
    *,
    run_id: str,
    dt: float,
    lane_width: float,
) -> list[dict[str, Any]]:
    """The ``ssm_pairs.csv`` rows of a run (module doc; :data:`PAIR_COLUMNS`).

    Args:
        conflicts: :func:`read_ssm_log` of the run.
        interactions: the run's ``interactions.csv`` rows (with ``merger_length`` and
            ``target_length`` [m] for :func:`merge_pet`; 5 m where missing).
        step_rows: the run's ``steps.csv`` rows, in ``columns`` order.
        columns: ``steps.csv``'s columns.
        run_id: the run's id.
        dt: the step length [s].
        lane_width: the target-lane centre's ``lat`` [m] (the game's lane width).
    """
    col = {c: j for j, c in enumerate(columns)}
    tracks: dict[tuple[str, str], list[tuple[float, float, float, float]]] = {}
    for r in step_rows:
        if r[col["role"]] in ("merger", "target"):
            tracks.setdefault((str(r[col["interaction_id"]]), str(r[col["role"]])), []).append(
                (float(r[col["time"]]), float(r[col["s"]]), float(r[col["lat"]]),
                 float(r[col["speed"]])))  # fmt: skip
    out = []
    for d in interactions:
        lo, hi = _window(d, dt)
        lo_dev, hi_dev = lo - DEVICE_LAG * dt, hi - DEVICE_LAG * dt  # the device's clock
        cars = {d["merger_id"], d["target_id"]}
        mine = [c for c in conflicts if {c["ego"], c["foe"]} & cars]
        ttc = [c for c in mine
               if c["ttc_min"] is not None and _inside(c["ttc_time"], lo_dev, hi_dev)]
        drac = [c["drac_max"] for c in mine if c["drac_max"] is not None
                and _inside(c["drac_time"], lo_dev, hi_dev)]  # fmt: skip
        pet = [c["pet"] for c in mine
               if c["pet"] is not None and _inside(c["pet_time"], lo_dev, hi_dev)]
        seen = {id(c) for c in ttc} | {id(c) for c in mine
                                        if _inside(c["drac_time"], lo_dev, hi_dev)
                                        or _inside(c["pet_time"], lo_dev, hi_dev)}  # fmt: skip
        iid = str(d["interaction_id"])
        merged = merge_pet(tracks.get((iid, "merger"), []), tracks.get((iid, "target"), []),
                           lane_width=lane_width,
                           merger_length=float(d.get("merger_length", 5.0)),
                           target_length=float(d.get("target_length", 5.0)))  # fmt: skip
        out.append({
            "run_id": run_id, "interaction_id": iid, "merger_id": d["merger_id"],
            "target_id": d["target_id"], "start_time": lo, "end_time": hi,
            "conflicts": len(seen),
            "ttc_min": min((c["ttc_min"] for c in ttc), default=math.inf),
            "ttc_min_pair": min((c["ttc_min"] for c in ttc if {c["ego"], c["foe"]} == cars),
                                default=math.inf),
            "drac_max": max(drac, default=0.0), "pet_min": min(pet, default=""),
            "merge_pet": "" if merged is None else merged[0],
            "merge_s": "" if merged is None else merged[1],
        })  # fmt: skip
    return out


def _crossing(track: Sequence[tuple[float, float, float, float]], level: float) -> float:
    """When a car's ``s`` first reaches ``level`` [s].

    Interpolated between its rows, or extrapolated at its speed before the first row or
    after the last (``inf``: standing).
    """
    t0, s0, _, v0 = track[0]
    if s0 >= level:
        return t0 - (s0 - level) / v0 if v0 > 0 else -math.inf
    for (ta, sa, _, _), (tb, sb, _, _) in zip(track, track[1:], strict=False):
        if sb >= level:
            return ta + (tb - ta) * (level - sa) / (sb - sa)
    t1, s1, _, v1 = track[-1]
    return t1 + (level - s1) / v1 if v1 > 0 else math.inf


def merge_pet(
    merger: Sequence[tuple[float, float, float, float]],
    target: Sequence[tuple[float, float, float, float]],
    *,
    lane_width: float,
    merger_length: float,
    target_length: float,
) -> tuple[float, float] | None:
    """The post-encroachment time at the merge point, and the point's ``s`` [m].

    The merge point is where the merger's front-bumper centre crosses the lane line
    (``lat = lane_width / 2``; interpolated between steps). PET is the time from the first
    car's rear passing that point to the second car's front reaching it (0 if the second
    arrives before the first has left), from the logged rows, extrapolated at constant
    speed beyond them.

    Args:
        merger: the merger's ``(time, s, lat, speed)`` rows, in time order.
        target: the target car's rows, at the same times.
        lane_width: the target-lane centre's ``lat`` [m].
        merger_length: [m].
        target_length: [m].

    Returns:
        ``(pet [s], s [m])``, or ``None`` if the merger does not cross the line in its rows.
    """
    line = lane_width / 2
    k = next((j for j, r in enumerate(merger) if r[2] >= line), None)
    if k is None or not target:
        return None
    if k == 0:
        t_star, s_star = merger[0][0], merger[0][1]
    else:
        (ta, sa, la, _), (tb, sb, lb, _) = merger[k - 1], merger[k]
        f = (line - la) / (lb - la) if lb != la else 1.0
        t_star, s_star = ta + f * (tb - ta), sa + f * (sb - sa)
    g_s = _interp_s(target, t_star)
    if g_s >= s_star:  # the target is at or past the point: it passes first
        leave = _crossing(target, s_star + target_length)
        arrive = t_star
    else:
        leave = _crossing(merger, s_star + merger_length)
        arrive = _crossing(target, s_star)
    return max(arrive - leave, 0.0), s_star


def _interp_s(track: Sequence[tuple[float, float, float, float]], t: float) -> float:
    for (ta, sa, _, _), (tb, sb, _, _) in zip(track, track[1:], strict=False):
        if ta <= t <= tb:
            return sa + (sb - sa) * ((t - ta) / (tb - ta) if tb > ta else 0.0)
    t0, s0, _, v0 = track[0] if t < track[0][0] else track[-1]
    return s0 + v0 * (t - t0)
