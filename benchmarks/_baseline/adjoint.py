"""Adjoint (reverse-mode) gradient of the IRL objective: cost independent of the weights.

Tian, Tomizuka and Sun, IROS 2021. :func:`benchmarks._baseline.objective.objective` differentiates the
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
   the adjoint ``mu = (I - dF/dQ)^-T g`` (:mod:`benchmarks._baseline.backends._adjoint`), the reward part
   ``dJ/dtheta_i += phi_i^T y`` (``y[s']`` = adjoint occupancy of entering ``s'``), and the
   others' policy part ``dJ/dpi_others[s, b] = sum_a mu[s, a] (R(s') + gamma cont V(s'))``,
   pushed through the product policy and the softmax (with agent ``i``'s lambda) into the
   sources of the others' level ``k - 1``.
4. Level 0 (``Q0_j[s, a] = R_j(s'_stationary) cont[s]``): ``dJ/dtheta_j`` directly.

With per-agent lambdas the hierarchy holds one part per distinct lambda; each part is
back-propagated separately (sources only from the agents reasoning with that lambda).
Values (objective, posteriors, marginal likelihood) come from
:func:`benchmarks._baseline.objective.objective` itself, which calls :func:`adjoint_gradient` with them
(this module never imports the objective: the dependency is one way); only the gradient
differs in method, and it agrees with the forward gradient to the solver tolerance (tests).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from benchmarks._baseline.backends import _adjoint as KA
from benchmarks._baseline.backends import _kernels as K
from benchmarks._baseline.backends._dependency_order import get_ordering, get_reverse
from benchmarks._baseline.backends._workspace import scratch
from benchmarks._baseline.backends.fast import readonly
from qlk.demonstration import Demonstration
from qlk.game import Game
from benchmarks._baseline.hierarchy import Hierarchy, PreparedGame, QLKSettings, prepare_game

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
) -> dict[tuple[int, int], np.ndarray]:
    """``g[(i, k)][s, a] = dJ/dQ_ik[s, a]`` from the demonstrations (step 2).

    ``coef[d, i, k]`` (one coefficient per demonstration) or ``coef[d][t, i, k]`` (one per
    step). The arrays are scratch buffers (:mod:`benchmarks._baseline.backends._workspace`), consumed (and
    modified) by :func:`_backprop`.
    """
    per_step = not isinstance(coef, np.ndarray)
    out: dict[tuple[int, int], np.ndarray] = {}
    for i in range(game.n_agents):
        lam = hier.rationality[i]
        for kk, k in enumerate(levels):
            g = scratch(f"adjoint.src.{i}.{k}", (game.n_states, game.n_actions[i]), zero=True)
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
                np.add.at(g, s, -c * lam * p)
            out[(i, k)] = g
    return out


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
        g: dict[tuple[int, int], np.ndarray] = {
            key: val for key, val in src.items() if hier.rationality[key[0]] == lam
        }
        smooth = settings.smooth.resolve(lam)
        for k in range(len(part.q[0]) - 1, 0, -1):
            for i in range(game.n_agents):
                gi = g.pop((i, k), None)
                q_ik = part.q[i][k]
                if gi is None or q_ik is None or not np.any(gi):
                    continue
                others = prep.others[i]
                pis = [_solved(part.pi[j][k - 1]) for j in others]
                y, gpo = _level_adjoint(
                    prep, i, q_ik, rewards[i], _joint(pis), gi, smooth, game.gamma, settings
                )
                grad[slices[i]] += game.features[i].T @ y
                for m, j in enumerate(others):
                    gpj = readonly(np.ascontiguousarray(_marginal_adjoint(gpo, pis, m)))
                    acc = g.get((j, k - 1))
                    if acc is None:  # a buffer of this part (sources belong to one part)
                        acc = scratch(f"adjoint.acc.{lam!r}.{j}.{k - 1}", gpj.shape)
                        g[(j, k - 1)] = acc
                        KA.softmax_adjoint(readonly(pis[m]), gpj, lam, acc, False)
                    else:
                        KA.softmax_adjoint(readonly(pis[m]), gpj, lam, acc, True)
        for i in range(game.n_agents):  # level 0: Q0 = R(s'_stationary) cont
            g0 = g.pop((i, 0), None)
            if g0 is None:
                continue
            g0 *= prep.cont[:, None]  # a buffer of this evaluation: modified in place
            occ = np.bincount(
                prep.reflex_next[i].ravel(), weights=g0.ravel(), minlength=game.n_states
            )
            grad[slices[i]] += game.features[i].T @ occ
    return grad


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
) -> tuple[np.ndarray, np.ndarray]:
    """Adjoint of one level: occupancy ``y[s]`` and ``dJ/dpi_others[s, b]`` (step 3).

    Both are scratch buffers, valid until the next call.
    """
    from qlk.smoothmax import SmoothMax

    assert isinstance(smooth, SmoothMax)
    ns_key = prep.next_state[i]
    n_s, n_a, _ = ns_key.shape
    cont = readonly(np.ascontiguousarray(prep.cont, dtype=np.float64))
    active = prep.cont > 0
    ns = readonly(ns_key)
    if smooth.kind == "lse":
        assert smooth.temperature is not None
        kind, param = 0, float(smooth.temperature)
    else:
        kind, param = 1, float(smooth.kappa)
    bk = scratch("adjoint.bk", (n_s,))
    wts = scratch("adjoint.wts", (n_s, n_a))
    K.backup(
        readonly(np.ascontiguousarray(q, dtype=np.float64)),
        readonly(np.ascontiguousarray(reward, dtype=np.float64)), cont, gamma, kind, param,
        bk, wts, True, 64,
    )  # fmt: skip
    pi = readonly(np.ascontiguousarray(pi_others, dtype=np.float64))
    g = readonly(np.ascontiguousarray(g, dtype=np.float64))
    wts_r = readonly(wts)
    mu = scratch("adjoint.mu", (n_s, n_a))
    y = scratch("adjoint.y", (n_s,))
    gpo = scratch("adjoint.gpo", pi_others.shape)
    order = get_ordering(ns_key, active)
    if order.suitable(n_s):  # in the ordering's solve order (see benchmarks._baseline.backends._dependency_order)
        perm = order.perm
        rev = get_reverse(order.table, active[perm])
        pi_p = scratch("adjoint.pi_p", pi.shape)
        KA.gather_rows(pi, perm, pi_p)
        fails = KA.wave_adjoint(
            *rev, readonly(pi_p), g, cont, wts_r, gamma, perm, order.level_ptr,
            order.comp_ptr, order.comp_cyclic, settings.tol * (1.0 - gamma),
            settings.max_sweeps, mu, y,
        )  # fmt: skip
        if fails:
            raise RuntimeError(
                f"adjoint_gradient: adjoint not converged in {fails} cyclic components "
                f"after {settings.max_sweeps} inner sweeps"
            )
        bk_p = scratch("adjoint.bk_p", (n_s,))
        KA.gather_rows(bk, perm, bk_p)
        KA.pi_adjoint(order.table, perm, readonly(mu), readonly(bk_p), cont, gpo)
        return y, gpo
    rev = get_reverse(ns_key, active)
    mu[:] = g
    mu_new = scratch("adjoint.mu_new", (n_s, n_a))
    sweeps = 0
    while True:
        res = KA.adjoint_sweep(*rev, pi, g, cont, wts_r, gamma, mu, mu_new, y)
        mu, mu_new = mu_new, mu
        sweeps += 1
        if res <= settings.tol:
            break
        if sweeps >= settings.max_sweeps:
            raise RuntimeError(
                f"adjoint_gradient: adjoint not converged after {sweeps} sweeps "
                f"(residual {res:.3g} > tol {settings.tol:.3g})"
            )
    KA.adjoint_sweep(*rev, pi, g, cont, wts_r, gamma, mu, mu_new, y)  # y(mu)
    identity = np.arange(n_s, dtype=np.int64)
    KA.pi_adjoint(ns, identity, readonly(mu), readonly(bk), cont, gpo)
    return y, gpo
