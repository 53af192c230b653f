"""qlk: cognition-aware multi-agent inverse reinforcement learning (quantal level-k).

Tian, Tomizuka and Sun, "Learning Human Rewards by Inferring Their Latent
Intelligence Levels in Multi-Agent Games", IROS 2021. This package is pure
numpy/scipy/numba and never imports SUMO.
"""

from qlk.game import Game

__all__ = ["Game"]
