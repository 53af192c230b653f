from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bridge.env import parallel_env

ROOT = Path(__file__).resolve().parents[2]
PAPER_MODEL = ROOT / "results" / "paper" / "stages" / "learn" / "models" / "qlk.json"


@pytest.fixture(scope="module")
def paper_driver() -> Any:
    """The committed paper-size ql-k model, solved once."""
    from bridge.sim.drivers import load_driver_model

    return load_driver_model(PAPER_MODEL, backend="fast")


@pytest.mark.parametrize("qlk_levels", [{"target": 2}, {}, {"merger": 1}])
def test_parallel_api(paper_driver: Any, qlk_levels: dict[str, int]) -> None:
    from pettingzoo.test import parallel_api_test

    env = parallel_env(model=paper_driver, qlk_levels=qlk_levels, observation="both")
    try:
        assert env.possible_agents == [a for a in ("merger", "target") if a not in qlk_levels]
        parallel_api_test(env, num_cycles=80)
    finally:
        env.close()


def _episode(driver: Any, seed: int) -> tuple[list[Any], Any]:
    env = parallel_env(model=driver, qlk_levels={"target": 2}, observation="continuous")
    try:
        obs, _ = env.reset(seed=seed)
        env.action_space("merger").seed(seed)
        trace: list[Any] = [obs["merger"].tolist()]
        while env.agents:
            obs, rew, term, trunc, info = env.step({"merger": env.action_space("merger").sample()})
            trace.append((obs["merger"].tolist(), rew["merger"], term["merger"], trunc["merger"],
                          info["merger"]["state"]))  # fmt: skip
        return trace, env.log
    finally:
        env.close()


def test_an_episode_against_a_qlk_driver_is_deterministic_under_a_seed(paper_driver: Any) -> None:
    a, log_a = _episode(paper_driver, 7)
    b, log_b = _episode(paper_driver, 7)
    c, _ = _episode(paper_driver, 8)
    assert len(a) >= 3
    assert a == b and log_a.step_rows == log_b.step_rows
    assert a != c
    # the partner is the level-2 ql-k driver: it acted at level 2 at every step it drove
    target_rows = [r for r in log_a.step_rows if r[4] == "target" and r[14] != -1]
    assert target_rows and all(r[15] == 2 for r in target_rows)


def test_observations_and_rewards_follow_the_game(paper_driver: Any) -> None:
    """Grid observation = the mapping's encoding of the continuous one (speed levels from
    the displacement since the last observation); reward = w . phi of that state."""
    from bridge.mapping import GridMap

    env = parallel_env(model=paper_driver, observation="both", weights=[[1.0, 0.0, 0.0],
                                                                        [0.0, 1.0, 2.0]])
    merge, w = paper_driver.merge, np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 2.0]])
    gm = GridMap(merge.grid)
    try:
        obs, info0 = env.reset(seed=3)
        prev = (info0["merger"]["continuous"][0], info0["merger"]["continuous"][2])
        env.action_space("merger").seed(3)
        env.action_space("target").seed(4)
        n = 0
        while env.agents:
            acts = {a: env.action_space(a).sample() for a in env.agents}
            obs, rew, term, _, info = env.step(acts)
            o = obs["merger"]
            assert o == obs["target"] or o["grid"] == obs["target"]["grid"]
            s1, lat1, s2, v1, v2 = (float(v) for v in info["merger"]["continuous"])
            if info["merger"]["left_network"]:  # the last observation stays; no reward
                assert rew == {"merger": 0.0, "target": 0.0} and term["merger"]
                break
            state, _ = gm.cells(s1, lat1, s2, v1, v2, prev=prev)
            prev = (s1, s2)
            assert int(state) == o["grid"] == info["merger"]["state"]
            assert np.allclose(o["continuous"], info["merger"]["continuous"])
            for i, a in enumerate(("merger", "target")):
                assert rew[a] == pytest.approx(float(w[i] @ merge.game.features[i][int(state)]))
            assert term["merger"] == bool(merge.game.terminal[int(state)]) or (
                info["merger"]["left_network"]
            )
            n += 1
        assert n >= 2
    finally:
        env.close()


@pytest.mark.parametrize(("options", "match"), [
    ({"qlk_levels": {"driver": 1}}, "unknown agent"),
    ({"qlk_levels": {"merger": 1, "target": 1}}, "at least one"),
    ({"qlk_levels": {"target": 7}}, "not a solved level"),
    ({"observation": "pixels"}, "observation: expected"),
    ({"weights": [[1.0], [1.0]]}, r"weights\[0\]: expected 3 values"),
])
def test_bad_options_are_clear(paper_driver: Any, options: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parallel_env(model=paper_driver, **options)


def test_the_env_example_runs(tmp_path: Path) -> None:
    outs = []
    for _ in range(2):
        proc = subprocess.run([sys.executable, "examples/env_random_vs_qlk.py", "5"], cwd=ROOT,
                              capture_output=True, text=True, timeout=300)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        outs.append(proc.stdout)
    m = re.match(r"episode: (\d+) steps, merger return (-?[\d.]+), (terminated|truncated)",
                 outs[0])  # fmt: skip
    assert m and int(m.group(1)) >= 1
    assert outs[0] == outs[1]  # seeded
