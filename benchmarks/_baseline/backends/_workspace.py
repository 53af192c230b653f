"""Scratch arrays that survive between evaluations (private to the fast path).

Every objective evaluation needs the same large temporaries (at 1,000,000 states with 10
actions one ``[S, A]`` float64 array is 80 MB). Allocated afresh each time, arrays above
glibc's mmap threshold (at most 32 MB) are mapped and unmapped on every call, and the
kernel zero-fills each of their pages on first touch; a sparse write into a fresh
huge-page-backed array (``np.add.at`` of the demonstration sources) zero-fills a 2 MB page
per touched row. Measured here (``benchmarks``), this made the non-kernel part of an
evaluation grow 8x from 250,000 to 1,000,000 states. Reusing the buffers removes it.

Buffers are kept per thread (:class:`threading.local`), per ``name`` one for each of the
:data:`PER_NAME` most recently used shapes (games evaluated in turn, e.g. the benchmark's
round-robin over grid sizes, keep theirs). :func:`clear_scratch` releases them all. A name
must not be in use twice at once; the callers use distinct names for arrays alive at the
same time.
"""

from __future__ import annotations

import threading

import numpy as np

__all__ = ["clear_scratch", "scratch", "scratch_bytes"]

_LOCAL = threading.local()

PER_NAME = 4
"""Shapes (or dtypes) kept per buffer name, least recently used dropped first."""

_Key = tuple[str, tuple[int, ...], str]


def _pool() -> dict[_Key, np.ndarray]:
    pool: dict[_Key, np.ndarray] | None = getattr(_LOCAL, "pool", None)
    if pool is None:
        pool = {}
        _LOCAL.pool = pool
    return pool


def scratch(
    name: str, shape: tuple[int, ...], dtype: type = np.float64, *, zero: bool = False
) -> np.ndarray:
    """The reusable buffer ``name`` of ``shape`` and ``dtype`` (contents undefined unless ``zero``).

    The buffer stays owned by the pool: it is overwritten by the next request for ``name``
    on this thread, so callers must copy anything they return to their own callers.
    """
    pool = _pool()
    key = (name, tuple(int(n) for n in shape), np.dtype(dtype).str)
    arr = pool.pop(key, None)
    if arr is None:
        same = [k for k in pool if k[0] == name]
        for old in same[: max(0, len(same) - PER_NAME + 1)]:
            del pool[old]  # least recently used first (dicts keep insertion order)
        arr = np.empty(key[1], dtype=dtype)
    pool[key] = arr  # (re)inserted last: most recently used
    if zero:
        arr.fill(0)
    return arr


def scratch_bytes() -> int:
    """Bytes held by this thread's buffers."""
    return int(sum(a.nbytes for a in _pool().values()))


def clear_scratch() -> None:
    """Release this thread's buffers."""
    _pool().clear()
