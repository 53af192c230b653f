"""Dependency order of a transition table: its SCCs by depth, and the table in solve order.

Private to :mod:`benchmarks._baseline.backends.fast` and :mod:`benchmarks._baseline.adjoint`. ``Q[s, :]`` depends only on
``V[s']`` of its successors ``s' = ns[s, a, b]`` (active ``s`` and ``s'`` only: terminal
rows are 0 and a terminal ``V`` is multiplied by ``cont = 0``). The strongly connected
components (SCCs) of that graph, ordered so that every component comes after all
components it depends on, let one pass solve the fixed point
(:mod:`benchmarks._baseline.backends._wavefront`): a component without a cycle is exact in a single
evaluation (its successors are final), a cyclic component (a self-loop, e.g. a stopped
car, or a few states that reach each other) is iterated in place until its change is
``<= eps``. Components of equal *depth* (longest dependency path to a sink) do not
depend on each other and are solved in parallel (``prange``).

On a grid whose cars never move backwards (the merge game) nearly every component is a
single state, so a level costs about one sweep instead of the ~140-240 Jacobi sweeps of
value iteration. On games with a large SCC (random tables) the caller uses Jacobi
instead (:func:`Ordering.suitable`).
"""

from __future__ import annotations

import hashlib
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numba import njit, prange

import benchmarks._baseline.backends._threads  # noqa: F401  (thread policy before the first launch)

__all__ = ["Ordering", "get_ordering", "get_reverse"]

T = TypeVar("T")


@njit(cache=True)
def _tarjan(ns: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, int]:  # pragma: no cover
    """Iterative Tarjan SCC: ``comp[s]`` numbered so successors' components come first."""
    n_s, n_a, n_b = ns.shape
    deg = n_a * n_b
    flat = ns.reshape(n_s, deg)
    index = np.full(n_s, -1, dtype=np.int64)
    low = np.zeros(n_s, dtype=np.int64)
    onstack = np.zeros(n_s, dtype=np.bool_)
    stack = np.empty(n_s, dtype=np.int64)
    cs_node = np.empty(n_s, dtype=np.int64)
    cs_edge = np.empty(n_s, dtype=np.int64)
    comp = np.full(n_s, -1, dtype=np.int64)
    counter = 0
    top = 0
    n_comp = 0
    for root in range(n_s):
        if index[root] >= 0:
            continue
        sp = 0
        cs_node[0] = root
        cs_edge[0] = 0
        index[root] = counter
        low[root] = counter
        counter += 1
        stack[top] = root
        top += 1
        onstack[root] = True
        while sp >= 0:
            v = cs_node[sp]
            e = cs_edge[sp]
            if active[v] and e < deg:
                cs_edge[sp] = e + 1
                w = flat[v, e]
                if not active[w]:
                    continue
                if index[w] < 0:
                    index[w] = counter
                    low[w] = counter
                    counter += 1
                    stack[top] = w
                    top += 1
                    onstack[w] = True
                    sp += 1
                    cs_node[sp] = w
                    cs_edge[sp] = 0
                elif onstack[w] and index[w] < low[v]:
                    low[v] = index[w]
            else:
                if low[v] == index[v]:
                    while True:
                        top -= 1
                        x = stack[top]
                        onstack[x] = False
                        comp[x] = n_comp
                        if x == v:
                            break
                    n_comp += 1
                sp -= 1
                if sp >= 0:
                    u = cs_node[sp]
                    if low[v] < low[u]:
                        low[u] = low[v]
    return comp, n_comp


@njit(cache=True)
def _depths(
    ns: np.ndarray, active: np.ndarray, comp: np.ndarray, n_comp: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
    """Members per component (CSR), cyclic flags and depths (0 = depends on nothing)."""
    n_s, n_a, n_b = ns.shape
    deg = n_a * n_b
    flat = ns.reshape(n_s, deg)
    mptr = np.zeros(n_comp + 1, dtype=np.int64)
    for s in range(n_s):
        mptr[comp[s] + 1] += 1
    for c in range(n_comp):
        mptr[c + 1] += mptr[c]
    fill = mptr[:-1].copy()
    members = np.empty(n_s, dtype=np.int64)
    for s in range(n_s):
        c = comp[s]
        members[fill[c]] = s
        fill[c] += 1
    cyclic = np.zeros(n_comp, dtype=np.bool_)
    depth = np.zeros(n_comp, dtype=np.int64)
    for c in range(n_comp):
        if mptr[c + 1] - mptr[c] > 1:
            cyclic[c] = True
        d = 0
        for m in range(mptr[c], mptr[c + 1]):
            s = members[m]
            if not active[s]:
                continue
            for e in range(deg):
                w = flat[s, e]
                if not active[w]:
                    continue
                cw = comp[w]
                if cw == c:
                    cyclic[c] = True
                elif depth[cw] + 1 > d:
                    d = depth[cw] + 1
        depth[c] = d
    return mptr, members, cyclic, depth


@dataclass(frozen=True)
class Ordering:
    """SCCs of one transition table grouped by depth, and the table in solve order.

    The *solve order* lists the states component by component, components by depth (then
    by their first state): position ``n`` holds state ``perm[n]``. The ordered kernels keep
    their internal arrays (the backed-up values ``bk``, the gradient's ``ext``, the
    adjoint ``mu``) in that order and read successors from :attr:`table`, which is relabelled
    accordingly, so a depth's states are contiguous and their successors (a few depths
    below) are near: the gathers stay in cache at any grid size. Inputs and outputs
    (``q``, ``pi``, ``dq``, ...) keep the caller's state order (read and written via ``perm``).
    All arrays are read-only.
    """

    level_ptr: np.ndarray
    """Components ``j`` in ``level_ptr[d]:level_ptr[d + 1]`` (solve order) have depth ``d``
    ([n_levels + 1])."""
    largest: int
    """Size of the largest component."""
    cyclic_states: np.ndarray
    """States of the cyclic components (the only ones an ordered pass leaves with a
    non-zero residual: every other state is evaluated once from final successors)."""
    perm: np.ndarray
    """Solve order: ``perm[n]`` is the state at position ``n`` ([S], int64)."""
    comp_ptr: np.ndarray
    """Positions ``comp_ptr[j]:comp_ptr[j + 1]`` of the ``j``-th component in solve order
    ([n_comp + 1])."""
    comp_cyclic: np.ndarray
    """``comp_cyclic[j]``: the ``j``-th component has a cycle (needs iterating) ([n_comp])."""
    table: np.ndarray
    """The transition table in solve order: ``table[n, a, b] = inv[ns[perm[n], a, b]]``
    (``inv`` the inverse of ``perm``; same dtype as the table)."""

    @property
    def n_levels(self) -> int:
        """Number of depths (passes of the parallel wavefront)."""
        return int(self.level_ptr.size - 1)

    def suitable(self, n_states: int) -> bool:
        """Whether the ordered solve pays off: small components and wide wavefronts."""
        return self.largest <= 1024 and self.n_levels * 16 <= max(n_states, 16)


@njit(parallel=True, cache=True)
def _relabel(ns: np.ndarray, perm: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """``out[n, a, b] = inv[ns[perm[n], a, b]]`` without temporaries."""
    n_s, n_a, n_b = ns.shape
    inv = np.empty(n_s, dtype=np.int64)
    for n in range(n_s):
        inv[perm[n]] = n
    for n in prange(n_s):
        s = perm[n]
        for a in range(n_a):
            for b in range(n_b):
                out[n, a, b] = inv[ns[s, a, b]]


def _build(ns: np.ndarray, active: np.ndarray) -> Ordering:
    ns = ns.view()
    ns.setflags(write=False)  # one numba specialisation (solve_level passes read-only views)
    comp, n_comp = _tarjan(ns, active)
    mptr, members, cyclic, depth = _depths(ns, active, comp, n_comp)
    first = members[mptr[:-1]] if n_comp else np.zeros(0, dtype=np.int64)
    comp_order = np.lexsort((first, depth)).astype(np.int64)  # by depth, then state index
    counts = np.bincount(depth, minlength=int(depth.max()) + 1 if n_comp else 1)
    level_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    sizes = np.diff(mptr)
    cyc_states = members[np.repeat(cyclic, sizes)].astype(np.int64)
    lens = sizes[comp_order]
    comp_ptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    starts = mptr[:-1][comp_order]
    perm = members[np.repeat(starts - comp_ptr[:-1], lens) + np.arange(comp_ptr[-1])]
    perm = perm.astype(np.int64)
    table = np.empty_like(ns)
    _relabel(ns, perm, table)
    comp_cyclic = cyclic[comp_order]
    out = Ordering(
        level_ptr, int(sizes.max(initial=0)), cyc_states, perm, comp_ptr, comp_cyclic, table
    )
    for arr in (level_ptr, cyc_states, perm, comp_ptr, comp_cyclic, table):
        arr.setflags(write=False)
    return out


_CACHE: dict[tuple[object, ...], tuple[weakref.ref[np.ndarray] | None, Any]] = {}
_CACHE_MAX = 16


def _fingerprint(arr: np.ndarray) -> str:
    """Digest of the shape and about 64k evenly spaced entries (cheap mutation guard)."""
    flat = arr.reshape(-1)
    step = max(1, flat.size // 65536)
    sample = np.ascontiguousarray(flat[::step])
    return hashlib.blake2b(sample.tobytes() + str(arr.shape).encode(), digest_size=16).hexdigest()


def _key(ns: np.ndarray, active: np.ndarray) -> tuple[tuple[object, ...], weakref.ref | None]:
    """Cache key of a table and active set (identity for read-only tables, else contents)."""
    act_key = hashlib.blake2b(np.packbits(active).tobytes(), digest_size=16).hexdigest()
    if not ns.flags.writeable:
        return ("id", id(ns), _fingerprint(ns), act_key), weakref.ref(ns)
    digest = hashlib.blake2b(np.ascontiguousarray(ns).tobytes(), digest_size=16).hexdigest()
    return ("digest", digest, ns.shape, str(ns.dtype), act_key), None


def _cached(kind: str, ns: np.ndarray, active: np.ndarray, build: Callable[[], T]) -> T:
    key, ref = _key(ns, active)
    key = (kind, *key)
    hit = _CACHE.get(key)
    if hit is not None and (hit[0] is None or hit[0]() is ns):
        return hit[1]  # type: ignore[no-any-return]
    value = build()
    for dead in [k for k, (r, _) in _CACHE.items() if r is not None and r() is None]:
        del _CACHE[dead]  # tables that no longer exist
    if len(_CACHE) >= _CACHE_MAX:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (ref, value)
    return value


def get_ordering(ns: np.ndarray, active: np.ndarray) -> Ordering:
    """The :class:`Ordering` of ``ns`` restricted to ``active`` states (cached).

    A read-only table (as :class:`qlk.game.Game` stores it) is cached by identity (weakly,
    as long as it lives, with a sampled fingerprint as a guard); a writeable one by a digest
    of all its contents. ``active`` always enters the key by content.
    """
    return _cached("order", ns, active, lambda: _build(ns, active))


def get_reverse(
    ns: np.ndarray, active: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reverse CSR ``(rptr, rsa, rsb)`` of the active transitions (cached like the ordering)."""
    from benchmarks._baseline.backends._adjoint import build_reverse

    def build() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        view = ns.view()
        view.setflags(write=False)
        n_s, n_a, n_b = ns.shape
        small = n_s * max(n_a, n_b) < 2**31 - 1
        idx = np.zeros(0, dtype=np.int32 if small else np.int64)
        out = build_reverse(view, active, idx)
        for arr in out:
            arr.setflags(write=False)
        return out

    return _cached("reverse", ns, active, build)
