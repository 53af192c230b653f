"""Persistence of learned models as versioned JSON.

A :class:`LearnedModel` holds everything needed to use a learned reward again: the
algorithm, the game's name and the config its factory needs (``qlk.games.make_game(name,
**config)``), the per-agent weights, the rationality, the level set, the smooth-max
settings, the final level posteriors, the training history and, for a model with levels
that change during an interaction (:mod:`qlk.level_dynamics`), the level dynamics. Files are
written atomically; loading checks the schema version and every key.

The level dynamics are the optional key ``level_dynamics``:
``{"model": "switch-uniform", "rho": [rho_1, ..., rho_n], "learned": true}`` (agent ``i``
keeps its level with probability ``1 - rho_i``, else moves to another level uniformly). A
file without it (every file of a fixed-level model, and every older file) is the paper's
model: ``rho = 0``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qlk.atomic import write_atomic
from qlk.game import Game
from qlk.hierarchy import QLKSettings
from qlk.learner import FitResult
from qlk.level_dynamics import check_level_switch, switch_matrix
from qlk.smoothmax import SmoothMax

__all__ = ["SCHEMA_VERSION", "LearnedModel", "load_model", "model_from_fit", "save_model"]

SCHEMA_VERSION = 1
"""Version of the JSON layout written by :func:`save_model`."""

_HISTORY_KEYS = ("objective", "regularised", "marginal_loglik", "grad_norm", "weights")
LEVEL_MODEL = "switch-uniform"
"""The ``level_dynamics.model`` of :func:`qlk.level_dynamics.switch_matrix`."""
NO_LEVELS = ("pr2-maxent", "lf-maxent")
"""Algorithms without a level posterior (no level dynamics)."""


def _finite(values: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{what}: non-finite value")


@dataclass(frozen=True, eq=False)
class LearnedModel:
    """A learned reward model (validated on construction)."""

    algorithm: str
    """Learning algorithm, e.g. ``"qlk"``, ``"pr2-maxent"``, ``"lf-maxent"``."""
    game_name: str
    """Game factory name (``qlk.games.make_game(game_name, **game_config)``)."""
    game_config: dict[str, Any]
    """Keyword arguments of the game factory (JSON-serialisable)."""
    weights: tuple[tuple[float, ...], ...]
    """Per-agent reward weights ``w_i[f]``."""
    rationality: tuple[float, ...]
    """Per-agent lambda."""
    levels: tuple[int, ...]
    """Level set K (axis ``k`` of ``posteriors``)."""
    smooth: SmoothMax
    """Smooth-max settings used in training."""
    posteriors: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)))
    """Final level posteriors ``posteriors[d, i, k]`` of the training demonstrations."""
    history: dict[str, list[Any]] = field(default_factory=dict)
    """Per-iteration training history: lists under ``objective``, ``regularised``,
    ``marginal_loglik``, ``grad_norm`` and ``weights`` (flat theta per iteration)."""
    agent_names: tuple[str, ...] = ()
    """Agent names (optional)."""
    feature_names: tuple[tuple[str, ...], ...] = ()
    """Per-agent feature names (optional)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free JSON-serialisable metadata (seed, metrics, ...)."""
    schema_version: int = SCHEMA_VERSION
    """JSON schema version."""
    level_switch: tuple[float, ...] = ()
    """Switch probability ``rho_i`` of each agent's level chain, or ``()``: levels fixed
    along an interaction (the paper's model, ``rho = 0``)."""
    level_switch_learned: bool = False
    """True if ``level_switch`` was learned (else fixed when the model was fitted)."""

    def __post_init__(self) -> None:
        if self.schema_version != SCHEMA_VERSION:
            raise ValueError(
                f"schema_version: expected {SCHEMA_VERSION}, got {self.schema_version!r}"
            )
        for name in ("algorithm", "game_name"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise TypeError(f"{name}: expected a non-empty string")
        weights = tuple(tuple(float(x) for x in w) for w in self.weights)
        if len(weights) < 2 or any(len(w) == 0 for w in weights):
            raise ValueError("weights: expected one non-empty weight vector per agent (n >= 2)")
        _finite(np.concatenate([np.array(w) for w in weights]), "weights")
        object.__setattr__(self, "weights", weights)
        n = len(weights)
        lam = tuple(float(x) for x in self.rationality)
        if len(lam) != n or not all(math.isfinite(x) and x > 0 for x in lam):
            raise ValueError(f"rationality: expected {n} finite values > 0, got {lam}")
        object.__setattr__(self, "rationality", lam)
        levels = tuple(int(k) for k in self.levels)
        if not levels or any(k < 0 for k in levels) or len(set(levels)) != len(levels):
            raise ValueError(f"levels: expected distinct non-negative ints, got {levels}")
        object.__setattr__(self, "levels", levels)
        if not isinstance(self.smooth, SmoothMax):
            raise TypeError(f"smooth: expected a SmoothMax, got {type(self.smooth).__name__}")
        post = np.asarray(self.posteriors, dtype=np.float64)
        if post.size == 0:
            post = np.zeros((0, n, len(levels)))
        if post.ndim != 3 or post.shape[1:] != (n, len(levels)):
            raise ValueError(
                f"posteriors: expected shape [D, {n}, {len(levels)}], got {post.shape}"
            )
        _finite(post, "posteriors")
        object.__setattr__(self, "posteriors", post)
        if self.agent_names and len(self.agent_names) != n:
            raise ValueError(f"agent_names: expected {n} names, got {len(self.agent_names)}")
        object.__setattr__(self, "agent_names", tuple(str(a) for a in self.agent_names))
        if self.feature_names:
            fn = tuple(tuple(str(f) for f in names) for names in self.feature_names)
            if len(fn) != n or any(len(f) != len(w) for f, w in zip(fn, weights)):
                raise ValueError("feature_names: expected one name per weight of every agent")
            object.__setattr__(self, "feature_names", fn)
        self._check_level_dynamics(n, len(levels))
        if not isinstance(self.history, Mapping):
            raise TypeError("history: expected a mapping of lists")
        for key in ("game_config", "history", "extra"):
            try:
                json.dumps(getattr(self, key), allow_nan=False)
            except (TypeError, ValueError) as exc:
                raise TypeError(f"{key}: not JSON-serialisable ({exc})") from exc

    def _check_level_dynamics(self, n: int, n_levels: int) -> None:
        """Validate ``level_switch`` (``ValueError`` naming ``level_dynamics``)."""
        if not self.level_switch:
            object.__setattr__(self, "level_switch", ())
            return
        if self.algorithm in NO_LEVELS:
            raise ValueError(f"level_dynamics: algorithm {self.algorithm!r} has no levels "
                             "that could switch")  # fmt: skip
        if n_levels < 2:
            raise ValueError("level_dynamics: the level set has one level; nothing to switch to")
        rho = check_level_switch(list(self.level_switch), n, "level_dynamics.rho")
        object.__setattr__(self, "level_switch", tuple(float(x) for x in rho))
        if not isinstance(self.level_switch_learned, bool):
            raise ValueError("level_dynamics.learned: expected true or false")

    @property
    def rho(self) -> np.ndarray:
        """``rho[i]``: the switch probabilities (zeros for a fixed-level model)."""
        n = len(self.weights)
        return np.array(self.level_switch) if self.level_switch else np.zeros(n)

    def transition(self) -> np.ndarray:
        """``transition[i, k, l]`` of each agent's level chain (the identity: fixed levels)."""
        return switch_matrix(self.rho, len(self.levels))

    @property
    def theta(self) -> np.ndarray:
        """The flat weight vector ``[w_1, ..., w_n]``."""
        return np.concatenate([np.array(w) for w in self.weights])

    def settings(self, **overrides: Any) -> QLKSettings:
        """The :class:`QLKSettings` of this model (keyword overrides, e.g. ``backend``)."""
        kw: dict[str, Any] = {
            "levels": self.levels,
            "rationality": self.rationality,
            "smooth": self.smooth,
        }
        kw.update(overrides)
        return QLKSettings(**kw)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary (the file layout)."""
        return {
            "schema_version": self.schema_version,
            "algorithm": self.algorithm,
            "game_name": self.game_name,
            "game_config": self.game_config,
            "weights": [list(w) for w in self.weights],
            "rationality": list(self.rationality),
            "levels": list(self.levels),
            "smooth": {
                "kind": self.smooth.kind,
                "temperature": self.smooth.temperature,
                "kappa": self.smooth.kappa,
            },
            "posteriors": self.posteriors.tolist(),
            "history": self.history,
            "agent_names": list(self.agent_names),
            "feature_names": [list(f) for f in self.feature_names],
            "extra": self.extra,
            **({"level_dynamics": {
                "model": LEVEL_MODEL, "rho": list(self.level_switch),
                "learned": self.level_switch_learned,
            }} if self.level_switch else {}),
        }  # fmt: skip

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<dict>") -> LearnedModel:
        """Rebuild from :meth:`to_dict` output.

        Raises:
            ValueError: naming ``source`` and the key for a wrong schema version, a missing
                key or a bad value.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"{source}: expected a JSON object at top level")
        version = data.get("schema_version")
        if version != SCHEMA_VERSION:
            raise ValueError(
                f"{source}: key 'schema_version': expected {SCHEMA_VERSION}, got {version!r}"
            )
        required = ("algorithm", "game_name", "game_config", "weights", "rationality", "levels")
        for key in (*required, "smooth"):
            if key not in data:
                raise ValueError(f"{source}: missing key {key!r}")
        sm = data["smooth"]
        try:
            smooth = SmoothMax(
                kind=sm["kind"], temperature=sm.get("temperature"), kappa=sm.get("kappa", 100.0)
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{source}: key 'smooth': {exc}") from exc
        switch, learned = _level_dynamics(data.get("level_dynamics"), source)
        try:
            return cls(
                algorithm=data["algorithm"],
                game_name=data["game_name"],
                game_config=dict(data["game_config"]),
                weights=tuple(tuple(w) for w in data["weights"]),
                rationality=tuple(data["rationality"]),
                levels=tuple(data["levels"]),
                smooth=smooth,
                posteriors=np.array(data.get("posteriors", []), dtype=np.float64),
                history=dict(data.get("history", {})),
                agent_names=tuple(data.get("agent_names", ())),
                feature_names=tuple(tuple(f) for f in data.get("feature_names", ())),
                extra=dict(data.get("extra", {})),
                level_switch=switch,
                level_switch_learned=learned,
            )
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: {exc}") from exc


def _level_dynamics(value: Any, source: str) -> tuple[tuple[float, ...], bool]:
    """``(rho, learned)`` of a file's ``level_dynamics`` key (absent: fixed levels).

    Raises:
        ValueError: naming ``source`` and the key for a malformed entry.
    """
    if value is None:
        return (), False
    if not isinstance(value, Mapping) or value.get("model") != LEVEL_MODEL:
        raise ValueError(f"{source}: key 'level_dynamics': expected an object with model "
                         f"{LEVEL_MODEL!r}, got {value!r}")  # fmt: skip
    rho = value.get("rho")
    if not isinstance(rho, list) or not rho:
        raise ValueError(f"{source}: key 'level_dynamics.rho': expected one probability per "
                         f"agent, got {rho!r}")  # fmt: skip
    learned = value.get("learned", False)
    if not isinstance(learned, bool):
        raise ValueError(f"{source}: key 'level_dynamics.learned': expected true or false")
    try:
        rho_t = tuple(float(x) for x in rho)
    except (TypeError, ValueError):
        raise ValueError(f"{source}: key 'level_dynamics.rho': expected numbers, "
                         f"got {rho!r}") from None  # fmt: skip
    return rho_t, learned


def model_from_fit(
    fit: FitResult,
    game: Game,
    settings: QLKSettings,
    *,
    algorithm: str = "qlk",
    game_config: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> LearnedModel:
    """Package a :class:`~qlk.learner.FitResult` as a :class:`LearnedModel`."""
    hist = fit.history
    history = {
        "objective": hist.objective.tolist(),
        "regularised": [r.regularised for r in hist.records],
        "marginal_loglik": hist.marginal_loglik.tolist(),
        "grad_norm": [r.grad_norm for r in hist.records],
        "weights": hist.weights.tolist(),
    }
    assert set(history) == set(_HISTORY_KEYS)
    if fit.level_switch_learned:
        history["level_switch"] = hist.level_switch.tolist()
    return LearnedModel(
        algorithm=algorithm,
        game_name=game.name,
        game_config=dict(game_config or {}),
        weights=tuple(tuple(float(x) for x in w) for w in fit.weights),
        rationality=settings.rationalities(game.n_agents),
        levels=fit.levels,
        smooth=settings.smooth,
        posteriors=fit.posterior,
        history=history,
        agent_names=game.agent_names,
        feature_names=game.feature_names,
        extra=dict(extra or {}),
        level_switch=() if fit.level_switch is None else tuple(fit.level_switch.tolist()),
        level_switch_learned=fit.level_switch_learned,
    )


def save_model(path: str | os.PathLike[str], model: LearnedModel) -> Path:
    """Write ``model`` as JSON to ``path`` atomically (temp file + ``os.replace``)."""
    text = json.dumps(model.to_dict(), indent=1, allow_nan=False)
    return write_atomic(path, text + "\n")


def load_model(path: str | os.PathLike[str]) -> LearnedModel:
    """Read a model written by :func:`save_model`.

    Raises:
        ValueError: corrupt JSON (with line), wrong schema version, missing or bad keys;
            the message names the file.
        FileNotFoundError: if ``path`` does not exist.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a model file (not UTF-8 text: {exc.reason} at byte "
                         f"{exc.start})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: corrupt JSON at line {exc.lineno}: {exc.msg}") from exc
    return LearnedModel.from_dict(data, source=str(path))
