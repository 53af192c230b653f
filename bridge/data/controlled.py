"""Recordings driven by known ql-k drivers: select their controlled pairs, check extraction.

``qlk-sumo record --drivers MODEL`` writes, beside the track file, ``controlled_pairs.csv``
(which cars the bridge drove, when, at which true levels) and ``controlled_steps.csv`` (the
controllers' own log: the grid state they acted on and the actions they chose, see
:mod:`bridge.sim.drivers`). This module reads them back:

* :func:`controlled_pair_search` replaces the pairing rule of :mod:`bridge.data.pairs` by
  the controlled pairs themselves: the interaction runs over the steps the bridge drove the
  pair (clipped to the recorded time), so extraction sees exactly what the controllers did.
  The merge time and the decision labels follow the same rule as for any recording (the
  merger's centre crossing into the target lane; the order at the last step). Controlled
  pairs whose merger did not cross inside that window are dropped, by reason.
* :func:`fidelity` compares an extraction with the controllers' log, step by step: the
  ground truth the round trip *game -> SUMO -> tracks -> extraction -> game* must reproduce.
  Actions are compared exactly and up to the game's equivalence: two actions of a car are
  equivalent in a state when they lead to the same successor whatever the other car does
  (a saturated speed, a lateral move of a car already in the target lane); equivalent
  actions have identical Q values and probabilities, so every likelihood is the same.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge.data.demos import read_table
from bridge.data.pairs import STEP_MS, MergePair, PairSearch, merge_time_ms
from bridge.data.tracks import RECORDING_SIDE_FILES
from qlk.games.merge import MergeGrid

__all__ = [
    "CONTROLLED_PAIRS_FILE",
    "CONTROLLED_STEPS_FILE",
    "Fidelity",
    "controlled_pair_search",
    "fidelity",
    "read_controlled",
    "write_fidelity",
]

CONTROLLED_PAIRS_FILE, CONTROLLED_STEPS_FILE = RECORDING_SIDE_FILES
_PAIR_COLUMNS = ("interaction_id", "merger_track_id", "target_track_id", "level_merger",
                 "level_target", "start_time", "n_steps")  # fmt: skip
_STEP_COLUMNS = ("interaction_id", "time", "state", "action_merger", "action_target", "on_grid")


def read_controlled(sources: list[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The controlled pairs and steps of every track file in ``sources``.

    Args:
        sources: track file paths (the readers' ``source`` column); each file's directory
            must hold :data:`CONTROLLED_PAIRS_FILE` and :data:`CONTROLLED_STEPS_FILE`.

    Returns:
        ``(pairs, steps)`` with a ``source`` column added (the track file they belong to).

    Raises:
        FileNotFoundError: a track file without them (names the directory).
        ValueError: an unreadable file or a missing column (names file and column).
    """
    pairs, steps = [], []
    for src in sorted(set(sources)):
        folder = Path(src).parent
        what = "--pairs controlled (record the tracks with `qlk-sumo record --drivers MODEL`)"
        p, s = folder / CONTROLLED_PAIRS_FILE, folder / CONTROLLED_STEPS_FILE
        pairs.append(read_table(p, _PAIR_COLUMNS, what=what).assign(source=src))
        steps.append(read_table(s, _STEP_COLUMNS, what=what).assign(source=src))
    if not pairs:
        return pd.DataFrame(columns=[*_PAIR_COLUMNS, "source"]), pd.DataFrame(
            columns=[*_STEP_COLUMNS, "source"]
        )
    return pd.concat(pairs, ignore_index=True), pd.concat(steps, ignore_index=True)


def controlled_pair_search(mapped: pd.DataFrame, pairs: pd.DataFrame) -> PairSearch:
    """The controlled pairs as merge pairs (module docstring).

    Args:
        mapped: :func:`bridge.data.pairs.map_to_merge_frame` output.
        pairs: :func:`read_controlled`'s pairs.

    Returns:
        The pairs (with their interaction windows) and the dropped ones by reason.
    """
    out: list[MergePair] = []
    dropped: Counter[str] = Counter()
    by_agent = {
        (str(src), str(tid)): g.sort_values("t_ms", kind="stable")
        for (src, tid), g in mapped.groupby(["source", "track_id"], sort=False)
    }
    for row in pairs.itertuples(index=False):
        src = str(row.source)
        m = by_agent.get((src, str(row.merger_track_id)))
        t = by_agent.get((src, str(row.target_track_id)))
        if m is None or t is None:
            dropped["a controlled car is not in the recorded tracks (warm-up)"] += 1
            continue
        start = int(round(float(row.start_time) * 1000.0))
        end = start + (int(row.n_steps) - 1) * STEP_MS
        first = max(int(m["t_ms"].min()), int(t["t_ms"].min()))
        last = min(int(m["t_ms"].max()), int(t["t_ms"].max()))
        start = max(start, int(math.ceil(first / STEP_MS)) * STEP_MS)
        end = min(end, (last // STEP_MS) * STEP_MS)
        if end - start < STEP_MS:
            dropped["fewer than two recorded steps"] += 1
            continue
        window = m[(m["t_ms"] >= start - STEP_MS) & (m["t_ms"] <= end)]
        t_m = merge_time_ms(window)
        if t_m is None or not start < int(math.ceil(t_m / STEP_MS)) * STEP_MS <= end:
            dropped["the merger did not cross into the target lane while controlled"] += 1
            continue
        s_end = (
            float(m.loc[m["t_ms"] == end, "s"].iloc[0]),
            float(t.loc[t["t_ms"] == end, "s"].iloc[0]),
        )
        out.append(
            MergePair(
                source=src,
                case_id=int(m["case_id"].iloc[0]),
                merger=str(row.merger_track_id),
                target=str(row.target_track_id),
                merge_ms=int(t_m),
                start_ms=start,
                merge_step_ms=int(math.ceil(t_m / STEP_MS)) * STEP_MS,
                end_ms=end,
                merger_ahead=s_end[0] > s_end[1],
            )
        )
    out.sort(key=lambda p: (p.source, p.case_id, p.merge_ms, p.merger))
    return PairSearch(tuple(out), len(pairs), dict(sorted(dropped.items())))


@dataclass(frozen=True)
class Fidelity:
    """Extraction against the controllers' own log (shares of steps, in [0, 1])."""

    pairs: int
    """Controlled pairs compared (those extracted)."""
    steps: int
    """Steps compared (grid states)."""
    transitions: int
    """Transitions compared (actions)."""
    state_match: float
    """Share of steps whose extracted (snapped) state is the controllers' state."""
    merger_action_match: float
    """Share of transitions whose extracted merger action is equivalent to the chosen one."""
    target_action_match: float
    """The same for the target-lane car."""
    merger_action_exact: float
    """Share of transitions whose extracted merger action is the chosen one itself."""
    target_action_exact: float
    """The same for the target-lane car."""
    on_grid: float
    """Share of the compared pairs' controlled transitions that were the game's."""
    coordinate_mismatch: dict[str, float]
    """Per coordinate ``x1, lat1, x2, v1, v2``: share of steps whose cell differs."""

    def row(self) -> dict[str, Any]:
        """The ``fidelity.csv`` row."""
        out: dict[str, Any] = {
            "pairs": self.pairs,
            "steps": self.steps,
            "transitions": self.transitions,
            "state_match": self.state_match,
            "merger_action_match": self.merger_action_match,
            "target_action_match": self.target_action_match,
            "merger_action_exact": self.merger_action_exact,
            "target_action_exact": self.target_action_exact,
            "on_grid": self.on_grid,
        }
        out.update({f"mismatch_{k}": v for k, v in self.coordinate_mismatch.items()})
        return out

    def summary(self) -> str:
        """One line for the command line."""
        return (
            f"fidelity on {self.pairs} controlled pairs ({self.steps} steps): state "
            f"{self.state_match:.4f}, merger action {self.merger_action_match:.4f}, target "
            f"action {self.target_action_match:.4f}, on grid {self.on_grid:.4f}"
        )


def _equivalent(grid: MergeGrid, state: int, a: int, b: int, car: int) -> bool:
    """Whether car ``car``'s actions ``a`` and ``b`` lead to the same successors in ``state``."""
    ns = grid.next_state[int(state)]
    if car == 1:
        return bool(np.array_equal(ns[int(a), :], ns[int(b), :]))
    return bool(np.array_equal(ns[:, int(a)], ns[:, int(b)]))


def fidelity(
    interactions: list[Any],
    pairs: pd.DataFrame,
    steps: pd.DataFrame,
    grid: MergeGrid,
) -> tuple[Fidelity, pd.DataFrame]:
    """Compare extracted interactions of controlled pairs with the controllers' log.

    Args:
        interactions: :func:`bridge.data.extract.extract_interactions` output built from
            :func:`controlled_pair_search`.
        pairs: :func:`read_controlled`'s pairs.
        steps: :func:`read_controlled`'s steps.
        grid: the grid of the extraction (the drivers' grid).

    Returns:
        ``(figures, per_interaction)``: the :class:`Fidelity` and one row per extracted
        interaction (its ``interaction_id``, the controlled pair's ``source`` and
        ``controlled_id``, true ``level_merger``/``level_target``, and its shares).

    Raises:
        ValueError: an interaction that is not a controlled pair.
    """
    key = {
        (str(r.source), str(r.merger_track_id), str(r.target_track_id)): r
        for r in pairs.itertuples(index=False)
    }
    by_pair = {(str(s), str(i)): g.set_index("time") for (s, i), g in steps.groupby(
        ["source", "interaction_id"], sort=False)}  # fmt: skip
    n_steps = n_match = n_trans = 0
    act_eq = [0, 0]
    act_ex = [0, 0]
    coord = np.zeros(5)
    on_grid: list[float] = []
    rows = []
    for it in interactions:
        p = it.pair
        ctrl = key.get((p.source, p.merger, p.target))
        if ctrl is None:
            raise ValueError(f"interaction {it.interaction_id}: not a controlled pair")
        log = by_pair[(p.source, str(ctrl.interaction_id))]
        times = np.round(it.trajectory["time"].to_numpy(dtype=float), 6)
        logged = log.reindex(times)
        observed = it.trajectory["observed"].to_numpy(dtype=np.int64)
        truth = logged["state"].to_numpy(dtype=float)
        ok = np.isfinite(truth)
        st_match = observed[ok] == truth[ok].astype(np.int64)
        a = np.stack(grid.cells(observed[ok]), axis=1)
        b = np.stack(grid.cells(truth[ok].astype(np.int64)), axis=1)
        coord += (a != b).sum(axis=0)
        n_steps += int(ok.sum())
        n_match += int(st_match.sum())
        n_t, row_ex, row_eq = _action_matches(grid, it.demonstration, logged, ok)
        for car in (0, 1):
            act_ex[car] += row_ex[car]
            act_eq[car] += row_eq[car]
        n_trans += n_t
        g = pd.to_numeric(log["on_grid"], errors="coerce").dropna()
        on_grid.extend(g.tolist())
        rows.append(
            {
                "interaction_id": it.interaction_id,
                "source": p.source,
                "controlled_id": str(ctrl.interaction_id),
                "level_merger": int(ctrl.level_merger),
                "level_target": int(ctrl.level_target),
                "state_match": float(st_match.mean()) if st_match.size else float("nan"),
                "merger_action_match": row_eq[0] / n_t if n_t else float("nan"),
                "target_action_match": row_eq[1] / n_t if n_t else float("nan"),
                "on_grid": float(g.mean()) if len(g) else float("nan"),
            }
        )

    fig = _figures(len(rows), n_steps, n_trans, n_match, act_eq, act_ex, on_grid, coord)
    return fig, pd.DataFrame(rows)


def _action_matches(
    grid: MergeGrid, demo: Any, logged: pd.DataFrame, ok: np.ndarray
) -> tuple[int, list[int], list[int]]:
    """Steps compared, exact and equivalent action matches of each car of one interaction.

    A step counts where the controllers' log has it (``ok``) and both cars were commanded.
    """
    exact, equivalent = [0, 0], [0, 0]
    n_t = 0
    for t in range(demo.n_steps):
        if not ok[t]:
            continue
        s = int(demo.states[t])
        chosen = (int(logged["action_merger"].iloc[t]), int(logged["action_target"].iloc[t]))
        if min(chosen) < 0:
            continue
        n_t += 1
        for car in (1, 2):
            got = int(demo.actions[t, car - 1])
            exact[car - 1] += int(got == chosen[car - 1])
            equivalent[car - 1] += int(_equivalent(grid, s, got, chosen[car - 1], car))
    return n_t, exact, equivalent


def _figures(
    n_pairs: int,
    n_steps: int,
    n_trans: int,
    n_match: int,
    act_eq: list[int],
    act_ex: list[int],
    on_grid: list[float],
    coord: np.ndarray,
) -> Fidelity:
    """The :class:`Fidelity` of the counts over every interaction."""

    def share(k: int, n: int) -> float:
        return k / n if n else 0.0

    return Fidelity(
        pairs=n_pairs,
        steps=n_steps,
        transitions=n_trans,
        state_match=share(n_match, n_steps),
        merger_action_match=share(act_eq[0], n_trans),
        target_action_match=share(act_eq[1], n_trans),
        merger_action_exact=share(act_ex[0], n_trans),
        target_action_exact=share(act_ex[1], n_trans),
        on_grid=float(np.mean(on_grid)) if on_grid else 0.0,
        coordinate_mismatch={
            c: share(int(v), n_steps) for c, v in zip(("x1", "lat1", "x2", "v1", "v2"), coord)
        },
    )


def write_fidelity(
    out_dir: Path, interactions: list[Any], controlled: tuple[pd.DataFrame, pd.DataFrame],
    grid: MergeGrid,
) -> tuple[Fidelity, tuple[Path, Path]]:
    """Compare with the controllers' log (:func:`fidelity`) and write the two tables.

    Writes ``controlled_pairs.csv`` (per extracted interaction: its controlled pair, true
    levels and shares) and ``fidelity.csv`` (one row, :meth:`Fidelity.row`) into ``out_dir``.

    Returns:
        The figures and the two paths.
    """
    from qlk.atomic import write_atomic
    from qlk.tables import frame_csv

    fig, per_pair = fidelity(interactions, controlled[0], controlled[1], grid)
    out = Path(out_dir)
    paths = (
        write_atomic(out / "controlled_pairs.csv", frame_csv(per_pair)),
        write_atomic(out / "fidelity.csv", frame_csv(pd.DataFrame([fig.row()]))),
    )
    return fig, paths
