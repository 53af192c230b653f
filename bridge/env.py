"""A PettingZoo ``ParallelEnv`` of the SUMO merge: RL agents against learned ql-k drivers.

``bridge.env.parallel_env(**options)`` (PettingZoo's module convention) makes a
:class:`MergeParallelEnv`. An episode is one merge interaction in SUMO traffic:

* :meth:`~MergeParallelEnv.reset` (re)loads SUMO with the episode's seed, lets the
  background traffic run for ``warmup`` seconds, and inserts a merge pair (the ``merger``
  in the ending lane, the ``target`` car in the target lane) at a start drawn from the
  episode's generator (``start``: ranges of ``s1`` [m], the gap ``s2 - s1`` [m] and both
  speeds [m/s], in the merge frame). Background cars too close to it are removed as in
  replay (``replay_clearance``).
* Agents are ``merger`` and ``target``. An agent named in ``qlk_levels`` is instead driven
  by the model's ql-k driver at that level (it is then not an agent of the env); the
  other traffic is SUMO's.
* Observation of every agent: the pair's grid state ``s`` (``Discrete(S)``,
  :meth:`qlk.games.merge.MergeGrid.encode`), with ``observation="continuous"`` the
  continuous state ``(s1, lat1, s2, v1, v2)`` [m, m, m, m/s, m/s] (``Box``), with
  ``"both"`` a ``Dict`` of the two.
* Actions: the merge game's, ``Discrete(2 * n_acc)`` for the merger (``a1 = lon * 2 +
  lat``) and ``Discrete(n_acc)`` for the target car; they are applied to SUMO by the
  co-simulation engine (:class:`bridge.sim.engine.CoSimEngine`), exactly as learned
  drivers are.
* Reward of agent ``i`` for the step into ``s'``: ``R_i(s') = w_i . phi_i(s')`` (paper
  Sec. III), ``w_i`` the model's learned weights or the user's ``weights``.
* An episode terminates when ``s'`` is terminal in the game (collision, ran out of road,
  both cars past the grid) or a car left the network, and is truncated after
  ``max_steps`` steps.

Same ``reset(seed=...)``, same actions: the same observations, rewards and logs
(SUMO's ``--seed``, the start and the ql-k drivers' choices all come from that seed).
libsumo holds one simulation per process: close an env before making the next, or use
``connection="traci"``.
"""

from __future__ import annotations

import contextlib
import functools
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from bridge.sim.drivers import (
    DriverModel,
    LevelBelief,
    Observation,
    QlkController,
    load_driver_model,
)
from bridge.sim.engine import (
    CONNECTIONS,
    CarState,
    CoSimEngine,
    PairSpec,
    SumoConnection,
    open_sumo,
)
from bridge.sim.jobs import scenario_sumo_args
from bridge.sim.runinfo import CoSimResult, CoSimSettings, PairControl

__all__ = ["AGENTS", "MergeParallelEnv", "parallel_env"]

AGENTS = ("merger", "target")
OBSERVATIONS = ("grid", "continuous", "both")
_PID = "episode"


def parallel_env(**options: Any) -> MergeParallelEnv:
    """The merge env (options: :class:`MergeParallelEnv`)."""
    return MergeParallelEnv(**options)


class _External:
    """The controller of an RL agent: plays the action the env was given for this step."""

    def __init__(self) -> None:
        self.action: int | None = None
        self.seen: int | None = None

    def choose(self, obs: Observation, rng: np.random.Generator) -> int:
        self.seen = obs.state
        assert self.action is not None, "an agent's action is set before the engine steps"
        return self.action


def _check_options(
    qlk_levels: dict[str, int], observation: str, connection: str, max_steps: int
) -> None:
    """Reject an unknown agent, observation or connection and ``max_steps < 1``."""
    for name in qlk_levels:
        if name not in AGENTS:
            raise ValueError(f"qlk_levels: unknown agent {name!r}; expected {AGENTS}")
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation: expected one of {OBSERVATIONS}, got {observation!r}")
    if connection not in CONNECTIONS:
        raise ValueError(f"connection: expected one of {CONNECTIONS}, got {connection!r}")
    if int(max_steps) < 1:
        raise ValueError(f"max_steps: expected >= 1, got {max_steps}")


def _reward_weights(w: Any, features: Any) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's reward weights as arrays, one per feature of its car."""
    weights = (np.asarray(w[0], dtype=np.float64), np.asarray(w[1], dtype=np.float64))
    for i in range(2):
        n_f = features[i].shape[1]
        if weights[i].shape != (n_f,):
            raise ValueError(f"weights[{i}]: expected {n_f} values, got shape {weights[i].shape}")
    return weights


class MergeParallelEnv(ParallelEnv):  # type: ignore[misc]
    """The SUMO merge as a PettingZoo parallel env (module doc).

    Args:
        model: learned ql-k (or PR2) model JSON, ``LearnedModel`` or ``DriverModel``.
        qlk_levels: agents driven by the model's ql-k driver, with their level, e.g.
            ``{"target": 2}``.
        observation: ``"grid"``, ``"continuous"`` or ``"both"``.
        weights: reward weights per agent (default: the model's).
        max_steps: steps after which an episode is truncated.
        warmup: background traffic time before the pair is inserted [s].
        start: ranges ``s1``, ``gap`` (``s2 - s1``), ``v1``, ``v2`` of the start (merge
            frame [m], speeds [m/s]); default: ``s1`` in the first 20 m of the grid.
        scenario: shipped scenario (or ``net`` and ``routes``).
        net: SUMO network (with ``routes``) instead of the scenario.
        routes: SUMO routes.
        connection: ``libsumo`` (default, one env per process) or ``traci``.
        action: the ql-k drivers' ``"sample"`` or ``"argmax"``.
        replay_clearance: headway [s] cleared of background cars around the pair at insertion.
        backend: Bellman backend solving the model.
        sumo_extra: extra SUMO options.
    """

    metadata = {"name": "qlk_sumo_merge_v0", "render_modes": []}

    def __init__(
        self,
        *,
        model: Any,
        qlk_levels: dict[str, int] | None = None,
        observation: str = "grid",
        weights: Any = None,
        max_steps: int = 60,
        warmup: float = 30.0,
        start: dict[str, tuple[float, float]] | None = None,
        scenario: str = "dr_chn_merging_zs",
        net: str | Path | None = None,
        routes: str | Path | None = None,
        connection: str = "libsumo",
        action: str = "sample",
        replay_clearance: float = 1.0,
        backend: str = "fast",
        sumo_extra: tuple[str, ...] = (),
    ) -> None:
        import sumo_scenarios

        qlk_levels = dict(qlk_levels or {})
        _check_options(qlk_levels, observation, connection, max_steps)
        self.driver: DriverModel = (
            model if isinstance(model, DriverModel) else load_driver_model(model, backend=backend)
        )
        if self.driver.hierarchy is None:
            raise ValueError(f"model: a {self.driver.algorithm} model has no ql-k levels to drive")
        solved = len(self.driver.hierarchy.pi[0])
        for name, k in qlk_levels.items():
            if not 0 <= int(k) < solved:
                raise ValueError(f"qlk_levels[{name!r}]: {k} is not a solved level 0..{solved - 1}")
        self.merge = self.driver.merge
        cfg = self.cfg = self.merge.config
        self.weights = _reward_weights(
            self.driver.model.weights if weights is None else weights, self.merge.game.features
        )
        self.qlk_levels = {k: int(v) for k, v in qlk_levels.items()}
        self.possible_agents = [a for a in AGENTS if a not in self.qlk_levels]
        if not self.possible_agents:
            raise ValueError("qlk_levels: at least one of merger and target must be an agent")
        self.agents: list[str] = []
        self.observation = observation
        self.max_steps, self.warmup = int(max_steps), float(warmup)
        lo1 = cfg.x1_min + 5.0
        self.start = {"s1": (lo1, lo1 + 20.0), "gap": (-8.0, 8.0), "v1": (6.0, 9.0),
                      "v2": (6.0, 9.0), **(start or {})}  # fmt: skip
        self.frame = (
            sumo_scenarios.merge_zone(net) if net is not None
            else sumo_scenarios.get(scenario).merge_zone()
        )  # fmt: skip
        self._scenario, self._net, self._routes = scenario, net, routes
        self._extra = tuple(sumo_extra)
        self.connection, self.action_mode = connection, action
        self.replay_clearance = float(replay_clearance)
        n_acc = len(cfg.accelerations)
        self._act = {"merger": spaces.Discrete(2 * n_acc), "target": spaces.Discrete(n_acc)}
        grid = spaces.Discrete(cfg.n_states)
        cont = spaces.Box(-np.inf, np.inf, shape=(5,), dtype=np.float32)
        obs_space = {"grid": grid, "continuous": cont,
                     "both": spaces.Dict({"grid": grid, "continuous": cont})}[observation]
        self._obs = dict.fromkeys(AGENTS, obs_space)
        self._stack = contextlib.ExitStack()
        self._conn: SumoConnection | None = None
        self._seeds = np.random.default_rng()
        self._ext = {a: _External() for a in AGENTS}
        self.engine: CoSimEngine | None = None
        self._state = 0
        self._cont: tuple[float, float, float, float, float] = (0.0,) * 5
        self._k = 0

    @functools.cache  # noqa: B019 - PettingZoo asks for the same object
    def observation_space(self, agent: str) -> spaces.Space:
        """The observation space of an agent (the same object on every call)."""
        return self._obs[agent]

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space:
        """The action space of an agent: the merge game's actions of its car."""
        return self._act[agent]

    def _factory(self, pid: str, spec: PairSpec | None) -> PairControl:
        h = self.driver.hierarchy
        ctrl: list[Any] = []
        for car, name in enumerate(AGENTS, start=1):
            if name in self.qlk_levels:
                ctrl.append(QlkController(h.pi[car - 1], car=car, level=self.qlk_levels[name],
                                          action=self.action_mode))  # fmt: skip
            else:
                ctrl.append(self._ext[name])
        lv = self.driver.levels
        beliefs = (LevelBelief([h.pi[0][k] for k in lv], levels=lv),
                   LevelBelief([h.pi[1][k] for k in lv], levels=lv))  # fmt: skip
        levels = (self.qlk_levels.get("merger"), self.qlk_levels.get("target"))
        return PairControl(ctrl[0], ctrl[1], beliefs, levels, "fixed")

    def _open(self, seed: int) -> SumoConnection:
        args = scenario_sumo_args(self._scenario, seed=seed, net=self._net, routes=self._routes,
                                  extra=self._extra)  # fmt: skip
        if self._conn is None:
            self._conn = self._stack.enter_context(
                open_sumo(args, connection=self.connection, step_length=self.cfg.step)
            )
        else:
            self._conn.load(args)
        return self._conn

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Start an episode: (re)load SUMO, warm up, insert the pair; observations, infos."""
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        episode_seed = int(self._seeds.integers(0, 2**31 - 1))
        conn = self._open(episode_seed)
        while conn.time() < self.warmup - 1e-9:
            conn.step()
        rng = np.random.default_rng(episode_seed)
        st = self.start
        s1 = float(rng.uniform(*st["s1"]))
        s2 = s1 + float(rng.uniform(*st["gap"]))
        v1, v2 = float(rng.uniform(*st["v1"])), float(rng.uniform(*st["v2"]))
        x1, y1, _ = self.frame.from_merge_frame(s1, 0.0)
        x2, y2, _ = self.frame.from_merge_frame(s2, self.frame.lane_offset)  # target centre
        t = conn.time()
        spec = PairSpec(_PID, t, CarState(float(x1), float(y1), v1),
                        CarState(float(x2), float(y2), v2), self.max_steps + 1)  # fmt: skip
        settings = CoSimSettings(
            run_id="env", algorithm=self.driver.algorithm, release_after=self.max_steps + 1,
            replay_clearance=self.replay_clearance,
        )  # fmt: skip
        self.engine = CoSimEngine(
            conn, self.frame, self.merge, pairs=[spec], factory=self._factory, settings=settings,
            rng=rng, n_levels=self.driver.n_levels,
        )  # fmt: skip
        self.engine.insert_due(t)
        seen = self.engine.observe(_PID)
        if seen is None:  # pragma: no cover - insert_car places both cars at once
            raise RuntimeError("reset: the inserted pair is not in the network")
        self._state, self._cont = seen
        cont = self._cont
        self._k = 0
        self.agents = list(self.possible_agents)
        obs = self._observations(self._state, cont)
        return obs, {a: self._info(self._state, cont, t) for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict[str, Any], ...]:
        """Apply the agents' actions for one 0.5 s step (module doc)."""
        if self.engine is None or not self.agents:
            raise ValueError("step: call reset() first (the episode is over)")
        for a in self.agents:
            if a not in actions:
                raise ValueError(f"actions: no action for agent {a!r}")
            act = int(actions[a])
            if not self._act[a].contains(act):
                raise ValueError(f"actions[{a!r}]: {act} is not in {self._act[a]}")
            self._ext[a].action = act
        conn = self.engine.conn
        self.engine.step(conn.time())
        for a in self.agents:  # invariant: the engine acted on the state the agents saw
            assert self._ext[a].seen == self._state, (self._ext[a].seen, self._state)
            self._ext[a].action = None
        conn.step()
        self._k += 1
        t = conn.time()
        seen = self.engine.observe(_PID)
        left = seen is None
        if seen is not None:  # a car that left: the last observation stays
            self._state, self._cont = seen
        s, cont = self._state, self._cont
        game = self.merge.game
        terminated = left or bool(game.terminal[s])
        truncated = not terminated and self._k >= self.max_steps
        agents = self.agents
        rew = {a: (0.0 if left else float(self.weights[i] @ game.features[i][s]))
               for i, a in enumerate(AGENTS) if a in agents}  # fmt: skip
        obs = self._observations(s, cont)
        infos = {a: {**self._info(s, cont, t), "left_network": left} for a in agents}
        terms = dict.fromkeys(agents, terminated)
        truncs = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.engine.release_all()
            self.agents = []
        return obs, rew, terms, truncs, infos

    def _observations(self, s: int, cont: tuple[float, ...]) -> dict[str, Any]:
        c = np.asarray(cont, dtype=np.float32)
        one: Any = {"grid": int(s), "continuous": c, "both": {"grid": int(s), "continuous": c}}
        return {a: one[self.observation] for a in self.agents}

    def _info(self, s: int, cont: tuple[float, ...], t: float) -> dict[str, Any]:
        assert self.engine is not None
        ap = self.engine.active.get(_PID)
        return {"state": int(s), "continuous": tuple(float(v) for v in cont), "time": t,
                "step": self._k, "collision": bool(ap.collision) if ap else False}  # fmt: skip

    @property
    def log(self) -> CoSimResult | None:
        """The episode's co-simulation log (the rows of ``steps.csv``), if one ran."""
        return None if self.engine is None else self.engine.result(self._k)

    def state(self) -> np.ndarray:
        """The global state: the pair's continuous state ``(s1, lat1, s2, v1, v2)``."""
        if self.engine is None or _PID not in self.engine.active:
            return np.full(5, np.nan)
        seen = self.engine.observe(_PID)
        return np.full(5, np.nan) if seen is None else np.asarray(seen[1])

    def render(self) -> None:
        """No rendering (watch SUMO with ``qlk-sumo simulate --gui``)."""
        return None

    def close(self) -> None:
        """Close SUMO (idempotent)."""
        self._stack.close()
        self._conn = None
        self.engine = None
        self.agents = []
