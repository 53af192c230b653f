"""qlk: cognition-aware multi-agent inverse reinforcement learning (quantal level-k).

Tian, Tomizuka and Sun, "Learning Human Rewards by Inferring Their Latent
Intelligence Levels in Multi-Agent Games", IROS 2021. This package is pure
numpy/scipy/numba and never imports SUMO.
"""

from qlk.backends import Backend, LevelSolution, get_backend
from qlk.demonstration import Demonstration, sample_demonstration, validate_demonstration
from qlk.game import Game
from qlk.hierarchy import (
    Hierarchy,
    QLKSettings,
    quantal_policy,
    solve_hierarchy,
)
from qlk.inference import LevelPosterior, level_posterior
from qlk.objective import ObjectiveResult, objective
from qlk.smoothmax import SmoothMax, smooth_max, smooth_max_weights

__all__ = [
    "Backend",
    "Demonstration",
    "Game",
    "Hierarchy",
    "LevelPosterior",
    "LevelSolution",
    "ObjectiveResult",
    "QLKSettings",
    "SmoothMax",
    "get_backend",
    "level_posterior",
    "objective",
    "quantal_policy",
    "sample_demonstration",
    "smooth_max",
    "smooth_max_weights",
    "solve_hierarchy",
    "validate_demonstration",
]
