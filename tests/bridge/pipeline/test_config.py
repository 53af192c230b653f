from pathlib import Path

import pytest

from bridge.pipeline.config import ExperimentConfig, load_config, parse_config


def test_defaults_are_paper_settings():
    cfg = parse_config({})
    assert cfg.data.n_train == 30 and cfg.data.n_test == 15
    assert cfg.learner.levels == (0, 1, 2)
    assert cfg.learner.algorithms == ("qlk", "pr2", "lf")
    assert (cfg.grid.n_x1, cfg.grid.n_y1, cfg.grid.n_x2, cfg.grid.n_v1, cfg.grid.n_v2) == (
        50, 4, 50, 5, 5)
    assert cfg.grid.n_states == 250_000
    assert cfg.simulation.step_length == 0.5
    assert cfg == ExperimentConfig()


def test_values_are_read_and_normalised():
    cfg = parse_config({"experiment": {
        "name": "x", "output": "out/x",
        "learner": {"max_iter": 7, "algorithms": ["qlk"], "levels": [0, 1]},
        "simulation": {"seeds": [3, 4], "demand": [0.5, 1], "levels": "common"},
    }})
    assert cfg.simulation.levels == "common"
    assert cfg.learner.max_iter == 7
    assert cfg.learner.algorithms == ("qlk",)
    assert cfg.simulation.demand == (0.5, 1.0)
    assert cfg.section("learner")["levels"] == [0, 1]


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"experiment": {"learner": {"max_iter": -3}}},
         r"experiment\.learner\.max_iter: expected a value > 0, got -3"),
        ({"experiment": {"learner": {"max_iter": 2.5}}}, r"experiment\.learner\.max_iter"),
        ({"experiment": {"learner": {"max_iter": True}}}, r"experiment\.learner\.max_iter"),
        ({"experiment": {"learner": {"max_itr": 3}}}, r"experiment\.learner\.max_itr: unknown key"),
        ({"experiment": {"learnr": {}}}, r"experiment\.learnr: unknown key"),
        ({"experiments": {}}, r"unknown top-level key 'experiments'"),
        ({"experiment": {"learner": {"algorithms": ["qlk", "gail"]}}},
         r"experiment\.learner\.algorithms\[1\]: expected one of qlk, pr2, lf, got 'gail'"),
        ({"experiment": {"learner": {"algorithms": []}}}, r"experiment\.learner\.algorithms"),
        ({"experiment": {"learner": {"levels": [0, 0]}}}, r"experiment\.learner\.levels: dup"),
        ({"experiment": {"grid": {"n_y1": 1}}}, r"experiment\.grid\.n_y1: expected a value >= 2"),
        ({"experiment": {"data": {"n_test": 0}}}, r"experiment\.data\.n_test"),
        ({"experiment": {"simulation": {"demand": [1.0, -1]}}},
         r"experiment\.simulation\.demand\[1\]: expected a value > 0"),
        ({"experiment": {"simulation": {"mode": "fly"}}}, r"experiment\.simulation\.mode"),
        ({"experiment": {"simulation": {"levels": "map"}}},
         r"experiment\.simulation\.levels: expected one of auto, history, prior, online"),
        ({"experiment": {"simulation": {"step_length": 0.1}}},
         r"experiment\.simulation\.step_length"),
        ({"experiment": {"simulation": {"replay_clearance": -1}}},
         r"experiment\.simulation\.replay_clearance: expected a value >= 0"),
        ({"experiment": {"simulation": {"level_switch": 1.0}}},
         r"experiment\.simulation\.level_switch: expected a value < 1"),
        ({"experiment": {"batch": {"backend": "dask"}}}, r"experiment\.batch\.backend"),
        ({"experiment": {"batch": "x"}}, r"experiment\.batch: expected a table"),
        ({"experiment": {"name": "a b"}}, r"experiment\.name"),
        ({"experiment": {"output": ""}}, r"experiment\.output"),
        ({"experiment": {"scenario": {"names": ["a b"]}}}, r"experiment\.scenario\.names\[0\]"),
    ],
)
def test_bad_input_names_the_key(doc, match):
    with pytest.raises(ValueError, match=match):
        parse_config(doc)


def test_load_config_file_errors(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[experiment]\nname = \n")
    with pytest.raises(ValueError, match=r"bad\.toml"):
        load_config(bad)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("[experiment.learner]\nmax_iter = -3\n")
    with pytest.raises(ValueError, match=r"wrong\.toml: experiment\.learner\.max_iter"):
        load_config(wrong)
    with pytest.raises(FileNotFoundError):
        load_config(tmp_path / "absent.toml")


def test_the_experiment_s_algorithms_are_the_learner_s() -> None:
    from bridge.pipeline.config import ALGORITHMS
    from qlk.fit import ALGORITHMS as FIT_ALGORITHMS

    assert ALGORITHMS == FIT_ALGORITHMS == ("qlk", "pr2", "lf")


def test_a_scenario_folder_is_named_relative_to_the_toml_file(tmp_path: Path, monkeypatch):
    from bridge.pipeline.batch import make_grid

    (tmp_path / "roads" / "my_merge").mkdir(parents=True)
    (tmp_path / "roads" / "my_merge" / "scenario.json").write_text("{}")
    (tmp_path / "exp").mkdir()
    toml = tmp_path / "exp" / "e.toml"
    toml.write_text('[experiment]\noutput = "out"\n[experiment.scenario]\n'
                    'names = ["dr_chn_merging_zs", "../roads/my_merge"]\n')
    monkeypatch.chdir(tmp_path)
    names = load_config(toml).scenario.names
    assert names == ("dr_chn_merging_zs", "roads/my_merge")
    (run,) = make_grid(seeds=[0], scenarios=names[1:], models=["qlk"], demand=[1.0])
    assert run.run_id == "my_merge__qlk__d1__s0" and run.scenario == "roads/my_merge"
    monkeypatch.chdir(tmp_path / "roads")
    assert load_config(toml).scenario.names[1] == "./my_merge"
    toml.write_text('[experiment]\noutput = "out"\n[experiment.scenario]\nnames = ["../nowhere"]\n')
    with pytest.raises(ValueError, match=r"e\.toml: experiment\.scenario\.names: '\.\./nowhere': "
                                         r"no scenario\.json in"):
        load_config(toml)


@pytest.mark.parametrize("name", ["demo", "paper"])
def test_shipped_experiments_load(name):
    path = Path(__file__).resolve().parents[3] / "experiments" / f"{name}.toml"
    if not path.exists():
        pytest.skip(f"{path} not written yet")
    cfg = load_config(path)
    assert cfg.name == name
    assert cfg.output == f"results/{name}"


def test_known_drivers_and_split_sizes():
    cfg = load_config(Path(__file__).parents[3] / "experiments" / "known_levels.toml")
    assert cfg.drivers.enabled and cfg.data.pairs == "controlled"
    assert cfg.drivers.weights == ((10.0, -5.0, 30.0), (5.0, -10.0, 30.0))
    assert cfg.drivers.level_pairs == ((0, 1), (1, 2), (2, 1), (1, 1))
    assert cfg.data.n_train == 0.6 and cfg.data.n_test == "all"
    assert not parse_config({}).drivers.enabled


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"experiment": {"data": {"n_train": "most"}}}, r"experiment\.data\.n_train: expected"),
        ({"experiment": {"data": {"n_train": 1.5}}}, r"experiment\.data\.n_train"),
        ({"experiment": {"data": {"n_train": "all", "n_test": "all"}}}, r"only one"),
        ({"experiment": {"data": {"pairs": "controlled"}}}, r"needs known drivers"),
        ({"experiment": {"drivers": {"weights": [[1.0], "x"]}}}, r"experiment\.drivers\.weights"),
        ({"experiment": {"drivers": {"seeds": [1]}}}, r"one seed per level pair"),
        ({"experiment": {"drivers": {"weights": [[1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0]]}}},
         r"experiment\.drivers\.weights\[0\]: expected 3 weights"),
        ({"experiment": {"grid": {"crash_feature": "yes"}}},
         r"experiment\.grid\.crash_feature: expected true or false"),
        ({"experiment": {"drivers": {"level_pairs": [[0, 5]], "seeds": [1]}}}, r"levels must"),
    ],
)
def test_bad_known_driver_settings_name_the_key(doc, match):
    with pytest.raises(ValueError, match=match):
        parse_config(doc)


def test_the_crash_feature_is_one_grid_key_and_pads_the_known_drivers():
    from bridge.pipeline.known import truth_model

    assert parse_config({}).grid.crash_feature is None  # unset: the game default (off)
    cfg = parse_config({"experiment": {"grid": {"crash_feature": True}, "drivers": {
        "weights": [[10.0, -5.0, 30.0], [5.0, -10.0, 30.0, -20.0]]}}})  # fmt: skip
    assert cfg.grid.merge_kwargs()["crash_feature"] is True
    truth = truth_model(cfg.grid.merge_kwargs(), cfg.drivers)
    assert truth.game_config["crash_feature"] is True
    assert truth.weights == ((10.0, -5.0, 30.0, 0.0), (5.0, -10.0, 30.0, -20.0))
    assert truth.feature_names == (("progress", "comfort", "safety", "crash"),) * 2
    plain = truth_model(parse_config({}).grid.merge_kwargs(), parse_config(
        {"experiment": {"drivers": {"weights": [[1.0, 2.0, 3.0]] * 2}}}).drivers)  # fmt: skip
    assert plain.game_config["crash_feature"] is False and len(plain.weights[0]) == 3
    fixed = parse_config({"experiment": {"grid": {"crash_feature": True, "crash_weight": -10.0},
                                         "drivers": {"weights": [[1.0, 2.0, 3.0]] * 2}}})
    assert truth_model(fixed.grid.merge_kwargs(), fixed.drivers).weights == (
        (1.0, 2.0, 3.0, -10.0),) * 2  # the grid's fixed crash weight
    with pytest.raises(ValueError, match=r"weights\[1\]: the crash weight is fixed at -10"):
        truth_model(fixed.grid.merge_kwargs(), cfg.drivers)


def test_every_driver_setting_is_declared_once() -> None:
    """The TOML table, the job, the live experiment and the CLI flags derive from one field."""
    import enum

    from bridge.cli.main import build_parser
    from bridge.pipeline.config import SimulationConfig
    from bridge.pipeline.live import LiveConfig
    from bridge.sim.driver_settings import DriverSettings
    from bridge.sim.jobs import SimulationJob

    sim = build_parser()._subparsers._group_actions[0].choices["simulate"]  # type: ignore[union-attr]
    flags = {a.dest: a for a in sim._actions}
    for name, info in DriverSettings.model_fields.items():
        for cls in (SimulationConfig, SimulationJob, LiveConfig):
            if name not in cls.model_fields:
                continue  # the live experiment takes the live-traffic subset
            other = cls.model_fields[name]
            assert (other.default, other.description, other.annotation) == (
                info.default, info.description, info.annotation), (cls.__name__, name)
        flag = flags[name]
        default = info.default.value if isinstance(info.default, enum.Enum) else info.default
        assert flag.default == default, name
        if isinstance(info.default, enum.Enum):
            assert tuple(flag.choices) == tuple(m.value for m in type(info.default)), name
        assert info.description and info.description.split(".")[0] in (flag.help or ""), name
    # no other module spells out a driver setting's default
    assert SimulationJob(model="m", out="o", interactions="i").replay_clearance == 1.0


@pytest.mark.parametrize("value, match", [
    (0.25, "experiment.simulation.history: expected a non-negative multiple of the 0.5 s step"),
    (-1.0, "experiment.simulation.history: expected a non-negative multiple"),
])
def test_a_bad_history_names_the_key(value, match):
    with pytest.raises(ValueError, match=match):
        parse_config({"experiment": {"simulation": {"history": value}}})
    with pytest.raises(ValueError, match="simulation.levels: 'history' needs replay mode"):
        parse_config({"experiment": {"simulation": {"mode": "live", "levels": "history"}}})
