"""Recorded interactions (an extraction directory of ``bridge.data``) as replay pairs.

Reads ``interactions.csv`` / ``trajectories.csv`` / ``extract.json`` with
``bridge.data.demos.load_interactions`` and turns each interaction into a
:class:`~bridge.sim.engine.PairSpec`: both cars' recorded initial state (front bumper
``s``, ``lat``, speed ``v`` mapped to network x/y by the merge frame), the recorded
trajectory, the grid demonstration and the decision labels.

If the extraction's grid (``extract.json``) differs from the model's grid, the recorded
continuous trajectory is re-encoded on the model's grid (states only; no actions, so the
replay levels then come from the model's training posteriors).

Insertion times keep the recorded timing but never overlap: pair ``j`` is inserted at
``max(warmup + t0_j - min t0, end of pair j-1 + gap)`` (:func:`schedule`).

History and future: with ``history_steps = h`` a pair is inserted at its recorded state at
step ``h`` and its :attr:`~bridge.sim.engine.PairSpec.record` holds steps ``0..h`` only (the
history), so no model can read the future it is scored on; ``future_visible`` keeps the
whole record in it, for the rules that are defined by the future (the ``fixed`` levels, the
LF follower of the recorded trajectory).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bridge.sim.engine._merge_pairs import PairSpec, pair_spec

__all__ = ["load_recorded_pairs", "recorded_tracks", "schedule"]

_LABELS = {"merge-ahead": "merge_ahead", "merge-behind": "merge_behind", "yield": "yield",
           "not-yield": "not_yield"}  # fmt: skip


def recorded_tracks(
    directory: str | Path, *, split: str | None = "test"
) -> dict[str, dict[str, Any]]:
    """Recorded merge-frame trajectories by interaction id (for analysis).

    Returns:
        ``{id: {"s1", "lat1", "v1", "s2", "lat2", "v2": arrays [T + 1], "states": [T + 1],
        "actions": [T, 2], "merger_decision", "target_decision": str}}``.
    """
    from bridge.data.demos import load_interactions

    out: dict[str, dict[str, Any]] = {}
    for inter in load_interactions(directory, split=split):
        g = inter.trajectory
        c1 = g[g["car"] == 1].sort_values("step")
        c2 = g[g["car"] == 2].sort_values("step")
        rec: dict[str, Any] = {}
        for k, c in ((1, c1), (2, c2)):
            for col in ("s", "lat", "v"):
                rec[f"{col}{k}"] = c[col].to_numpy(dtype=np.float64)
        rec["time"] = c1["time"].to_numpy(dtype=np.float64)
        rec["states"] = inter.demonstration.states
        rec["actions"] = inter.demonstration.actions
        rec["merger_decision"] = _LABELS.get(str(inter.info.get("car1_decision")), "")
        rec["target_decision"] = _LABELS.get(str(inter.info.get("car2_decision")), "")
        out[str(inter.interaction_id)] = rec
    return out


def schedule(
    starts: Sequence[float], lengths: Sequence[int], *, warmup: float, step: float,
    gap: float = 10.0,
) -> list[float]:
    """Non-overlapping insertion times [s] on the step grid (see the module doc).

    Args:
        starts: recorded start times [s], in insertion order (sorted).
        lengths: steps each pair may be controlled.
        warmup: time before the first pair [s].
        step: step length [s].
        gap: least time between the end of one pair and the next insertion [s].
    """
    if not starts:
        return []
    t_min = min(starts)
    out: list[float] = []
    free = 0.0
    for t0, n in zip(starts, lengths):
        t = max(warmup + t0 - t_min, free)
        t = math.ceil(t / step - 1e-9) * step
        out.append(t)
        free = t + n * step + gap
    return out


def load_recorded_pairs(
    directory: str | Path,
    frame: Any,
    merge: Any,
    *,
    split: str | None = "test",
    extra_steps: int = 10,
    warmup: float = 60.0,
    history_steps: int = 0,
    future_visible: bool = False,
) -> list[PairSpec]:
    """Replay pairs of an extraction directory, scheduled for insertion.

    Args:
        directory: the extraction directory.
        frame: the scenario's merge frame (``from_merge_frame``).
        merge: the model's merge game.
        split: which split to replay (``None``: all).
        extra_steps: control steps beyond the recorded length.
        warmup: background-traffic time before the first pair [s].
        history_steps: steps of each interaction given as history (module doc).
        future_visible: keep the recorded future in the pairs' records (module doc).

    Raises:
        FileNotFoundError, ValueError: from reading the directory (file and line named), no
            interaction in the split, or an interaction not longer than the history.
    """
    from bridge.data.demos import load_merge_config

    recs = recorded_tracks(directory, split=split)
    if not recs:
        raise ValueError(f"{directory}: no interaction in split {split!r}")
    same_grid = load_merge_config(directory) == merge.config
    items = sorted(recs.items(), key=lambda kv: (float(kv[1]["time"][0]), int(kv[0])))
    specs: list[PairSpec] = []
    h = int(history_steps)
    for iid, r in items:
        n_rec = len(r["s1"]) - 1
        if h >= n_rec:
            raise ValueError(
                f"history: {h * merge.config.step:g} s is not shorter than interaction {iid} of "
                f"{directory} ({n_rec * merge.config.step:g} s)"
            )
        states: np.ndarray | None = r["states"]
        actions: np.ndarray | None = r["actions"]
        if not same_grid:
            enc, _ = merge.grid.encode(r["s1"], r["lat1"], r["s2"], r["v1"], r["v2"])
            states, actions = np.asarray(enc, dtype=np.int64), None
        labels = {"merger_decision": r["merger_decision"], "target_decision": r["target_decision"]}
        specs.append(
            pair_spec(
                iid, frame, s1=r["s1"], lat1=r["lat1"], v1=r["v1"], s2=r["s2"], lat2=r["lat2"],
                v2=r["v2"], start_time=0.0, states=states, actions=actions, labels=labels,
                max_steps=n_rec - h + extra_steps, start=h,
                visible=None if future_visible else h,
            )  # fmt: skip
        )
    times = schedule(
        [float(r["time"][h]) for _, r in items], [s.max_steps for s in specs],
        warmup=warmup, step=merge.config.step,
    )  # fmt: skip
    return [dataclasses.replace(s, start_time=t) for s, t in zip(specs, times)]
