"""Experiments as configuration: a TOML file read into frozen settings (:mod:`bridge.settings`).

An experiment file has one top-level table ``[experiment]`` with sub-tables; every key is
optional and defaults to the paper's setting (Tian, Tomizuka and Sun, IROS 2021, Sec. V):
30 training and 15 test interactions, level set {0, 1, 2}, the 50 x 4 x 50 x 5 x 5 merge grid,
all three algorithms (ours = ``qlk``, ``pr2`` = PR2-MaxEnt IRL, ``lf`` = LF-MaxEnt IRL).
Settings the paper does not state (optimiser step, iterations, restarts, simulation seeds and
demand levels) carry our own defaults, documented at each field. ``[experiment.simulation]``
holds the co-simulation's own settings (:class:`bridge.sim.driver_settings.DriverSettings`, the
same fields as ``qlk-sumo simulate``'s flags) and the batch's seeds and demand levels.

Example::

    [experiment]
    name = "demo"
    output = "results/demo"

    [experiment.learner]
    max_iter = 20

Unknown keys and bad values raise :class:`ValueError` naming the full key, e.g.
``experiment.learner.max_iter: expected a value > 0, got -3``.
"""

from __future__ import annotations

import enum
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar

from pydantic import AfterValidator, Field, Strict, StrictBool, StrictInt, model_validator

from bridge.pipeline.config_drivers import DriversConfig, SwitchingConfig
from bridge.settings import Settings, setting
from bridge.sim.driver_settings import Backend, DriverSettings, Finite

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
    "SwitchingConfig",
    "load_config",
    "parse_config",
]



class Algorithm(enum.StrEnum):
    """A learning algorithm of ``[experiment.learner] algorithms`` (:data:`qlk.fit.ALGORITHMS`).

    Ours (latent ql-k levels), PR2-MaxEnt IRL, LF-MaxEnt IRL.
    """

    QLK = "qlk"
    PR2 = "pr2"
    LF = "lf"


ALGORITHMS: tuple[str, ...] = tuple(a.value for a in Algorithm)
"""The learning algorithms' names (``tests/bridge/pipeline/test_config.py`` holds them to
``qlk.fit``'s; this module does not import the learner)."""


class Method(enum.StrEnum):
    """The optimiser of the learner."""

    GD = "gd"
    LBFGS = "lbfgs"


class BatchBackend(enum.StrEnum):
    """Where the simulation batch runs."""

    PROCESS = "process"
    RAY = "ray"


class Pairs(enum.StrEnum):
    """Which merge pairs the extraction keeps."""

    FOUND = "found"
    CONTROLLED = "controlled"


class TerminalReward(enum.StrEnum):
    """What a terminal state is worth (:attr:`qlk.games.MergeConfig.terminal_reward`)."""

    ONCE = "once"
    ABSORBING = "absorbing"


def _unique(items: tuple[Any, ...]) -> tuple[Any, ...]:
    if len(set(items)) != len(items):
        raise ValueError(f"duplicate entries in {[_value(i) for i in items]}")
    return items


def _value(item: Any) -> Any:
    return item.value if isinstance(item, enum.Enum) else item


def _name(value: str) -> str:
    if not value or any(c in value for c in "/\\ \t\n"):
        raise ValueError(f"expected a non-empty name without spaces or slashes, got {value!r}")
    return value


def _scenario(value: str) -> str:
    if "/" in value and value.strip() and not any(c in value for c in "\t\n"):
        return value  # a scenario folder's path (load_config resolves it)
    return _name(value)


def _split(value: Any) -> Any:
    if value == "all" or (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
        return value
    if isinstance(value, float) and 0.0 < value <= 1.0:
        return value
    raise ValueError(f"expected a count >= 0, a fraction in (0, 1] or \"all\", got {value!r}")


def _level_switch(value: Any) -> Any:
    from qlk.level_chain import check_level_switch

    if value in ("learn", "shared"):
        return value
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise ValueError(f"expected a probability in [0, 1), \"learn\" or \"shared\", got "
                         f"{value!r}")  # fmt: skip
    check_level_switch(value, 1, "level_switch")
    return float(value)


Name = Annotated[str, Strict(), AfterValidator(_name)]
Positive = Annotated[Finite, Field(gt=0.0)]
NonNegative = Annotated[Finite, Field(ge=0.0)]
Count = Annotated[StrictInt, Field(ge=0)]
Split = Annotated[Any, AfterValidator(_split)]


_LIST = (Field(min_length=1), AfterValidator(_unique))  # a non-empty list of unique values
NameList = Annotated[tuple[Name, ...], *_LIST]
ScenarioList = Annotated[tuple[Annotated[str, Strict(), AfterValidator(_scenario)], ...], *_LIST]
CountList = Annotated[tuple[Count, ...], *_LIST]
PositiveList = Annotated[tuple[Positive, ...], *_LIST]
FiniteList = Annotated[tuple[Finite, ...], *_LIST]
AlgorithmList = Annotated[tuple[Algorithm, ...], *_LIST]


# --------------------------------------------------------------------------- sections
class ScenarioConfig(Settings):
    """``[experiment.scenario]``: which SUMO scenarios and which traffic data."""

    SECTION: ClassVar[str] = "experiment.scenario"
    names: ScenarioList = setting(("dr_chn_merging_zs",), "Scenarios: shipped names of "
        "`sumo_scenarios.get`, registered names or paths of folders written by `qlk-sumo "
        "scenario new` (a path has a slash; relative paths are relative to the TOML file's "
        "folder); the batch runs every one of them.")
    recording: Annotated[str, Strict()] = setting(
        "", "Directory of a SUMO recording in the INTERACTION raw layout; \"\" = the recording "
        "shipped with the (first) scenario.")
    tracks: Annotated[str, Strict()] = setting(
        "", "Optional INTERACTION track files (file, directory or glob); when set they replace "
        "the recording as the source of demonstrations.")
    record_duration: Positive = setting(
        900.0, "If no recording is given and the scenario ships none: record this long in SUMO "
        "(`qlk-sumo record`, merge region).", unit="s")
    record_seed: Count = setting(0, "Seed of that recording (SUMO and demand).")
    merge: Annotated[str, Strict()] = setting(
        "", "Id of the merge the demonstrations come from and the learned drivers take over "
        "(`qlk-sumo net merges`); \"\" = the network's default merge.")


class DataConfig(Settings):
    """``[experiment.data]``: merge-pair extraction and the train/test split."""

    SECTION: ClassVar[str] = "experiment.data"
    n_train: Split = setting(30, "Training interactions (paper: 30): a count, a fraction in "
                             "(0, 1] of the extracted interactions, or \"all\" (every one the "
                             "test split leaves).")
    n_test: Split = setting(15, "Test interactions (paper: 15): a count, a fraction or "
                            "\"all\".")
    split_seed: Count = setting(0, "Seed of the random train/test split.")
    pairs: Pairs = setting(Pairs.FOUND, "`found`: merge pairs by the pairing rule; "
                           "`controlled`: the pairs known drivers drove in the recording "
                           "(`[experiment.drivers]`), checked against their own log.")

    @model_validator(mode="after")
    def _sizes(self) -> Any:
        if self.n_train == "all" and self.n_test == "all":
            raise ValueError("only one of n_train and n_test can be \"all\"")
        for name in ("n_train", "n_test"):  # the pipeline learns and replays both splits
            if getattr(self, name) == 0:
                raise ValueError(f"{name}: expected at least one interaction, got 0")
        return self


class GridConfig(Settings):
    """``[experiment.grid]``: cells of the merge game's state grid (paper: 50 x 4 x 50 x 5 x 5)."""

    SECTION: ClassVar[str] = "experiment.grid"
    n_x1: Annotated[StrictInt, Field(ge=2)] = setting(50, "Longitudinal cells of car 1 "
                                                      "(merger).")
    n_y1: Annotated[StrictInt, Field(ge=2)] = setting(4, "Lateral cells of car 1, ending lane "
                                                      "to target lane.")
    n_x2: Annotated[StrictInt, Field(ge=2)] = setting(50, "Longitudinal cells of car 2 (target "
                                                      "lane).")
    n_v1: Annotated[StrictInt, Field(ge=2)] = setting(5, "Speed cells of car 1.")
    n_v2: Annotated[StrictInt, Field(ge=2)] = setting(5, "Speed cells of car 2.")
    x1_min: Finite | None = setting(None, "Car 1's first cell (merge frame, 0 = end of the "
                                    "ending lane); unset = game default.", unit="m")
    x2_min: Finite | None = setting(None, "Car 2's first cell; unset = game default.", unit="m")
    lane_width: Positive | None = setting(None, "Ending-lane to target-lane centre distance; "
                                          "unset = game default.", unit="m")
    v_max: Positive | None = setting(None, "Top speed level; unset = game default.",
                                     unit="m/s")
    accelerations: FiniteList | None = setting(
        None, "Longitudinal accelerations (must contain 0); unset = game default.",
        unit="m/s^2")
    d_safe: Positive | None = setting(None, "Safety distance of the safety feature; unset = "
                                      "game default.", unit="m")
    gamma: Annotated[Finite, Field(ge=0.0, lt=1.0)] | None = setting(
        None, "Discount factor; unset = game default.")
    terminal_reward: TerminalReward | None = setting(
        None, "What a terminal state is worth (`qlk.games.MergeConfig.terminal_reward`): `once` "
        "(the paper's game, the default) or `absorbing`; unset = game default.")
    crash_feature: StrictBool | None = setting(
        None, "A fourth feature per car that is 1 in collision and ran-out states (a learned "
        "crash price, `qlk.games.MergeConfig.crash_feature`); unset = game default (off).")
    crash_weight: Finite | None = setting(
        None, "With `crash_feature`: the crash weight held fixed at this value (<= 0, reward "
        "units per failure state; `qlk.games.MergeConfig.crash_weight`); unset = learned.")

    def merge_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :class:`qlk.games.MergeConfig` (unset fields left out)."""
        values = {name: getattr(self, name) for name in type(self).model_fields}
        return {k: _value(v) for k, v in values.items() if v is not None}

    @model_validator(mode="after")
    def _a_merge_game(self) -> Any:
        from qlk.games import MergeConfig

        try:
            MergeConfig(**self.merge_kwargs())
        except (ValueError, TypeError) as exc:
            raise ValueError(str(exc)) from exc
        return self

    @property
    def n_states(self) -> int:
        """Number of grid states ``n_x1 * n_y1 * n_x2 * n_v1 * n_v2``."""
        return self.n_x1 * self.n_y1 * self.n_x2 * self.n_v1 * self.n_v2


class LearnerConfig(Settings):
    """``[experiment.learner]``: the IRL algorithms and their optimiser."""

    SECTION: ClassVar[str] = "experiment.learner"
    algorithms: AlgorithmList = setting(tuple(Algorithm), "Algorithms to learn with "
                                           "(paper: all three).")
    levels: CountList = setting((0, 1, 2), "Level set K of ours (paper: {0, 1, 2}).")
    max_iter: Annotated[StrictInt, Field(gt=0)] = setting(
        100, "Optimiser iterations per restart (ours; the paper does not state it).")
    restarts: Annotated[StrictInt, Field(gt=0)] = setting(
        5, "Random restarts per algorithm (the paper's Fig. 6 shows weight histories over "
        "restarts).")
    learning_rate: Positive = setting(0.5, "Gradient-ascent step on the per-transition "
                                      "objective (ours; not stated in the paper).")
    method: Method = setting(Method.GD, "Optimiser: gradient ascent (`gd`, the paper's) or "
                             "L-BFGS-B (`lbfgs`).")
    l2: NonNegative = setting(0.0, "L2 penalty on the weights.")
    rationality: Positive = setting(1.0, "Quantal rationality lambda of every agent.",
                                    unit="1/reward")
    tol_grad: NonNegative = setting(1e-6, "Stop when the gradient norm falls below this.")
    seed: Count = setting(0, "Seed of the initial weights of the restarts.")
    backend: Backend = setting(Backend.FAST, "Bellman backend of `qlk.backends` (numba `fast` "
                               "or numpy `reference`).")
    level_switch: Annotated[Any, AfterValidator(_level_switch)] = setting(
        0.0, "Ours: the level dynamics (`qlk.level_dynamics`). 0: each driver keeps one level "
        "along an interaction (the paper's model); a probability in [0, 1): each step a "
        "driver's level changes with it, to another level alike; `\"learn\"`: one switch "
        "probability per car learned with the weights (marginal likelihood); `\"shared\"`: "
        "one for both cars.")

    @model_validator(mode="after")
    def _levels_to_switch(self) -> Any:
        if self.level_switch != 0.0:
            if Algorithm.QLK not in self.algorithms:
                raise ValueError(f"level_switch: algorithms {[a.value for a in self.algorithms]} "
                                 "have no levels that could switch; add \"qlk\"")  # fmt: skip
            if len(self.levels) < 2:
                raise ValueError("level_switch: the level set has one level; nothing to switch "
                                 "to")  # fmt: skip
        return self

    def dynamics(self) -> dict[str, Any]:
        """This section as a manifest entry, without ``level_switch`` at its default (0).

        The stages of an experiment without level dynamics thus stay up to date.
        """
        out = self.to_dict()
        if self.level_switch == 0.0:
            out.pop("level_switch", None)
        return out  # type: ignore[no-any-return]


class SimulationConfig(DriverSettings):
    """``[experiment.simulation]``: co-simulation runs (seeds x scenarios x models x demand).

    Its driver and replay settings are :class:`bridge.sim.driver_settings.DriverSettings`'s.
    """

    SECTION: ClassVar[str] = "experiment.simulation"
    seeds: CountList = setting((0, 1, 2, 3, 4), "SUMO `--seed` (and the drivers' seed) of "
                                  "each run.")
    demand: PositiveList = setting((1.0,), "Background-traffic demand levels as factors of "
                                      "the scenario's route flows.")
    step_length: Finite = setting(0.5, "SUMO step length; the game's sampling period is "
                                  "0.5 s.", unit="s")

    @model_validator(mode="after")
    def _step(self) -> Any:
        if self.step_length != 0.5:
            raise ValueError(f"step_length: the merge game's sampling period is 0.5 s, got "
                             f"{self.step_length}")
        return self


class BatchConfig(Settings):
    """``[experiment.batch]``: how the simulation batch is executed."""

    SECTION: ClassVar[str] = "experiment.batch"
    workers: Annotated[StrictInt, Field(gt=0)] = setting(2, "Parallel worker processes (one "
                                                         "SUMO simulation each).")
    backend: BatchBackend = setting(BatchBackend.PROCESS, "Process pool on this machine, or a "
                                    "Ray cluster.")
    address: Annotated[str, Strict()] = setting("", "Ray cluster address "
                                                "(`ray.init(address=...)`); \"\" starts a "
                                                "local instance.")


class ReportConfig(Settings):
    """``[experiment.report]``: figures of the report."""

    SECTION: ClassVar[str] = "experiment.report"
    figures: StrictBool = setting(True, "Write PNG figures beside the CSV tables.")
    example_interaction: Count = setting(0, "Index (in the test split) of the interaction "
                                         "drawn in the road figure (paper Fig. 5).")


class ExperimentConfig(Settings):
    """A whole experiment: ``[experiment]`` and its sub-tables."""

    SECTION: ClassVar[str] = "experiment"
    name: Name = setting("paper", "Experiment name (used in run ids and reports).")
    output: Annotated[str, Strict()] = setting(
        "results/paper", "Output folder; relative paths are relative to the current directory.")
    departures: tuple[Annotated[str, Strict()], ...] = setting(
        (), "Human-readable notes on where this experiment departs from the paper (printed by "
        "runs).")
    scenario: ScenarioConfig = Field(default_factory=ScenarioConfig)
    data: DataConfig = Field(default_factory=DataConfig)
    grid: GridConfig = Field(default_factory=GridConfig)
    learner: LearnerConfig = Field(default_factory=LearnerConfig)
    simulation: SimulationConfig = Field(default_factory=SimulationConfig)
    batch: BatchConfig = Field(default_factory=BatchConfig)
    report: ReportConfig = Field(default_factory=ReportConfig)
    drivers: DriversConfig = Field(default_factory=DriversConfig)
    switching: SwitchingConfig = Field(default_factory=SwitchingConfig)

    @model_validator(mode="after")
    def _consistent(self) -> Any:
        if not self.output:
            raise ValueError("output: expected a non-empty path")
        if self.switching.enabled and not self.drivers.enabled:
            raise ValueError("switching.recordings: needs known drivers "
                             "(experiment.drivers.weights)")  # fmt: skip
        if self.switching.enabled and self.learner.level_switch == 0.0:
            raise ValueError("learner.level_switch: a switching experiment learns a model with "
                             "level dynamics; set a probability, \"learn\" or \"shared\"")
        if self.data.pairs == Pairs.CONTROLLED and not self.drivers.enabled:
            raise ValueError("data.pairs: \"controlled\" needs known drivers "
                             "(experiment.drivers.weights)")
        n_f = 4 if self.grid.crash_feature else 3  # the merge game's features per car
        for i, w in enumerate(self.drivers.weights):
            if len(w) not in (3, n_f):
                raise ValueError(
                    f"drivers.weights[{i}]: expected 3 weights (progress, comfort, safety)"
                    f"{' or 4 (and crash)' if n_f == 4 else ''}, got {len(w)}"
                )
        return self

    def section(self, name: str) -> dict[str, Any]:
        """The plain dictionary of one sub-table (used for manifests).

        Level dynamics at their default are left out: manifests written before them stay
        valid.
        """
        group = getattr(self, name)
        if hasattr(group, "dynamics"):
            return group.dynamics()  # type: ignore[no-any-return]
        return group.to_dict()  # type: ignore[no-any-return]


SECTIONS: dict[str, type[Settings]] = {
    name: info.annotation  # type: ignore[misc]
    for name, info in ExperimentConfig.model_fields.items()
    if isinstance(info.annotation, type) and issubclass(info.annotation, Settings)
}
"""The sub-tables of ``[experiment]`` by key."""


def parse_config(data: Mapping[str, Any], *, source: str = "<config>") -> ExperimentConfig:
    """Build an :class:`ExperimentConfig` from a parsed TOML document.

    Args:
        data: The TOML document as a mapping (top-level table ``experiment``).
        source: Name of the document, used in error messages.

    Raises:
        ValueError: on unknown keys or bad values, naming ``source`` and the full key.
    """
    unknown = sorted(set(data) - {"experiment"})
    if unknown:
        raise ValueError(f"{source}: unknown top-level key {unknown[0]!r} (expected "
                         f"[experiment])")
    exp = data.get("experiment", {})
    if not isinstance(exp, Mapping):
        raise ValueError(f"{source}: experiment: expected a table")
    try:
        return ExperimentConfig(**exp)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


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
    names = tuple(_scenario_folder(n, path) if "/" in n else n for n in cfg.scenario.names)
    if names == cfg.scenario.names:
        return cfg
    return cfg.model_copy(update={"scenario": cfg.scenario.model_copy(update={"names": names})})


def _scenario_folder(name: str, toml: Path) -> str:
    """A scenario folder's path in ``toml``'s ``names``, as the runs name it (``portable_path``).

    Raises:
        ValueError: the folder has no ``scenario.json``.
    """
    from bridge.sim.engine import portable_path
    from sumo_scenarios.folders import SCENARIO_JSON

    folder = toml.parent / Path(name).expanduser()
    if not (folder / SCENARIO_JSON).is_file():
        raise ValueError(f"{toml}: experiment.scenario.names: {name!r}: no {SCENARIO_JSON} in "
                         f"{folder} (a folder of `qlk-sumo scenario new`)")  # fmt: skip
    path = portable_path(folder)
    return path if "/" in path else f"./{path}"
