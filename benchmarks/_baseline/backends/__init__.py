"""Bellman kernels for the ql-k hierarchy, chosen in one place (:func:`get_backend`).

* ``"reference"``: plain vectorised numpy (:mod:`benchmarks._baseline.backends.reference`), the yardstick.
* ``"fast"``: numba kernels (:mod:`benchmarks._baseline.backends.fast`), same ``solve_level`` contract.
"""

from __future__ import annotations

import importlib
from typing import cast

from benchmarks._baseline.backends.base import Backend, LevelSolution

__all__ = ["BACKENDS", "Backend", "LevelSolution", "get_backend"]

BACKENDS: tuple[str, ...] = ("reference", "fast")
"""Names accepted by :func:`get_backend`."""


def get_backend(name: str = "reference") -> Backend:
    """Return the backend called ``name`` (imported lazily).

    Raises:
        ValueError: for an unknown name.
    """
    if name not in BACKENDS:
        raise ValueError(f"backend: unknown backend {name!r}; expected one of {list(BACKENDS)}")
    module = importlib.import_module(f"benchmarks._baseline.backends.{name}")
    return cast(Backend, module)
