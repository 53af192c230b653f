"""The dependency order and the ordered level solves under one name.

The ordering lives in :mod:`benchmarks._baseline.backends._dependency_order`, the ordered solves in
:mod:`benchmarks._baseline.backends._wavefront`; this module re-exports both for callers that import
them from here.
"""

from __future__ import annotations

from benchmarks._baseline.backends._dependency_order import _CACHE, Ordering, get_ordering, get_reverse
from benchmarks._baseline.backends._wavefront import wave_grad, wave_value

__all__ = ["_CACHE", "Ordering", "get_ordering", "get_reverse", "wave_grad", "wave_value"]
