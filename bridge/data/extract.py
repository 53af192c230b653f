"""Merge-pair demonstrations of the merge game from track data.

Pipeline (:func:`extract_interactions`): map the tracks to the merge frame and find merge
pairs (:mod:`bridge.data.pairs`), resample each pair to the game's 0.5 s steps, snap it to
the grid of :class:`qlk.games.merge.MergeGrid`, infer the actions, and build a
:class:`qlk.Demonstration` that is consistent with the game's transition table.

Snapping (:func:`snap_pair`) is :mod:`bridge.mapping`'s, the same rule the co-simulation's
controller observes with: per car and step the front bumper's ``s`` to its nearest position
cell, car 1's front-bumper ``lat`` to its nearest lateral cell, each clipped to the grid; the
speed level is the cell displacement over the step (the game's own speed), at the
interaction's first step the level nearest to the measured speed ``hypot(vx, vy)``. The
error in ``x`` is 0 for a car beyond the exit cell (it has left the grid, which is what the
cell says).

Each observed transition is checked with ``MergeGrid.infer_action``: the *exact share* is
the fraction of steps whose inferred action reproduces the next snapped state. Where none
does, the demonstration follows the grid path nearest to the snapped observation:
``MergeGrid.track`` on the snapped cells' values, which takes at every step the joint action
whose successor is nearest (cell units, summed over the five coordinates) to the next
snapped state -- the exact action whenever one exists, so exact stretches are copied
unchanged, and after a miss the path rejoins the observation as soon as it is reachable.
Every demonstration is therefore consistent with ``next_state`` by construction (and is
checked with ``qlk.validate_demonstration``); the *on-path share* says how many of its
states equal the snapped observation. A demonstration ends at its first terminal state.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from bridge.data.pairs import (
    STEP_MS,
    MergePair,
    PairingConfig,
    PairSearch,
    find_merge_pairs,
    map_to_merge_frame,
)
from bridge.mapping import GridMap
from qlk.demonstration import Demonstration, validate_demonstration
from qlk.games.merge import MergeConfig, MergeGame, MergeGrid, make_merge_game

__all__ = [
    "SPLITS",
    "ExtractionReport",
    "Interaction",
    "extract_interactions",
    "grid_fit",
    "grid_fit_warnings",
    "SplitSize",
    "pairing_for_grid",
    "parse_split_size",
    "snap_pair",
    "split_interactions",
    "split_sizes",
]

SPLITS: tuple[str, ...] = ("train", "test", "spare")
_COORDS = ("x1", "lat1", "x2", "v1", "v2")


@dataclass(frozen=True)
class Interaction:
    """One merge pair as a demonstration of the merge game, with its continuous trajectory."""

    interaction_id: int
    """Index of the interaction in the extraction (0, 1, ...)."""
    pair: MergePair
    """Cars, roles, times and labels."""
    demonstration: Demonstration
    """The grid demonstration (agents car1 = merger, car2 = target)."""
    trajectory: pd.DataFrame = field(repr=False)
    """Per step ``t`` of the demonstration: time [s] and, per car k in (1, 2), ``x{k}``,
    ``y{k}`` (dataset frame, centre) [m], ``s{k}`` (front bumper) [m], ``lat{k}`` [m],
    ``v{k}`` [m/s], ``a{k}`` [m/s^2], ``lane{k}``; the snapped observation ``observed``,
    ``exact`` (the step's observed transition is reproducible) and ``on_path``."""
    snap_error: np.ndarray = field(repr=False)
    """Snapping error ``[T + 1, 5]`` per coordinate (x1, lat1, x2 [m], v1, v2 [m/s])."""
    split: str = "spare"
    """``train``, ``test`` or ``spare``."""

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(f"split: expected one of {SPLITS}, got {self.split!r}")
        n = self.demonstration.n_steps + 1
        if len(self.trajectory) != n or self.snap_error.shape != (n, 5):
            raise ValueError("trajectory/snap_error: expected one row per demonstration state")


@dataclass(frozen=True)
class ExtractionReport:
    """Figures of one extraction."""

    mergers: int
    """Vehicles that merged from the ending into the target lane."""
    pairs_found: int
    """Merge pairs found by the pairing rule."""
    interactions: int
    """Pairs turned into demonstrations (with at least one transition)."""
    dropped: dict[str, int]
    """Mergers or pairs dropped, by reason."""
    steps: int
    """Transitions over all demonstrations."""
    exact_share: float
    """Share of observed transitions reproduced exactly by an inferred action."""
    on_path_share: float
    """Share of demonstration states equal to the snapped observation."""
    snap_error_cells: tuple[float, float, float, float, float]
    """Mean snapping error per coordinate (x1, lat1, x2, v1, v2) in grid cells."""
    miss_reasons: dict[str, int]
    """Non-reproducible transitions by cause (a transition may have several)."""
    decisions: dict[str, int]
    """Interactions per merger decision (``merge-ahead``/``merge-behind``)."""
    splits: dict[str, int]
    """Interactions per split."""
    grid_fit: dict[str, float] = field(default_factory=dict)
    """How well the grid holds the data: per coordinate ``x1, lat1, x2, v1, v2`` the share
    of the interactions' samples within a quarter of a step of a grid value
    (``near_<c>``; about 0.5 for values spread evenly over the cells), and the median
    measured speed in speed steps (``median_speed_steps``: below 1 most of the motion is
    between the standing level and the first moving level)."""
    warnings: tuple[str, ...] = ()
    """What the grid cannot hold (:func:`grid_fit_warnings`)."""

    def __post_init__(self) -> None:
        for f in ("mergers", "pairs_found", "interactions", "steps"):
            if int(getattr(self, f)) < 0:
                raise ValueError(f"{f}: expected >= 0, got {getattr(self, f)}")
        for f in ("exact_share", "on_path_share"):
            if not 0.0 <= float(getattr(self, f)) <= 1.0:
                raise ValueError(f"{f}: expected a share in [0, 1], got {getattr(self, f)}")
        if len(self.snap_error_cells) != 5 or min(self.snap_error_cells) < 0:
            raise ValueError("snap_error_cells: expected 5 non-negative values")

    @property
    def snap_error_mean(self) -> float:
        """Mean snapping error over the five coordinates, in grid cells."""
        return float(np.mean(self.snap_error_cells))

    def summary(self) -> str:
        """A few lines for the command line."""
        err = ", ".join(f"{c} {e:.3f}" for c, e in zip(_COORDS, self.snap_error_cells))
        return "\n".join(
            [
                f"extract: {self.mergers} mergers, {self.pairs_found} pairs, "
                f"{self.interactions} interactions, {self.steps} steps",
                f"  splits: {self.splits}; decisions: {self.decisions}",
                f"  exact share {self.exact_share:.4f}; on-path share {self.on_path_share:.4f}",
                f"  mean snapping error {self.snap_error_mean:.3f} cells ({err})",
                f"  misses by cause: {self.miss_reasons}; dropped: {self.dropped}",
                *(
                    [
                        "  grid fit (share within 1/4 step of a grid value): "
                        + ", ".join(
                            f"{c} {self.grid_fit[f'near_{c}']:.2f}"
                            for c in (*_COORDS, "lat2")
                            if f"near_{c}" in self.grid_fit
                        )
                    ]
                    if self.grid_fit
                    else []
                ),
                *(f"  warning: {w}" for w in self.warnings),
            ]
        )


def grid_fit(interactions: list[Interaction], grid: MergeGrid,
             lane_spacing: float | None = None) -> dict[str, float]:  # fmt: skip
    """:attr:`ExtractionReport.grid_fit` of the interactions' continuous samples.

    ``lane_spacing`` [m]: the merge's (:attr:`bridge.mapping.GridMap.lane_spacing`).
    """
    if not interactions:
        return {}
    tr = pd.concat([i.trajectory for i in interactions], ignore_index=True)
    cols = [tr[c].to_numpy(dtype=float) for c in ("s1", "lat1", "s2", "v1", "v2")]
    gm = GridMap(grid, lane_spacing)
    off = np.abs(gm.offsets(*cols))  # [n, 5] in steps
    out = {f"near_{c}": float(np.mean(off[:, k] <= 0.25)) for k, c in enumerate(_COORDS)}
    # car 2 is on its lane's centre in the game: the share within a quarter lateral cell
    lat2 = np.abs(gm.target_offset(tr["lat2"].to_numpy(dtype=float)))
    out["near_lat2"] = float(np.mean(lat2 <= 0.25))
    cfg = grid.config
    speeds = np.concatenate([cols[3] / cfg.dv1, cols[4] / cfg.dv2])
    out["median_speed_steps"] = float(np.median(speeds))
    return out


def grid_fit_warnings(fit: dict[str, float], config: MergeConfig) -> tuple[str, ...]:
    """Warnings when the grid is too coarse for the data (empty if it fits)."""
    out = []
    med = fit.get("median_speed_steps")
    if med is not None and med < 1.0:
        out.append(
            f"the median speed is {med:.2f} speed steps ({config.dv1:g} m/s each): most of the "
            "motion lies between standing and the first moving level; use a finer grid "
            "(more speed levels, experiment.grid n_v1/n_v2 or --merge-config)"
        )
    for c in ("v1", "v2"):
        near = fit.get(f"near_{c}")
        if near is not None and near < 0.5:
            out.append(
                f"only {near:.0%} of the {c} samples lie within a quarter step of a speed "
                "level: the speeds are snapped by more than the grid resolves"
            )
    return tuple(out)


def pairing_for_grid(config: MergeConfig, **overrides: Any) -> PairingConfig:
    """A :class:`PairingConfig` whose grid range is that of ``config`` (car 1's and 2's)."""
    kw: dict[str, Any] = dict(
        x_min=max(config.x1_min, config.x2_min), x_max=min(config.x1_max, config.x2_max)
    )
    kw.update(overrides)
    return PairingConfig(**kw)


def snap_pair(
    grid: MergeGrid,
    x1: np.ndarray,
    lat1: np.ndarray,
    x2: np.ndarray,
    v1: np.ndarray,
    v2: np.ndarray,
    lane_spacing: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Snap a continuous pair trajectory to grid cells: :meth:`bridge.mapping.GridMap.encode_track`.

    Args:
        grid: the merge grid.
        x1: car 1 front-bumper ``s`` per step ``[T + 1]`` [m].
        lat1: car 1 front-bumper lateral offset per step ``[T + 1]`` [m].
        x2: car 2 front-bumper ``s`` per step ``[T + 1]`` [m].
        v1: car 1 measured speed per step ``[T + 1]`` [m/s].
        v2: car 2 measured speed per step ``[T + 1]`` [m/s].
        lane_spacing: the merge's lane spacing [m] (:class:`bridge.mapping.GridMap`).

    Returns:
        ``(states[T + 1], cells[T + 1, 5], snap_error[T + 1, 5])``: snapped states, their
        cells ``(c1, y1, c2, j1, j2)`` and the absolute errors (x1, lat1, x2 [m], v1, v2
        [m/s]).
    """
    return GridMap(grid, lane_spacing).encode_track(x1, lat1, x2, v1, v2)


def _miss_reasons(grid: MergeGrid, cells: np.ndarray, t: int) -> list[str]:
    """Why the observed transition ``t -> t + 1`` is not reproducible (cells ``[T+1, 5]``)."""
    cfg = grid.config
    c1, y1, c2, j1, j2 = (int(v) for v in cells[t])
    n1, ny1, n2, nj1, nj2 = (int(v) for v in cells[t + 1])
    out = []
    for car, dj, lo, hi in ((1, nj1 - j1, j1, nj1), (2, nj2 - j2, j2, nj2)):
        changes = cfg.level_changes(car)
        n_v = cfg.n_v1 if car == 1 else cfg.n_v2
        reachable = {min(max(lo + d, 0), n_v - 1) for d in changes}
        if hi not in reachable:
            out.append(f"car {car} speed change {dj:+d} levels")
    if n1 != min(c1 + nj1, cfg.n_x1 - 1) or n2 != min(c2 + nj2, cfg.n_x2 - 1):
        out.append("position not advanced by the new speed (stopped/reversing or clipped speed)")
    if ny1 not in (y1, min(y1 + 1, cfg.n_y1 - 1)):
        out.append("lateral move back or by more than one cell")
    if not out:
        out.append("terminal state")
    return out


def _car_series(rows: pd.DataFrame) -> pd.DataFrame:
    """One car's rows on the 0.5 s grid, indexed by timestamp [ms], with acceleration."""
    on = rows[rows["t_ms"] % STEP_MS == 0].set_index("t_ms").sort_index()
    v = np.hypot(on["vx"].to_numpy(dtype=float), on["vy"].to_numpy(dtype=float))
    t = on.index.to_numpy()
    a = np.full(len(on), np.nan)
    nxt = np.flatnonzero(np.diff(t) == STEP_MS)
    a[nxt] = (v[nxt + 1] - v[nxt]) / (STEP_MS / 1000.0)
    return on.assign(v=v, a=a)


def _build(
    k: int,
    pair: MergePair,
    mapped_by_agent: dict[tuple[str, int, str], pd.DataFrame],
    mg: MergeGame,
    lane_spacing: float | None,
) -> tuple[Interaction | None, list[str]]:
    """Interaction for one pair (None if shorter than one transition), miss reasons."""
    grid = mg.grid
    s1 = _car_series(mapped_by_agent[(pair.source, pair.case_id, pair.merger)])
    s2 = _car_series(mapped_by_agent[(pair.source, pair.case_id, pair.target)])
    times = np.arange(pair.start_ms, pair.end_ms + 1, STEP_MS)
    r1, r2 = s1.loc[times], s2.loc[times]
    observed, cells, err = snap_pair(
        grid,
        r1["s_front"].to_numpy(),
        r1["lat"].to_numpy(),
        r2["s_front"].to_numpy(),
        r1["v"].to_numpy(),
        r2["v"].to_numpy(),
        lane_spacing,
    )
    term = np.flatnonzero(mg.game.terminal[observed])
    n_obs = int(term[0]) + 1 if term.size else len(observed)
    observed, cells, err = observed[:n_obs], cells[:n_obs], err[:n_obs]
    exact = np.zeros(n_obs, dtype=bool)  # exact[t]: transition t -> t+1 reproducible
    for t in range(n_obs - 1):
        exact[t] = grid.infer_action(int(observed[t]), int(observed[t + 1])) is not None
    states, actions, _ = grid.track(*grid.decode(observed))
    term = np.flatnonzero(mg.game.terminal[states])
    n = int(term[0]) + 1 if term.size else len(states)
    if n < 2:
        return None, []
    reasons = [r for t in range(n - 1) if not exact[t] for r in _miss_reasons(grid, cells, t)]
    demo = Demonstration(states=states[:n], actions=actions[: n - 1], name=f"interaction-{k}")
    validate_demonstration(mg.game, demo)
    traj = pd.DataFrame({"time": times[:n] / 1000.0})
    for car, r in ((1, r1), (2, r2)):
        traj[f"x{car}"] = r["x"].to_numpy()[:n]
        traj[f"y{car}"] = r["y"].to_numpy()[:n]
        traj[f"s{car}"] = r["s_front"].to_numpy()[:n]
        traj[f"lat{car}"] = r["lat"].to_numpy()[:n]
        traj[f"v{car}"] = r["v"].to_numpy()[:n]
        traj[f"a{car}"] = r["a"].to_numpy()[:n]
        traj[f"lane{car}"] = r["lane"].to_numpy()[:n]
    traj["observed"] = observed[:n]
    traj["exact"] = pd.array([*exact[: n - 1].tolist(), None], dtype="boolean")
    traj["on_path"] = states[:n] == observed[:n]
    return Interaction(k, pair, demo, traj, err[:n]), reasons


SplitSize = int | float | str
"""A split's size: a count, a fraction in ``(0, 1]`` of the interactions, or ``"all"``."""


def parse_split_size(text: str, what: str) -> SplitSize:
    """``"all"``, a fraction (``"0.5"``) or a count (``"30"``) from the command line.

    Raises:
        ValueError: anything else (names ``what``).
    """
    t = str(text).strip().lower()
    if t == "all":
        return "all"
    try:
        return int(t)
    except ValueError:
        pass
    try:
        f = float(t)
    except ValueError:
        raise ValueError(
            f"{what}: expected a count, a fraction in (0, 1] or 'all', got {text!r}"
        ) from None
    return f


def split_sizes(n: int, n_train: SplitSize, n_test: SplitSize) -> tuple[int, int]:
    """Counts of train and test interactions out of ``n``.

    A fraction ``f`` means ``round(f * n)``; ``"all"`` means every interaction the other
    split leaves (both ``"all"`` is an error).

    Raises:
        ValueError: a negative count, a fraction outside ``(0, 1]``, both ``"all"``.
    """

    def count(v: SplitSize, what: str) -> int | None:
        if isinstance(v, str):
            if v != "all":
                raise ValueError(f"{what}: expected a count, a fraction or 'all', got {v!r}")
            return None
        if isinstance(v, bool):
            raise ValueError(f"{what}: expected a count, a fraction or 'all', got {v!r}")
        if isinstance(v, int):
            if v < 0:
                raise ValueError(f"{what}: expected >= 0, got {v}")
            return v
        if not 0.0 < float(v) <= 1.0:
            raise ValueError(f"{what}: expected a fraction in (0, 1], got {v}")
        return int(round(float(v) * n))

    a, b = count(n_train, "n_train"), count(n_test, "n_test")
    if a is None and b is None:
        raise ValueError("n_train/n_test: only one of them can be 'all'")
    if a is None:
        assert b is not None
        a = max(n - b, 0)
    if b is None:
        b = max(n - a, 0)
    return a, b


def split_interactions(
    n: int, *, n_train: SplitSize = 30, n_test: SplitSize = 15, rng: np.random.Generator
) -> np.ndarray:
    """Split labels for ``n`` interactions (``train``, ``test`` or ``spare``).

    A random permutation from ``rng``: its first ``n_train`` are train, the next ``n_test``
    test, the rest spare.

    Raises:
        ValueError: fewer than ``n_train + n_test`` interactions (message says how many).
    """
    n_train, n_test = split_sizes(n, n_train, n_test)
    if n < n_train + n_test:
        raise ValueError(
            f"n_train + n_test: {n_train} + {n_test} interactions requested, only {n} extracted"
        )
    labels = np.full(n, "spare", dtype=object)
    perm = rng.permutation(n)
    labels[perm[:n_train]] = "train"
    labels[perm[n_train : n_train + n_test]] = "test"
    return labels


def extract_interactions(
    tracks: pd.DataFrame,
    zone: Any,
    *,
    merge_game: MergeGame | None = None,
    pairing: PairingConfig | None = None,
    n_train: SplitSize = 30,
    n_test: SplitSize = 15,
    rng: np.random.Generator,
    pair_search: Callable[[pd.DataFrame], PairSearch] | None = None,
) -> tuple[list[Interaction], ExtractionReport]:
    """Merge-pair demonstrations from track rows.

    Args:
        tracks: rows from :func:`bridge.data.tracks.read_tracks`.
        zone: the merge zone (``sumo_scenarios.merge_zone``).
        merge_game: the game to snap to (default ``make_merge_game()``).
        pairing: pairing rule hyperparameters (default: :func:`pairing_for_grid` of the game).
        n_train: training interactions (a count, a fraction or ``"all"``, see
            :func:`split_sizes`).
        n_test: test interactions (the same).
        rng: the generator of the split.
        pair_search: finds the pairs in the mapped rows instead of the pairing rule
            (e.g. :func:`bridge.data.controlled.controlled_pair_search`).

    Returns:
        ``(interactions, report)``; interactions in order of source, case and merge time.

    Raises:
        ValueError: fewer interactions than ``n_train + n_test``.
    """
    mg = make_merge_game() if merge_game is None else merge_game
    cfg = pairing_for_grid(mg.config) if pairing is None else pairing
    mapped = map_to_merge_frame(tracks, zone)
    spacing = getattr(zone, "lane_offset", None)  # the game's lateral unit at this merge
    search = find_merge_pairs(mapped, config=cfg) if pair_search is None else pair_search(mapped)
    by_agent = {
        (str(src), int(case), str(tid)): g
        for (src, case, tid), g in mapped.groupby(["source", "case_id", "track_id"], sort=False)
    }
    built: list[Interaction] = []
    reasons: Counter[str] = Counter()
    dropped = Counter(search.dropped)
    for pair in search.pairs:
        inter, why = _build(len(built), pair, by_agent, mg, spacing)
        if inter is None:
            dropped["terminal state at the start"] += 1
            continue
        reasons.update(why)
        built.append(inter)
    labels = split_interactions(len(built), n_train=n_train, n_test=n_test, rng=rng)
    built = [
        Interaction(i.interaction_id, i.pair, i.demonstration, i.trajectory, i.snap_error, str(s))
        for i, s in zip(built, labels)
    ]
    obs_steps = sum(i.demonstration.n_steps for i in built)
    exact_steps = sum(int(i.trajectory["exact"].sum()) for i in built)
    states = sum(len(i.trajectory) for i in built)
    on_path = sum(int(i.trajectory["on_path"].sum()) for i in built)
    cfgm = mg.config
    unit = np.array([cfgm.dx1, GridMap(mg.grid, spacing).dy1, cfgm.dx2, cfgm.dv1, cfgm.dv2])
    errs = np.concatenate([i.snap_error for i in built]) if built else np.zeros((0, 5))
    mean_cells = tuple(float(e) for e in (errs / unit).mean(axis=0)) if len(errs) else (0.0,) * 5
    report = ExtractionReport(
        mergers=search.mergers,
        pairs_found=len(search.pairs),
        interactions=len(built),
        dropped=dict(sorted(dropped.items())),
        steps=sum(i.demonstration.n_steps for i in built),
        exact_share=exact_steps / obs_steps if obs_steps else 0.0,
        on_path_share=on_path / states if states else 0.0,
        snap_error_cells=mean_cells,  # type: ignore[arg-type]
        miss_reasons=dict(sorted(reasons.items())),
        decisions=dict(sorted(Counter(i.pair.merger_decision for i in built).items())),
        splits={s: int(np.sum(labels == s)) for s in SPLITS},
        grid_fit=(fit := grid_fit(built, mg.grid, spacing)),
        warnings=grid_fit_warnings(fit, cfgm),
    )
    return built, report
