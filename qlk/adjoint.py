"""Adjoint (reverse-mode) gradient of the IRL objective: cost independent of the weights.

Tian, Tomizuka and Sun, IROS 2021. :func:`qlk.objective.objective` differentiates the
ql-k hierarchy forward (eq. 6-7): every level carries ``dq[s, a, w]`` for all ``W``
weights. Here the hierarchy is solved once *without* gradients, and the exact gradient of
the same objective (eq. 2, or eq. 1 with fixed levels) is obtained by one linear adjoint
solve per level, whose cost does not grow with ``W``:

1. ``dJ/dL[d, i, k]`` for the per-agent log-likelihoods ``L`` (eq. 1): with the level
   posterior ``P = softmax_k(log P(k) + L)`` (eq. 5), ``J = sum P L`` gives
   ``dJ/dL = P (1 + L - sum_k P L)`` (1 at the fixed level in eq.-1 mode).
2. Sources ``g_ik[s, a] = dJ/dQ_ik[s, a] = sum_{d,t: s_t = s} dJ/dL[d,i,k] lambda_i
   (1[a = a_t^i] - pi_ik[s, a])`` (log-softmax, eq. 4).
3. From the top level down: for level ``k >= 1`` of agent ``i``, ``Q = F(Q)`` (eq. 3) gives
   the adjoint ``mu = (I - dF/dQ)^-T g`` (:mod:`qlk.backends._adjoint`), the reward part
   ``dJ/dtheta_i += phi_i^T y`` (``y[s']`` = adjoint occupancy of entering ``s'``), and the
   others' policy part ``dJ/dpi_others[s, b] = sum_a mu[s, a] (R(s') + gamma cont V(s'))``,
   pushed through the product policy and the softmax (with agent ``i``'s lambda) into the
   sources of the others' level ``k - 1``.
4. Level 0 (``Q0_j[s, a] = R_j(s'_stationary) cont[s]``): ``dJ/dtheta_j`` directly.

With per-agent lambdas the hierarchy holds one part per distinct lambda; each part is
back-propagated separately (sources only from the agents reasoning with that lambda).
Values (objective, posteriors, marginal likelihood) come from
:func:`qlk.objective.objective` itself, which calls :func:`adjoint_gradient` with them
(this module never imports the objective: the dependency is one way); only the gradient
differs in method, and it agrees with the forward gradient to the solver tolerance (tests).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from qlk.backends import _adjoint as KA
from qlk.backends import _kernels as K
from qlk.backends._dependency_order import get_ordering, get_reverse
from qlk.backends._pair import push_adjoint_pair
from qlk.backends._workspace import scratch
from qlk.backends.fast import readonly
from qlk.demonstration import Demonstration
from qlk.game import Game
from qlk.hierarchy import Hierarchy, PreparedGame, QLKSettings, prepare_game

__all__ = ["adjoint_gradient"]


def adjoint_gradient(
    game: Game,
    hier: Hierarchy,
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    *,
    levels: tuple[int, ...],
    posterior: np.ndarray,
    loglik: np.ndarray,
    fixed_levels: Sequence[int] | None = None,
    step_coef: Sequence[np.ndarray] | None = None,
) -> np.ndarray:
    """The exact gradient ``dJ/dtheta[w]`` of the objective by the adjoint method.

    Args:
        game: the game.
        hier: the hierarchy solved without gradients at the weights of interest.
        demos: the demonstrations.
        settings: the hierarchy settings (tolerances, backend).
        levels: the level set of the ``k`` axis of ``posterior`` and ``loglik``.
        posterior: final level posteriors ``posterior[d, i, k]`` (eq. 5).
        loglik: per-agent log-likelihoods ``loglik[d, i, k]`` (eq. 1).
        fixed_levels: one level per agent for the plain log-likelihood (eq. 1 mode).
        step_coef: per demonstration ``d``, ``step_coef[d][t, i, k] = dJ/dl[t, i, k]`` of an
            objective of the per-step log-likelihoods (the Markov level model,
            :mod:`qlk.markov_objective`); replaces the eq. 2 / eq. 1 coefficients.

    Returns:
        ``grad[w]`` over ``theta = [w_1, ..., w_n]``.

    Raises:
        RuntimeError: an adjoint solve did not converge within ``settings.max_sweeps``.
    """
    coef: np.ndarray | Sequence[np.ndarray]
    if step_coef is not None:
        coef = step_coef
    elif fixed_levels is not None:
        coef = np.zeros_like(loglik)
        for i, k in enumerate(int(k) for k in fixed_levels):
            coef[:, i, levels.index(k)] = 1.0
    else:
        coef = posterior * (1.0 + loglik - np.sum(posterior * loglik, axis=2, keepdims=True))
    return _backprop(game, hier, demos, levels, coef, settings)


def _sources(
    game: Game,
    hier: Hierarchy,
    demos: Sequence[Demonstration],
    levels: tuple[int, ...],
    coef: np.ndarray | Sequence[np.ndarray],
) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]:
    """``g[(i, k)][s, a] = dJ/dQ_ik[s, a]`` from the demonstrations (step 2), sparse.

    ``coef[d, i, k]`` (one coefficient per demonstration) or ``coef[d][t, i, k]`` (one per
    step). Each entry is ``(states[n], values[n, a])``: ``g[states[n]] += values[n]`` (the
    demonstrations' states, repeated where visited again); levels without a non-zero
    source are left out.
    """
    per_step = not isinstance(coef, np.ndarray)
    out: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    for i in range(game.n_agents):
        lam = hier.rationality[i]
        for kk, k in enumerate(levels):
            rows, vals = [], []
            for d, demo in enumerate(demos):
                c = coef[d][:, i, kk, None] if per_step else coef[d][i, kk]
                if demo.n_steps == 0 or not np.any(c):
                    continue
                s = demo.states[:-1]
                z = lam * hier.q[i][k][s]
                z -= z.max(axis=1, keepdims=True)
                p = np.exp(z)
                p /= p.sum(axis=1, keepdims=True)
                p[np.arange(s.size), demo.actions[:, i]] -= 1.0
                rows.append(s)
                vals.append(-c * lam * p)
            if rows:
                out[(i, k)] = (np.concatenate(rows), np.concatenate(vals))
    return out


class _Sources:
    """The dense ``g[(i, k)][s, a]`` of one lambda's part, built when first needed.

    A buffer starts as the demonstrations' sparse sources (of the agents that reason with
    this lambda) and receives the adjoints of the level above. Agent ``i`` has two
    scratch buffers, one per parity of ``k``: ``g[(i, k)]`` is consumed before
    ``g[(i, k - 2)]`` is first written (levels are visited from the top down).
    """

    def __init__(
        self, game: Game, src: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]
    ) -> None:
        self.game, self.src = game, src
        self.dense: dict[tuple[int, int], np.ndarray] = {}

    def get(self, i: int, k: int) -> np.ndarray:
        """The buffer of ``(i, k)``, created (zeros + sources) on first use."""
        buf = self.dense.get((i, k))
        if buf is None:
            shape = (self.game.n_states, self.game.n_actions[i])
            buf = scratch(f"adjoint.g.{i}.{k % 2}", shape, zero=True)
            if (i, k) in self.src:
                rows, vals = self.src[(i, k)]
                np.add.at(buf, rows, vals)
            self.dense[(i, k)] = buf
        return buf

    def pop(self, i: int, k: int) -> np.ndarray | None:
        """The buffer of ``(i, k)`` if it has any term (and forget it), else ``None``."""
        if (i, k) not in self.dense and (i, k) not in self.src:
            return None
        buf = self.get(i, k)
        del self.dense[(i, k)]
        return buf


def _backprop(
    game: Game,
    hier: Hierarchy,
    demos: Sequence[Demonstration],
    levels: tuple[int, ...],
    coef: np.ndarray | Sequence[np.ndarray],
    settings: QLKSettings,
) -> np.ndarray:
    prep = prepare_game(game)
    src = _sources(game, hier, demos, levels, coef)
    rewards = game.rewards(hier.theta)
    grad = np.zeros(game.n_weights)
    slices = game.weight_slices()
    for lam, part in hier.parts.items():
        # sources of this part: the agents that reason with this lambda
        g = _Sources(game, {key: v for key, v in src.items() if hier.rationality[key[0]] == lam})
        smooth = settings.smooth.resolve(lam)
        for k in range(len(part.q[0]) - 1, 0, -1):
            done = _pair_level(game, prep, part, k, rewards, g, smooth, settings, lam, grad)
            for i in range(game.n_agents):
                q_ik = part.q[i][k]
                gi = g.pop(i, k) if q_ik is not None and not done else None
                if gi is None or q_ik is None:
                    continue
                others = prep.others[i]
                pis = [_solved(part.pi[j][k - 1]) for j in others]
                y, gpo = _level_adjoint(
                    prep, i, q_ik, rewards[i], _joint(pis), gi, smooth, game.gamma, settings,
                    lam, _at(part.backup, i, k), part.pi[i][k],
                )  # fmt: skip
                grad[slices[i]] += game.features[i].T @ y
                for m, j in enumerate(others):
                    gpj = readonly(np.ascontiguousarray(_marginal_adjoint(gpo, pis, m)))
                    KA.softmax_adjoint(readonly(pis[m]), gpj, lam, g.get(j, k - 1), True)
        for i in range(game.n_agents):  # level 0: Q0 = R(s'_stationary) cont
            g0 = g.pop(i, 0)
            if g0 is None:
                continue
            g0 *= prep.cont[:, None]  # a buffer of this evaluation: modified in place
            occ = np.bincount(
                prep.reflex_next[i].ravel(), weights=g0.ravel(), minlength=game.n_states
            )
            grad[slices[i]] += game.features[i].T @ occ
    return grad


def _pair_level(
    game: Game,
    prep: PreparedGame,
    part: Any,
    k: int,
    rewards: Sequence[np.ndarray],
    g: _Sources,
    smooth: object,
    settings: QLKSettings,
    lam: float,
    grad: np.ndarray,
) -> bool:
    """Level ``k`` of both agents of a two-agent game in one pass, where it applies.

    Adds to ``grad`` and to the sources of level ``k - 1``; returns whether it did.
    """
    if game.n_agents != 2 or any(part.q[i][k] is None for i in range(2)):
        return False
    keys = [(i, k) in g.dense or (i, k) in g.src for i in range(2)]
    if not all(keys):
        return False
    gs = (g.get(0, k), g.get(1, k))
    below = (g.get(1, k - 1), g.get(0, k - 1))
    res = _pair_adjoint(prep, part, k, rewards, gs, below, smooth, game.gamma, settings, lam)
    if res is None:
        return False
    slices = game.weight_slices()
    for i, y in enumerate(res):
        g.pop(i, k)
        grad[slices[i]] += game.features[i].T @ y
    return True


def _at(rows: list[list[np.ndarray | None]], i: int, k: int) -> np.ndarray | None:
    """``rows[i][k]``, or ``None`` where ``rows`` does not hold it."""
    return rows[i][k] if i < len(rows) and k < len(rows[i]) else None


def _solved(arr: np.ndarray | None) -> np.ndarray:
    assert arr is not None, "a lower level needed by a solved level is missing"
    return arr


def _joint(pis: Sequence[np.ndarray]) -> np.ndarray:
    """Product policy ``pi_others[s, b]`` (C-order over ``pis``), as the hierarchy forms it."""
    joint = pis[0]
    for p in pis[1:]:
        joint = (joint[:, :, None] * p[:, None, :]).reshape(joint.shape[0], -1)
    return joint


def _marginal_adjoint(gpo: np.ndarray, pis: Sequence[np.ndarray], m: int) -> np.ndarray:
    """``dJ/dpi_m[s, a_m]`` from ``dJ/dpi_others[s, b]`` through the product policy."""
    if len(pis) == 1:
        return gpo
    n_s = gpo.shape[0]
    dims = [p.shape[1] for p in pis]
    acc = gpo.reshape(n_s, *dims)
    for l_, p in enumerate(pis):
        if l_ != m:
            shape = [n_s] + [1] * len(dims)
            shape[1 + l_] = dims[l_]
            acc = acc * p.reshape(shape)
    axes = tuple(1 + l_ for l_ in range(len(dims)) if l_ != m)
    return acc.sum(axis=axes)


def _level_adjoint(
    prep: PreparedGame,
    i: int,
    q: np.ndarray,
    reward: np.ndarray,
    pi_others: np.ndarray,
    g: np.ndarray,
    smooth: object,
    gamma: float,
    settings: QLKSettings,
    lam: float,
    backup: np.ndarray | None = None,
    pi_own: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Adjoint of one level: occupancy ``y[s]`` and ``dJ/dpi_others[s, b]`` (step 3).

    ``backup[s]`` (``reward + gamma cont V``, from the level's solve) and the level's own
    policy ``pi_own[s, a]`` are used where given: with log-sum-exp at temperature
    ``1 / lam`` the weights ``dV/dQ`` are that policy. Both results are scratch buffers,
    valid until the next call.
    """
    ns_key = prep.next_state[i]
    n_s = ns_key.shape[0]
    cont = readonly(np.ascontiguousarray(prep.cont, dtype=np.float64))
    active = prep.cont > 0
    bk, wts_r = _weights(prep, i, q, reward, smooth, gamma, lam, backup, pi_own, "")
    pi = readonly(np.ascontiguousarray(pi_others, dtype=np.float64))
    g = readonly(np.ascontiguousarray(g, dtype=np.float64))
    y = scratch("adjoint.y", (n_s,))
    gpo = scratch("adjoint.gpo", pi_others.shape)
    order = get_ordering(ns_key, active)
    if order.suitable(n_s):  # in the ordering's solve order (see qlk.backends._dependency_order)
        perm = order.perm
        bk_p = scratch("adjoint.bk_p", (n_s,))
        KA.gather_rows(readonly(np.ascontiguousarray(bk)), perm, bk_p)
        fails = KA.push_adjoint(
            order.table, perm, order.level_ptr, order.comp_ptr, order.comp_cyclic, pi, g,
            cont, wts_r, readonly(bk_p), gamma, settings.tol * (1.0 - gamma),
            settings.max_sweeps, scratch("adjoint.ybuf", (KA.NCHUNK, n_s)), y, gpo,
        )  # fmt: skip
        if fails:
            raise RuntimeError(
                f"adjoint_gradient: adjoint not converged in {fails} cyclic components "
                f"after {settings.max_sweeps} inner sweeps"
            )
        return y, gpo
    return _jacobi_adjoint(prep, i, pi, g, cont, wts_r, readonly(bk), gamma, settings, y, gpo)


def _weights(
    prep: PreparedGame,
    i: int,
    q: np.ndarray,
    reward: np.ndarray,
    smooth: object,
    gamma: float,
    lam: float,
    backup: np.ndarray | None,
    pi_own: np.ndarray | None,
    tag: str,
) -> tuple[np.ndarray, np.ndarray]:
    """``(bk[s], wts[s, a])``: the backup ``reward + gamma cont V`` and ``dV/dQ`` of a level.

    From the level's solve where given (``wts`` is the policy ``pi_own`` under log-sum-exp
    at temperature ``1 / lam``), else computed (scratch buffers named with ``tag``).
    """
    from qlk.smoothmax import SmoothMax

    assert isinstance(smooth, SmoothMax)
    n_s, n_a = prep.next_state[i].shape[:2]
    if smooth.kind == "lse":
        assert smooth.temperature is not None
        kind, param = 0, float(smooth.temperature)
    else:
        kind, param = 1, float(smooth.kappa)
    shared = kind == 0 and param * lam == 1.0 and pi_own is not None
    if backup is None or not shared:
        bk = scratch(f"adjoint.bk{tag}", (n_s,))
        wts = scratch(f"adjoint.wts{tag}", (n_s, n_a))
        K.backup(
            readonly(np.ascontiguousarray(q, dtype=np.float64)),
            readonly(np.ascontiguousarray(reward, dtype=np.float64)),
            readonly(np.ascontiguousarray(prep.cont, dtype=np.float64)), gamma, kind, param,
            bk, wts, not shared, 64,
        )  # fmt: skip
        if shared:
            assert pi_own is not None
            wts = pi_own
    else:
        assert pi_own is not None
        bk, wts = backup, pi_own
    return readonly(np.ascontiguousarray(bk)), readonly(np.ascontiguousarray(wts, dtype=float))


def _pair_adjoint(
    prep: PreparedGame,
    part: Any,
    k: int,
    rewards: Sequence[np.ndarray],
    g: tuple[np.ndarray, np.ndarray],
    g_below: tuple[np.ndarray, np.ndarray],
    smooth: object,
    gamma: float,
    settings: QLKSettings,
    lam: float,
) -> list[np.ndarray] | None:
    """Both agents' :func:`_level_adjoint` of level ``k`` in one pass (two-agent games).

    Returns the occupancies ``y[i]``; agent ``i``'s policy adjoint is added, through the
    other's softmax, to ``g_below[i]`` (the other's source of level ``k - 1``). ``None``
    where the agents do not share a suitable ordering (solve them one by one).
    """
    n_s = prep.cont.shape[0]
    active = prep.cont > 0
    o0, o1 = (get_ordering(ns, active) for ns in prep.next_state)
    if not (o0.suitable(n_s) and o1.perm is o0.perm and o0.table.flags.c_contiguous):
        return None
    bk_p, wts, pis, ys = [], [], [], []
    for i in range(2):
        bk, w = _weights(
            prep, i, part.q[i][k], rewards[i], smooth, gamma, lam, _at(part.backup, i, k),
            part.pi[i][k], f".{i}",
        )  # fmt: skip
        bk_p.append(scratch(f"adjoint.bk_p.{i}", (n_s,)))
        KA.gather_rows(bk, o0.perm, bk_p[-1])
        wts.append(w)
        pis.append(readonly(np.ascontiguousarray(part.pi[1 - i][k - 1], dtype=np.float64)))
        ys.append(scratch(f"adjoint.y.{i}", (n_s,)))
    fails = push_adjoint_pair(
        o0, o1.table, (pis[0], pis[1]), (readonly(g[0]), readonly(g[1])),
        readonly(np.ascontiguousarray(prep.cont, dtype=np.float64)), (wts[0], wts[1]),
        (readonly(bk_p[0]), readonly(bk_p[1])), gamma, settings.tol * (1.0 - gamma),
        settings.max_sweeps, lam, (ys[0], ys[1]), g_below,
    )  # fmt: skip
    if fails:
        raise RuntimeError(
            f"adjoint_gradient: adjoint not converged in {fails} cyclic components "
            f"after {settings.max_sweeps} inner sweeps"
        )
    return ys


def _jacobi_adjoint(
    prep: PreparedGame,
    i: int,
    pi: np.ndarray,
    g: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    bk: np.ndarray,
    gamma: float,
    settings: QLKSettings,
    y: np.ndarray,
    gpo: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The adjoint of one level by Jacobi sweeps over the reverse table (no useful order)."""
    ns_key = prep.next_state[i]
    n_s, n_a, _ = ns_key.shape
    rev = get_reverse(ns_key, prep.cont > 0)
    mu = scratch("adjoint.mu", (n_s, n_a))
    mu[:] = g
    mu_new = scratch("adjoint.mu_new", (n_s, n_a))
    sweeps = 0
    while True:
        res = KA.adjoint_sweep(*rev, pi, g, cont, wts, gamma, mu, mu_new, y)
        mu, mu_new = mu_new, mu
        sweeps += 1
        if res <= settings.tol:
            break
        if sweeps >= settings.max_sweeps:
            raise RuntimeError(
                f"adjoint_gradient: adjoint not converged after {sweeps} sweeps "
                f"(residual {res:.3g} > tol {settings.tol:.3g})"
            )
    KA.adjoint_sweep(*rev, pi, g, cont, wts, gamma, mu, mu_new, y)  # y(mu)
    identity = np.arange(n_s, dtype=np.int64)
    KA.pi_adjoint(readonly(ns_key), identity, readonly(mu), bk, cont, gpo)
    return y, gpo
