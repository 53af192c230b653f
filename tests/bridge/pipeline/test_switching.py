"""Level dynamics in experiment files: the settings, their errors, the switching runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from bridge.pipeline.config import parse_config
from bridge.pipeline.switching import sub_config, sub_dir

DRIVERS = {"weights": [[10.0, -5.0, 30.0], [5.0, -10.0, 30.0]]}


def _cfg(**sections: Any) -> Any:
    return parse_config({"experiment": {"output": "out/x", **sections}})


@pytest.mark.parametrize(("sections", "message"), [
    ({"learner": {"level_switch": 1.0}}, "experiment.learner.level_switch: expected"),
    ({"learner": {"level_switch": -0.1}}, "experiment.learner.level_switch: expected"),
    ({"learner": {"level_switch": "often"}}, "experiment.learner.level_switch: expected"),
    ({"learner": {"level_switch": 0.1, "algorithms": ["pr2", "lf"]}},
     "experiment.learner.level_switch: algorithms"),
    ({"learner": {"level_switch": "shared", "levels": [1]}},
     "experiment.learner.level_switch: the level set has one level"),
    ({"drivers": {**DRIVERS, "level_switch": 1.0}}, "experiment.drivers.level_switch"),
    ({"switching": {"recordings": [0.1]}}, "experiment.switching.recordings: needs known"),
    ({"switching": {"recordings": [0.0, 1.5]}, "drivers": DRIVERS},
     "experiment.switching.recordings"),
    ({"switching": {"recordings": [0.1]}, "drivers": DRIVERS},
     "experiment.learner.level_switch: a switching experiment"),
])  # fmt: skip
def test_bad_level_dynamics_are_one_line_naming_the_key(sections: Any, message: str) -> None:
    with pytest.raises(ValueError, match=message) as err:
        _cfg(**sections)
    assert "\n" not in str(err.value)


def test_level_dynamics_at_their_default_leave_the_manifests_as_they_were() -> None:
    cfg = _cfg(drivers=DRIVERS)
    assert "level_switch" not in cfg.section("learner")
    assert "level_switch" not in cfg.section("drivers")
    on = _cfg(drivers={**DRIVERS, "level_switch": 0.1}, learner={"level_switch": "learn"})
    assert on.section("learner")["level_switch"] == "learn"
    assert on.section("drivers")["level_switch"] == 0.1


def test_each_recording_and_model_is_an_ordinary_experiment() -> None:
    cfg = _cfg(drivers=DRIVERS, learner={"level_switch": "shared", "algorithms": ["qlk"]},
               switching={"recordings": [0.0, 0.1]})  # fmt: skip
    fixed, markov = sub_config(cfg, 0.1, "fixed"), sub_config(cfg, 0.1, "markov")
    assert Path(fixed.output) == sub_dir(Path("out/x"), 0.1, "fixed") == Path(
        "out/x/stages/rho0.1_fixed")
    assert fixed.drivers.level_switch == markov.drivers.level_switch == 0.1
    assert fixed.learner.level_switch == 0.0 and markov.learner.level_switch == "shared"
    assert not fixed.switching.enabled and not markov.switching.enabled
    # both models of a recording share it: the same recording and extraction settings
    assert fixed.section("drivers") == markov.section("drivers")
    assert fixed.section("data") == markov.section("data")
    assert fixed.section("learner") != markov.section("learner")
