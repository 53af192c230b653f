"""Experiments as configuration: a TOML file read into frozen dataclasses.

An experiment file has one top-level table ``[experiment]`` with sub-tables; every key is
optional and defaults to the paper's setting (Tian, Tomizuka and Sun, IROS 2021, Sec. V):
30 training and 15 test interactions, level set {0, 1, 2}, the 50 x 4 x 50 x 5 x 5 merge grid,
all three algorithms (ours = ``qlk``, ``pr2`` = PR2-MaxEnt IRL, ``lf`` = LF-MaxEnt IRL).
Settings the paper does not state (optimiser step, iterations, restarts, simulation seeds and
demand levels) carry our own defaults, documented at each field.

Example::

    [experiment]
    name = "demo"
    output = "results/demo"

    [experiment.learner]
    max_iter = 20

Unknown keys and bad values raise :class:`ValueError` naming the full key, e.g.
``experiment.learner.max_iter: expected a positive integer, got -3``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

__all__ = [
    "ALGORITHMS",
    "BatchConfig",
    "DataConfig",
    "DriversConfig",
    "ExperimentConfig",
    "GridConfig",
    "LearnerConfig",
    "ReportConfig",
    "ScenarioConfig",
    "SimulationConfig",
    "load_config",
    "parse_config",
]

ALGORITHMS: tuple[str, ...] = ("qlk", "pr2", "lf")
"""Learning algorithms: ours (latent ql-k levels), PR2-MaxEnt IRL, LF-MaxEnt IRL."""


# --------------------------------------------------------------------------- value checks
def _fmt(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_num(value: Any) -> bool:
    return (isinstance(value, int | float)) and not isinstance(value, bool)


def _check(kind: str, value: Any, key: str) -> Any:
    """Validate and normalise one value of the given kind; ``key`` names it in errors."""
    if kind.startswith("opt:"):
        return None if value is None else _check(kind[4:], value, key)
    if kind == "float":
        if not _is_num(value) or not math.isfinite(value):
            raise ValueError(f"{key}: expected a finite number, got {_fmt(value)}")
        return float(value)
    if kind == "pos_int":
        if not _is_int(value) or value <= 0:
            raise ValueError(f"{key}: expected a positive integer, got {_fmt(value)}")
        return int(value)
    if kind == "nonneg_int":
        if not _is_int(value) or value < 0:
            raise ValueError(f"{key}: expected a non-negative integer, got {_fmt(value)}")
        return int(value)
    if kind == "int_ge2":
        if not _is_int(value) or value < 2:
            raise ValueError(f"{key}: expected an integer >= 2, got {_fmt(value)}")
        return int(value)
    if kind == "pos_float":
        if not _is_num(value) or not math.isfinite(value) or value <= 0:
            raise ValueError(f"{key}: expected a positive number, got {_fmt(value)}")
        return float(value)
    if kind == "nonneg_float":
        if not _is_num(value) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{key}: expected a non-negative number, got {_fmt(value)}")
        return float(value)
    if kind == "unit_open":
        if not _is_num(value) or not 0.0 <= value < 1.0:
            raise ValueError(f"{key}: expected a number in [0, 1), got {_fmt(value)}")
        return float(value)
    if kind == "split":
        if value == "all" or (_is_int(value) and value >= 0):
            return value
        if _is_num(value) and 0.0 < value <= 1.0 and not _is_int(value):
            return float(value)
        raise ValueError(f"{key}: expected a count >= 0, a fraction in (0, 1] or \"all\", "
                         f"got {_fmt(value)}")
    if kind == "weights":
        ok = (isinstance(value, list | tuple) and all(
            isinstance(w, list | tuple) and w and all(_is_num(x) and math.isfinite(x) for x in w)
            for w in value))
        if not ok:
            raise ValueError(f"{key}: expected one list of numbers per car, got {_fmt(value)}")
        return tuple(tuple(float(x) for x in w) for w in value)
    if kind == "level_pairs":
        ok = isinstance(value, list | tuple) and all(
            isinstance(p, list | tuple) and len(p) == 2 and all(_is_int(k) and k >= 0 for k in p)
            for p in value)
        if not ok or not value:
            raise ValueError(f"{key}: expected a non-empty list of [merger, target] level pairs, "
                             f"got {_fmt(value)}")
        return tuple((int(p[0]), int(p[1])) for p in value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{key}: expected true or false, got {_fmt(value)}")
        return value
    if kind == "name":
        if not isinstance(value, str) or not value or any(c in value for c in "/\\ \t\n"):
            raise ValueError(f"{key}: expected a non-empty name without spaces or slashes, got "
                             f"{_fmt(value)}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise ValueError(f"{key}: expected a string, got {_fmt(value)}")
        return value
    if kind.startswith("choice:"):
        options = kind.split(":", 1)[1].split("|")
        if value not in options:
            raise ValueError(f"{key}: expected one of {', '.join(options)}, got {_fmt(value)}")
        return value
    if kind.startswith("list:"):
        inner = kind.split(":", 1)[1]
        if not isinstance(value, list | tuple) or len(value) == 0:
            raise ValueError(f"{key}: expected a non-empty list, got {_fmt(value)}")
        items = tuple(_check(inner, v, f"{key}[{j}]") for j, v in enumerate(value))
        if len(set(items)) != len(items):
            raise ValueError(f"{key}: duplicate entries in {list(items)}")
        return items
    raise AssertionError(f"unknown kind {kind}")  # pragma: no cover


def _f(kind: str, default: Any) -> Any:
    """A dataclass field with a validation kind (checked in ``__post_init__``)."""
    return field(default=default, metadata={"kind": kind})


class _Section:
    """Mixin: validate every field by its ``kind`` metadata, naming the full TOML key."""

    SECTION: ClassVar[str] = "experiment"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            kind = f.metadata.get("kind")
            if kind is None:
                continue
            value = _check(kind, getattr(self, f.name), f"{self.SECTION}.{f.name}")
            object.__setattr__(self, f.name, value)
        self._validate()

    def _validate(self) -> None:
        """Cross-field checks of a section (override)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain TOML-like dictionary of this section (tuples become lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if isinstance(v, _Section):
                out[f.name] = v.to_dict()
            elif isinstance(v, tuple):
                out[f.name] = list(v)
            else:
                out[f.name] = v
        return out


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class ScenarioConfig(_Section):
    """``[experiment.scenario]``: which SUMO scenarios and which traffic data."""

    SECTION: ClassVar[str] = "experiment.scenario"
    names: tuple[str, ...] = _f("list:name", ("dr_chn_merging_zs",))
    """Scenario names of :func:`sumo_scenarios.get`; the batch runs every one of them."""
    recording: str = _f("str", "")
    """Directory of a SUMO recording in the INTERACTION raw layout; ``""`` = the recording
    shipped with the (first) scenario."""
    tracks: str = _f("str", "")
    """Optional INTERACTION track files (file, directory or glob); when set they replace the
    recording as the source of demonstrations."""
    record_duration: float = _f("pos_float", 900.0)
    """If no recording is given and the scenario ships none: record this long [s] in SUMO
    (``qlk-sumo record``, merge region)."""
    record_seed: int = _f("nonneg_int", 0)
    """Seed of that recording (SUMO and demand)."""
    merge: str = _f("str", "")
    """Id of the merge the demonstrations come from and the learned drivers take over
    (``qlk-sumo net merges``); ``""`` = the network's default merge."""


@dataclass(frozen=True)
class DataConfig(_Section):
    """``[experiment.data]``: merge-pair extraction and the train/test split."""

    SECTION: ClassVar[str] = "experiment.data"
    n_train: int | float | str = _f("split", 30)
    """Training interactions (paper: 30): a count, a fraction in (0, 1] of the extracted
    interactions, or ``"all"`` (every one the test split leaves)."""
    n_test: int | float | str = _f("split", 15)
    """Test interactions (paper: 15): a count, a fraction or ``"all"``."""
    split_seed: int = _f("nonneg_int", 0)
    """Seed of the random train/test split."""
    pairs: str = _f("choice:found|controlled", "found")
    """``found``: merge pairs by the pairing rule; ``controlled``: the pairs known drivers
    drove in the recording (``[experiment.drivers]``), checked against their own log."""

    def _validate(self) -> None:
        if self.n_train == "all" and self.n_test == "all":
            raise ValueError(f"{self.SECTION}: only one of n_train and n_test can be \"all\"")
        for name in ("n_train", "n_test"):  # the pipeline learns and replays both splits
            if getattr(self, name) == 0:
                raise ValueError(f"{self.SECTION}.{name}: expected at least one interaction, "
                                 "got 0")


@dataclass(frozen=True)
class GridConfig(_Section):
    """``[experiment.grid]``: cells of the merge game's state grid (paper: 50 x 4 x 50 x 5 x 5)."""

    SECTION: ClassVar[str] = "experiment.grid"
    n_x1: int = _f("int_ge2", 50)
    """Longitudinal cells of car 1 (merger)."""
    n_y1: int = _f("int_ge2", 4)
    """Lateral cells of car 1, ending lane to target lane."""
    n_x2: int = _f("int_ge2", 50)
    """Longitudinal cells of car 2 (target lane)."""
    n_v1: int = _f("int_ge2", 5)
    """Speed cells of car 1."""
    n_v2: int = _f("int_ge2", 5)
    """Speed cells of car 2."""
    x1_min: float | None = _f("opt:float", None)
    """Car 1's first cell [m] (merge frame, 0 = end of the ending lane); unset = game default."""
    x2_min: float | None = _f("opt:float", None)
    """Car 2's first cell [m]; unset = game default."""
    lane_width: float | None = _f("opt:pos_float", None)
    """Ending-lane to target-lane centre distance [m]; unset = game default."""
    v_max: float | None = _f("opt:pos_float", None)
    """Top speed level [m/s]; unset = game default."""
    accelerations: tuple[float, ...] | None = _f("opt:list:float", None)
    """Longitudinal accelerations [m/s^2] (must contain 0); unset = game default."""
    d_safe: float | None = _f("opt:pos_float", None)
    """Safety distance of the safety feature [m]; unset = game default."""
    gamma: float | None = _f("opt:unit_open", None)
    """Discount factor; unset = game default."""
    terminal_reward: str | None = _f("opt:choice:once|absorbing", None)
    """What a terminal state is worth (:attr:`qlk.games.MergeConfig.terminal_reward`):
    ``once`` (the paper's game, the default) or ``absorbing``; unset = game default."""
    crash_feature: bool | None = _f("opt:bool", None)
    """A fourth feature per car that is 1 in collision and ran-out states (a learned crash
    price, :attr:`qlk.games.MergeConfig.crash_feature`); unset = game default (off)."""
    crash_weight: float | None = _f("opt:float", None)
    """With ``crash_feature``: the crash weight held fixed at this value (<= 0, reward units
    per failure state; :attr:`qlk.games.MergeConfig.crash_weight`); unset = learned."""

    def merge_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :class:`qlk.games.MergeConfig` (unset fields left out)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = v
        return out

    def _validate(self) -> None:
        try:
            from qlk.games import MergeConfig
        except ImportError:  # pragma: no cover - the games package is part of this project
            return
        try:
            MergeConfig(**self.merge_kwargs())
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{self.SECTION}.{exc}") from exc

    @property
    def n_states(self) -> int:
        """Number of grid states ``n_x1 * n_y1 * n_x2 * n_v1 * n_v2``."""
        return self.n_x1 * self.n_y1 * self.n_x2 * self.n_v1 * self.n_v2


@dataclass(frozen=True)
class LearnerConfig(_Section):
    """``[experiment.learner]``: the IRL algorithms and their optimiser."""

    SECTION: ClassVar[str] = "experiment.learner"
    algorithms: tuple[str, ...] = _f("list:choice:qlk|pr2|lf", ALGORITHMS)
    """Algorithms to learn with (paper: all three)."""
    levels: tuple[int, ...] = _f("list:nonneg_int", (0, 1, 2))
    """Level set K of ours (paper: {0, 1, 2})."""
    max_iter: int = _f("pos_int", 100)
    """Optimiser iterations per restart (ours; the paper does not state it)."""
    restarts: int = _f("pos_int", 5)
    """Random restarts per algorithm (the paper's Fig. 6 shows weight histories over restarts)."""
    learning_rate: float = _f("pos_float", 0.5)
    """Gradient-ascent step on the per-transition objective (ours; not stated in the paper)."""
    method: str = _f("choice:gd|lbfgs", "gd")
    """Optimiser: gradient ascent (``gd``, the paper's) or L-BFGS-B (``lbfgs``)."""
    l2: float = _f("nonneg_float", 0.0)
    """L2 penalty on the weights."""
    rationality: float = _f("pos_float", 1.0)
    """Quantal rationality lambda of every agent [1/reward]."""
    tol_grad: float = _f("nonneg_float", 1e-6)
    """Stop when the gradient norm falls below this."""
    seed: int = _f("nonneg_int", 0)
    """Seed of the initial weights of the restarts."""
    backend: str = _f("choice:fast|reference", "fast")
    """Bellman backend of :mod:`qlk.backends` (numba ``fast`` or numpy ``reference``)."""


@dataclass(frozen=True)
class SimulationConfig(_Section):
    """``[experiment.simulation]``: co-simulation runs (seeds x scenarios x models x demand)."""

    SECTION: ClassVar[str] = "experiment.simulation"
    mode: str = _f("choice:replay|live", "replay")
    """Pair selection: ``replay`` every test interaction, or ``live`` take-over of SUMO pairs."""
    seeds: tuple[int, ...] = _f("list:nonneg_int", (0, 1, 2, 3, 4))
    """SUMO ``--seed`` (and controller sampling seed) of each run."""
    demand: tuple[float, ...] = _f("list:pos_float", (1.0,))
    """Background-traffic demand levels as factors of the scenario's route flows."""
    action: str = _f("choice:sample|argmax", "sample")
    """Controllers sample their ql-k policy with the run's generator (``sample``), or take the
    most likely action (``argmax``)."""
    levels: str = _f("choice:auto|history|prior|online|fixed|common|belief", "auto")
    """``auto``: ``history`` in replay, ``online`` live. ``history``: each pair's levels
    from the level posterior of its recorded history (paper eq. 5, the model's population
    as the prior), held fixed; ``prior``: drawn from the model's population of level
    pairs; ``common``: every pair at each car's most common level of the population;
    ``online``: one above the other car's level inferred from its actions so far;
    ``belief``: the quantal best response to that posterior; ``fixed``: the MAP of the
    whole recorded test trajectory (reads the future it is scored on). See
    :func:`bridge.sim.drivers.make_factory`."""
    history: float = _f("nonneg_float", 1.0)
    """Replay: the first ``history`` seconds of each test interaction are given to the models
    and not scored; each pair is inserted at its recorded state at their end [s] (a multiple
    of 0.5 s, shorter than every test interaction)."""
    history_levels: str = _f("choice:map|sample", "map")
    """``levels = "history"``: drive at the MAP level pair of the history's posterior, or at
    one drawn from it."""
    lf_follower: str = _f("choice:policy|recorded", "policy")
    """LF: the follower answers the leader's policy (``policy``), or the other car's recorded
    trajectory (``recorded``, the paper's variant, which reads the future it is scored on;
    its rows have ``uses_future = 1``)."""
    level_switch: float = _f("unit_open", 0.0)
    """``online``/``belief``: the probability that the other car's level changes between
    steps, in each car's level belief (a hidden Markov level; 0: the paper's fixed level)."""
    step_length: float = _f("pos_float", 0.5)
    """SUMO step length [s]; the game's sampling period is 0.5 s."""
    replay_clearance: float = _f("nonneg_float", 1.0)
    """Replay: time headway [s] cleared of background cars around each inserted pair (the
    recorded pair is placed into other traffic); 0 keeps every background car."""
    safety: str = _f("choice:on|off", "on")
    """The safety layer around the learned pairs (:mod:`bridge.sim.safety`): ``on`` bounds
    their commands by the other traffic; ``off`` applies the model's commands unchanged."""

    def _validate(self) -> None:
        if self.step_length != 0.5:
            raise ValueError(
                f"{self.SECTION}.step_length: the merge game's sampling period is 0.5 s, "
                f"got {self.step_length}"
            )
        from bridge.sim.jobs import check_history

        try:
            check_history(self.history, self.step_length)
        except ValueError as exc:
            raise ValueError(f"{self.SECTION}.{exc}") from None
        if self.mode == "live" and self.levels == "history":
            raise ValueError(f"{self.SECTION}.levels: 'history' needs mode = \"replay\"")
        if self.mode == "live" and self.lf_follower == "recorded":
            raise ValueError(f"{self.SECTION}.lf_follower: 'recorded' needs mode = \"replay\"")


@dataclass(frozen=True)
class BatchConfig(_Section):
    """``[experiment.batch]``: how the simulation batch is executed."""

    SECTION: ClassVar[str] = "experiment.batch"
    workers: int = _f("pos_int", 2)
    """Parallel worker processes (one SUMO simulation each)."""
    backend: str = _f("choice:process|ray", "process")
    """Process pool on this machine, or a Ray cluster."""
    address: str = _f("str", "")
    """Ray cluster address (``ray.init(address=...)``); ``""`` starts a local instance."""


@dataclass(frozen=True)
class DriversConfig(_Section):
    """``[experiment.drivers]``: known ql-k drivers that make the recording (ground truth).

    When ``weights`` is set, the ``recording`` stage writes the true model (the experiment's
    grid, these weights, ``rationality`` and ``levels``) and records SUMO traffic in which
    merge pairs are taken over by its ql-k drivers, one recording per entry of
    ``level_pairs`` (seed from ``seeds``); the truth is also simulated (model ``true``) and
    the report gives weight and level recovery (``recovery.csv``) and the round trip's
    fidelity (``fidelity.csv``).
    """

    SECTION: ClassVar[str] = "experiment.drivers"
    weights: tuple[tuple[float, ...], ...] = _f("weights", ())
    """True reward weights per car (progress, comfort, safety; with ``[experiment.grid]
    crash_feature`` optionally a fourth, the crash price, else 0); empty = no known drivers."""
    rationality: float = _f("pos_float", 1.0)
    """True lambda of both cars."""
    levels: tuple[int, ...] = _f("list:nonneg_int", (0, 1, 2))
    """The true model's level set."""
    level_pairs: tuple[tuple[int, int], ...] = _f("level_pairs", ((0, 1), (1, 2), (2, 1), (1, 1)))
    """``[merger, target]`` levels of each recording."""
    seeds: tuple[int, ...] = _f("list:nonneg_int", (21, 22, 23, 24))
    """SUMO and demand seed of each recording (one per level pair)."""
    duration: float = _f("pos_float", 300.0)
    """Recorded time of each recording [s]."""
    warmup: float = _f("nonneg_float", 60.0)
    """Warm-up before recording [s]."""

    def _validate(self) -> None:
        if len(self.seeds) != len(self.level_pairs):
            raise ValueError(f"{self.SECTION}.seeds: expected one seed per level pair "
                             f"({len(self.level_pairs)}), got {len(self.seeds)}")
        if self.weights and len(self.weights) != 2:
            raise ValueError(f"{self.SECTION}.weights: expected 2 cars, got {len(self.weights)}")
        if any(k not in self.levels for p in self.level_pairs for k in p):
            raise ValueError(f"{self.SECTION}.level_pairs: levels must be in {list(self.levels)}")

    @property
    def enabled(self) -> bool:
        """Whether the recording is made by known drivers."""
        return bool(self.weights)


@dataclass(frozen=True)
class ReportConfig(_Section):
    """``[experiment.report]``: figures of the report."""

    SECTION: ClassVar[str] = "experiment.report"
    figures: bool = _f("bool", True)
    """Write PNG figures beside the CSV tables."""
    example_interaction: int = _f("nonneg_int", 0)
    """Index (in the test split) of the interaction drawn in the road figure (paper Fig. 5)."""


_SECTIONS: dict[str, type[_Section]] = {
    "scenario": ScenarioConfig,
    "data": DataConfig,
    "grid": GridConfig,
    "learner": LearnerConfig,
    "simulation": SimulationConfig,
    "batch": BatchConfig,
    "report": ReportConfig,
    "drivers": DriversConfig,
}


@dataclass(frozen=True)
class ExperimentConfig(_Section):
    """A whole experiment: ``[experiment]`` and its sub-tables."""

    SECTION: ClassVar[str] = "experiment"
    name: str = _f("name", "paper")
    """Experiment name (used in run ids and reports)."""
    output: str = _f("str", "results/paper")
    """Output folder; relative paths are relative to the current directory."""
    departures: tuple[str, ...] = field(default=())
    """Human-readable notes on where this experiment departs from the paper (printed by runs)."""
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    data: DataConfig = field(default_factory=DataConfig)
    grid: GridConfig = field(default_factory=GridConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    batch: BatchConfig = field(default_factory=BatchConfig)
    report: ReportConfig = field(default_factory=ReportConfig)
    drivers: DriversConfig = field(default_factory=DriversConfig)

    def _validate(self) -> None:
        if not self.output:
            raise ValueError("experiment.output: expected a non-empty path")
        if self.data.pairs == "controlled" and not self.drivers.enabled:
            raise ValueError("experiment.data.pairs: \"controlled\" needs known drivers "
                             "(experiment.drivers.weights)")
        n_f = 4 if self.grid.crash_feature else 3  # the merge game's features per car
        for i, w in enumerate(self.drivers.weights):
            if len(w) not in (3, n_f):
                raise ValueError(
                    f"experiment.drivers.weights[{i}]: expected 3 weights (progress, comfort, "
                    f"safety){' or 4 (and crash)' if n_f == 4 else ''}, got {len(w)}"
                )
        deps = self.departures
        if not isinstance(deps, tuple) or not all(isinstance(d, str) for d in deps):
            raise ValueError("experiment.departures: expected a list of strings")

    def section(self, name: str) -> dict[str, Any]:
        """The plain dictionary of one sub-table (used for manifests)."""
        return getattr(self, name).to_dict()  # type: ignore[no-any-return]


def parse_config(data: Mapping[str, Any], *, source: str = "<config>") -> ExperimentConfig:
    """Build an :class:`ExperimentConfig` from a parsed TOML document.

    Args:
        data: The TOML document as a mapping (top-level table ``experiment``).
        source: Name of the document, used in error messages.

    Raises:
        ValueError: on unknown keys or bad values, naming ``source`` and the full key.
    """
    try:
        return _parse(data)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from exc


def _parse(data: Mapping[str, Any]) -> ExperimentConfig:
    unknown = sorted(set(data) - {"experiment"})
    if unknown:
        raise ValueError(f"unknown top-level key {unknown[0]!r} (expected [experiment])")
    exp = data.get("experiment", {})
    if not isinstance(exp, Mapping):
        raise ValueError("experiment: expected a table")
    top_fields = {"name", "output", "departures"}
    kwargs: dict[str, Any] = {}
    for key, value in exp.items():
        if key in _SECTIONS:
            cls = _SECTIONS[key]
            if not isinstance(value, Mapping):
                raise ValueError(f"experiment.{key}: expected a table")
            names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
            for sub in value:
                if sub not in names:
                    raise ValueError(
                        f"experiment.{key}.{sub}: unknown key (known: {', '.join(sorted(names))})"
                    )
            kwargs[key] = cls(**dict(value))
        elif key in top_fields:
            if key == "departures":
                if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                    raise ValueError("experiment.departures: expected a list of strings")
                value = tuple(value)
            kwargs[key] = value
        else:
            known = sorted(top_fields | set(_SECTIONS))
            raise ValueError(f"experiment.{key}: unknown key (known: {', '.join(known)})")
    return ExperimentConfig(**kwargs)


def load_config(path: str | Path) -> ExperimentConfig:
    """Read an experiment TOML file.

    Raises:
        FileNotFoundError: if the file does not exist.
        ValueError: on TOML syntax errors (with the file and position), on unknown keys or bad
            values (naming the key), and when ``experiment.output`` is missing.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    cfg = parse_config(data, source=str(path))
    exp = data.get("experiment")
    if not exp or "output" not in exp:
        # every key has a default, but an empty or output-less file would silently run the
        # paper-size experiment into results/paper
        raise ValueError(f"{path}: experiment.output: required (where the results go), e.g. "
                         f"[experiment] output = \"results/{cfg.name}\"; see experiments/")
    return cfg
