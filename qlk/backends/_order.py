"""Dependency order of a transition table, and level solves that follow it (eq. 3, 6-7).

Private to :mod:`qlk.backends.fast`. ``Q[s, :]`` depends only on ``V[s']`` of its
successors ``s' = ns[s, a, b]`` (active ``s`` and ``s'`` only: terminal rows are 0 and a
terminal ``V`` is multiplied by ``cont = 0``). The strongly connected components (SCCs) of
that graph, ordered so that every component comes after all components it depends on,
let one pass solve the fixed point: a component without a cycle is exact in a single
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

import qlk.backends._threads  # noqa: F401  (thread policy before the first launch)
from qlk.backends._kernels import smooth_row

__all__ = ["Ordering", "get_ordering", "get_reverse", "wave_grad", "wave_value"]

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
    """SCCs of one transition table grouped by depth (index arrays, all read-only)."""

    mptr: np.ndarray
    """``members[mptr[c]:mptr[c + 1]]`` are the states of component ``c`` ([n_comp + 1])."""
    members: np.ndarray
    """States grouped by component ([S])."""
    cyclic: np.ndarray
    """``cyclic[c]``: component ``c`` has a cycle (needs iterating) ([n_comp], bool)."""
    level_ptr: np.ndarray
    """``comp_order[level_ptr[d]:level_ptr[d + 1]]`` are the components of depth ``d``."""
    comp_order: np.ndarray
    """Components sorted by depth ([n_comp])."""
    largest: int
    """Size of the largest component."""
    cyclic_states: np.ndarray
    """States of the cyclic components (the only ones an ordered pass leaves with a
    non-zero residual: every other state is evaluated once from final successors)."""

    @property
    def n_levels(self) -> int:
        """Number of depths (passes of the parallel wavefront)."""
        return int(self.level_ptr.size - 1)

    def suitable(self, n_states: int) -> bool:
        """Whether the ordered solve pays off: small components and wide wavefronts."""
        return self.largest <= 1024 and self.n_levels * 16 <= max(n_states, 16)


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
    out = Ordering(
        mptr, members, cyclic, level_ptr, comp_order, int(sizes.max(initial=0)), cyc_states
    )
    for arr in (mptr, members, cyclic, level_ptr, comp_order, cyc_states):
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
    from qlk.backends._adjoint import build_reverse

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


_BLOCK = 32
"""Components per parallel task within one depth (temporaries are allocated per task)."""


@njit(cache=True)
def _value_comp(
    ns: np.ndarray,
    pi: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    m0: int,
    m1: int,
    members: np.ndarray,
    cyc: bool,
    have_init: bool,
    eps: float,
    max_inner: int,
    q: np.ndarray,
    bk: np.ndarray,
) -> int:  # pragma: no cover
    """Solve the values of one component; returns inner iterations (-1: not converged)."""
    n_a = ns.shape[1]
    n_b = ns.shape[2]
    if not cyc:
        s = members[m0]
        if cont[s] == 0.0:
            return 0
        for a in range(n_a):
            acc = 0.0
            for b in range(n_b):
                acc += pi[s, b] * bk[ns[s, a, b]]
            q[s, a] = acc
        bk[s] = reward[s] + gamma * cont[s] * smooth_row(q, s, kind, param)
        return 1
    for m in range(m0, m1):
        s = members[m]
        if have_init:
            bk[s] = reward[s] + gamma * cont[s] * smooth_row(q, s, kind, param)
        else:
            bk[s] = reward[s]
    it = 0
    while it < max_inner:
        it += 1
        delta = 0.0
        for m in range(m0, m1):
            s = members[m]
            for a in range(n_a):
                acc = 0.0
                for b in range(n_b):
                    acc += pi[s, b] * bk[ns[s, a, b]]
                dd = abs(acc - q[s, a])
                if not dd <= delta:
                    delta = dd if dd == dd else np.inf
                q[s, a] = acc
            bk[s] = reward[s] + gamma * cont[s] * smooth_row(q, s, kind, param)
        if (it > 1 or have_init) and delta <= eps:
            return it
    return -1


@njit(parallel=True, cache=True)
def wave_value(
    ns: np.ndarray,
    pi: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    mptr: np.ndarray,
    members: np.ndarray,
    cyclic: np.ndarray,
    level_ptr: np.ndarray,
    comp_order: np.ndarray,
    have_init: bool,
    eps: float,
    max_inner: int,
    q: np.ndarray,
    bk: np.ndarray,
) -> tuple[int, int]:  # pragma: no cover
    """Solve the value fixed point component by component in dependency order.

    ``q`` holds the warm start on entry if ``have_init`` (used for cyclic components
    only) and the solution on exit; ``bk[s] = reward[s] + gamma cont[s] V[s]`` on exit.
    Returns ``(largest number of inner iterations, components not converged)``.
    """
    n_a = ns.shape[1]
    n_comp = comp_order.size
    iters = np.zeros(n_comp, dtype=np.int64)
    for s in prange(ns.shape[0]):  # inactive states first: their successors read them
        if cont[s] == 0.0:
            for a in range(n_a):
                q[s, a] = 0.0
            bk[s] = reward[s]
    for d in range(level_ptr.size - 1):
        lo = level_ptr[d]
        hi = level_ptr[d + 1]
        for blk in prange((hi - lo + _BLOCK - 1) // _BLOCK):
            for j in range(lo + blk * _BLOCK, min(hi, lo + (blk + 1) * _BLOCK)):
                c = comp_order[j]
                iters[j] = _value_comp(
                    ns, pi, reward, cont, gamma, kind, param, mptr[c], mptr[c + 1], members,
                    cyclic[c], have_init, eps, max_inner, q, bk,
                )  # fmt: skip
    return int(iters.max()) if n_comp else 0, int((iters < 0).sum())


@njit(cache=True)
def _grad_comp(
    ns: np.ndarray,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bk: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    dreward: np.ndarray,
    m0: int,
    m1: int,
    members: np.ndarray,
    cyc: bool,
    have_init: bool,
    eps: float,
    max_inner: int,
    dq: np.ndarray,
    ext: np.ndarray,
    tmp: np.ndarray,
    tot: np.ndarray,
) -> int:  # pragma: no cover
    """Solve the gradient of one component; returns inner iterations (-1: not converged)."""
    n_a = ns.shape[1]
    n_b = ns.shape[2]
    n_w = dreward.shape[1]
    if cyc:
        for m in range(m0, m1):
            s = members[m]
            f = gamma * cont[s]
            for w in range(n_w):
                acc = 0.0
                if have_init and f != 0.0:
                    for a in range(n_a):
                        acc += wts[s, a] * dq[s, a, w]
                ext[s, w] = dreward[s, w] + f * acc
    it = 0
    while it < max_inner:
        it += 1
        delta = 0.0
        for m in range(m0, m1):
            s = members[m]
            if cont[s] == 0.0:
                continue
            for w in range(n_w):
                tot[w] = 0.0
            for a in range(n_a):
                for w in range(n_w):
                    tmp[w] = 0.0
                for b in range(n_b):
                    sp = ns[s, a, b]
                    p = pi[s, b]
                    if has_dpi:
                        bv = bk[sp]
                        for w in range(n_w):
                            tmp[w] += dpi[s, b, w] * bv + p * ext[sp, w]
                    else:
                        for w in range(n_w):
                            tmp[w] += p * ext[sp, w]
                g = wts[s, a]
                for w in range(n_w):
                    if cyc:
                        dd = abs(tmp[w] - dq[s, a, w])
                        if not dd <= delta:
                            delta = dd if dd == dd else np.inf
                    dq[s, a, w] = tmp[w]
                    tot[w] += g * tmp[w]
            f = gamma * cont[s]
            for w in range(n_w):
                ext[s, w] = dreward[s, w] + f * tot[w]
        if not cyc or ((it > 1 or have_init) and delta <= eps):
            return it
    return -1


@njit(parallel=True, cache=True)
def wave_grad(
    ns: np.ndarray,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bk: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    dreward: np.ndarray,
    mptr: np.ndarray,
    members: np.ndarray,
    cyclic: np.ndarray,
    level_ptr: np.ndarray,
    comp_order: np.ndarray,
    have_init: bool,
    eps: float,
    max_inner: int,
    dq: np.ndarray,
    ext: np.ndarray,
) -> tuple[int, int]:  # pragma: no cover
    """Solve the linear gradient recursion (eq. 6-7) in dependency order at fixed ``Q``.

    ``dq[s, a, w] = sum_b dpi[s, b, w] bk[s'] + pi[s, b] ext[s', w]`` with
    ``ext[s, w] = dreward[s, w] + gamma cont[s] sum_a wts[s, a] dq[s, a, w]``. ``dq`` holds
    the warm start on entry if ``have_init`` (cyclic components only), the solution on
    exit; ``ext`` matches it on exit. Returns as :func:`wave_value`.
    """
    n_a = ns.shape[1]
    n_w = dreward.shape[1]
    n_comp = comp_order.size
    iters = np.zeros(n_comp, dtype=np.int64)
    for s in prange(ns.shape[0]):  # inactive states first: their successors read them
        if cont[s] == 0.0:
            for a in range(n_a):
                for w in range(n_w):
                    dq[s, a, w] = 0.0
            for w in range(n_w):
                ext[s, w] = dreward[s, w]
    for d in range(level_ptr.size - 1):
        lo = level_ptr[d]
        hi = level_ptr[d + 1]
        for blk in prange((hi - lo + _BLOCK - 1) // _BLOCK):
            tmp = np.empty(n_w)
            tot = np.empty(n_w)
            for j in range(lo + blk * _BLOCK, min(hi, lo + (blk + 1) * _BLOCK)):
                c = comp_order[j]
                iters[j] = _grad_comp(
                    ns, pi, dpi, has_dpi, bk, cont, wts, gamma, dreward, mptr[c], mptr[c + 1],
                    members, cyclic[c], have_init, eps, max_inner, dq, ext, tmp, tot,
                )  # fmt: skip
    return int(iters.max()) if n_comp else 0, int((iters < 0).sum())
