"""LF-MaxEnt IRL: leader-follower maximum-entropy IRL with roles fixed a priori.

The baseline of Tian, Tomizuka and Sun (IROS 2021) that "pre-assigns humans'
interaction strategies": each agent is learned separately as a single-agent MaxEnt IRL
problem; the role decides what the agent assumes of the others.

* **Follower** (every agent but the leader): it best-responds to the others' *recorded*
  trajectory. Per demonstration this is a time-indexed MDP over the game's states: at
  step ``t`` the others play their recorded actions ``b_t``, so
  ``s_{t+1} = next_state_i[s_t, a_i, b_t]`` and the others' states follow the
  demonstration. Finite-horizon soft value iteration backwards over ``t = T-1 .. 0``
  (``V_T = 0``), on the states reachable from ``s_0`` at each ``t``:
  ``Q_t[s, a] = R_i(s') + gamma (1 - terminal[s']) V_{t+1}[s']``,
  ``V_t = smoothmax_a Q_t``, ``pi_t = softmax(lambda_i Q_t)``.
* **Leader**: it moves first and does not model any reaction: it assumes the others keep
  their stationary actions (the game's ``stationary_actions``), a stationary single-agent
  MDP solved by discounted soft value iteration over all states.

Role assignment rules (:func:`merge_leader`, :func:`pacman_leader`): in the merge game the
car ahead at the first step leads (ties: car 2, which has the right of way in the target
lane); in Pac-Man, pac-man leads.

The objective is the plain log-likelihood (eq. 1 of the paper) of every agent's recorded
actions under its own LF policy, ``sum_xi sum_i sum_t log pi_i(a_t^i | s_t)``; agent
``i``'s part depends only on ``w_i``. The gradient is exact (forward differentiation of
both recursions); rows of terminal states have ``Q = 0``.
Index order: ``q[s, a_i]``, ``dq[s, a_i, f]`` with ``f`` over agent ``i``'s own features.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qlk.backends import get_backend
from qlk.demonstration import Demonstration, validate_demonstrations
from qlk.game import Game
from qlk.hierarchy import QLKSettings, prepare_game, quantal_policy
from qlk.smoothmax import SmoothMax, smooth_max, smooth_max_weights

__all__ = ["LFResult", "lf_objective", "merge_leader", "pacman_leader"]


@dataclass(frozen=True)
class LFResult:
    """Value and gradient of the LF-MaxEnt log-likelihood at one weight vector."""

    value: float
    """``sum_xi sum_i log P_i(xi)`` (eq. 1 under the LF policies)."""
    grad: np.ndarray | None
    """``d value / d theta[w]`` (``[W]``), or ``None``."""
    loglik: np.ndarray
    """``loglik[d, i]``: log-likelihood of agent ``i``'s actions in demonstration ``d``."""
    n_transitions: int
    """Total number of transitions."""


def _log_softmax(q: np.ndarray, lam: float) -> np.ndarray:
    """``log softmax_a(lam q[s, a])`` computed stably (finite even for extreme values)."""
    z = lam * (q - q.max(axis=1, keepdims=True))
    return z - np.log(np.exp(z).sum(axis=1, keepdims=True))


def merge_leader(x1: float, x2: float) -> int:
    """Leader of a merge interaction: the car ahead at the first step (ties: car 2)."""
    return 0 if x1 > x2 else 1


def pacman_leader() -> int:
    """Leader in Pac-Man: pac-man (agent 0)."""
    return 0


def _leader_values(
    reflex: np.ndarray,
    reward: np.ndarray,
    dreward: np.ndarray | None,
    cont: np.ndarray,
    gamma: float,
    smooth: SmoothMax,
    settings: QLKSettings,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Discounted soft VI against stationary others: ``q[s, a]`` and ``dq[s, a, f]``.

    ``reflex[s, a]`` = next state with the others at their stationary actions. Solved by
    the core's backend seam (``solve_level``) with a single, certain joint action of the
    others (``next_state[s, a, 0] = reflex[s, a]``, ``pi_others[s, 0] = 1``).
    """
    backend = get_backend(settings.backend)
    ns = np.ascontiguousarray(reflex[:, :, None])
    pi = np.ones((reflex.shape[0], 1))
    sol = backend.solve_level(
        ns, reward, cont, pi, gamma=gamma, smooth=smooth, tol=settings.tol,
        max_sweeps=settings.max_sweeps, dreward=dreward,
    )  # fmt: skip
    return sol.q, sol.dq


def _follower_loglik(
    next_i: np.ndarray,
    b: np.ndarray,
    demo_states: np.ndarray,
    own_actions: np.ndarray,
    reward: np.ndarray,
    dreward: np.ndarray | None,
    cont: np.ndarray,
    gamma: float,
    smooth: SmoothMax,
    lam: float,
) -> tuple[float, np.ndarray | None]:
    """Finite-horizon soft VI in the time-indexed MDP; log-likelihood of the own actions.

    ``next_i[s, a, b]``; ``b[t]`` the others' recorded joint action at step ``t``.
    """
    n_t = b.shape[0]
    reach = [np.array([demo_states[0]], dtype=np.int64)]
    for t in range(n_t):
        reach.append(np.unique(next_i[reach[t], :, b[t]]))
    v_next = np.zeros(reach[n_t].shape[0])
    n_f = 0 if dreward is None else dreward.shape[1]
    dv_next = np.zeros((reach[n_t].shape[0], n_f))
    ll = 0.0
    dll = np.zeros(n_f) if dreward is not None else None
    for t in range(n_t - 1, -1, -1):
        states = reach[t]
        nxt = next_i[states, :, b[t]]  # [R_t, A]
        pos = np.searchsorted(reach[t + 1], nxt)
        alive = cont[states][:, None]
        disc = gamma * cont[nxt]
        q = (reward[nxt] + disc * v_next[pos]) * alive
        active = cont[states] > 0
        v = smooth_max(q, smooth, active=active)
        row = int(np.searchsorted(states, demo_states[t]))
        assert states[row] == demo_states[t]
        pi = quantal_policy(q[row : row + 1], lam)[0]
        a = int(own_actions[t])
        ll += float(_log_softmax(q[row : row + 1], lam)[0, a])
        if dreward is not None and dll is not None:
            dq = (dreward[nxt] + disc[:, :, None] * dv_next[pos]) * alive[:, :, None]
            wts = smooth_max_weights(q, smooth, active=active)
            dv = np.einsum("sa,saf->sf", wts, dq)
            dll += lam * (dq[row, a] - pi @ dq[row])  # d log pi[a] (eq. 4)
            dv_next = dv
        v_next = v
    return ll, dll


def lf_objective(
    game: Game,
    theta: np.ndarray | Sequence[float],
    demos: Sequence[Demonstration],
    leaders: Sequence[int],
    settings: QLKSettings,
    *,
    gradients: bool = True,
    validate: bool = True,
) -> LFResult:
    """LF-MaxEnt log-likelihood (eq. 1 under leader/follower policies) and its gradient.

    Args:
        game: the game.
        theta: flat weights ``[w_1, ..., w_n]``.
        demos: the demonstrations.
        leaders: the leading agent of each demonstration (see the role rules).
        settings: uses ``rationality`` (lambda per agent), ``smooth`` (resolved per
            agent with its lambda), ``tol`` and ``max_sweeps``; levels are ignored.
        gradients: also return the gradient.
        validate: check the demonstrations against the game first.

    Returns:
        The :class:`LFResult`.

    Raises:
        ValueError: bad demonstrations, leaders or weights.
    """
    _check_inputs(game, demos, leaders, validate)
    n = game.n_agents
    weights = game.split_weights(theta)
    slices = game.weight_slices()
    lams = settings.rationalities(n)
    prep = prepare_game(game)
    cont = prep.cont
    loglik = np.zeros((len(demos), n))
    grad = np.zeros(game.n_weights) if gradients else None
    for i in range(n):
        phi = game.features[i]
        reward = phi @ weights[i]
        dreward = phi if gradients else None
        smooth = settings.smooth.resolve(lams[i])
        lead_q: tuple[np.ndarray, np.ndarray | None] | None = None
        others = prep.others[i]
        for d, demo in enumerate(demos):
            if demo.n_steps == 0:
                continue
            s = demo.states[:-1]
            a = demo.actions[:, i]
            if int(leaders[d]) == i:
                if lead_q is None:
                    lead_q = _leader_values(
                        prep.reflex_next[i], reward, dreward, cont, game.gamma, smooth, settings
                    )
                ll, dll = _leader_loglik(lead_q, s, a, lams[i], grad is not None)
            else:
                b = _others_joint_action(demo, others, game.n_actions)
                ll, dll = _follower_loglik(
                    prep.next_state[i], b, demo.states, a, reward, dreward, cont, game.gamma,
                    smooth, lams[i],
                )  # fmt: skip
            loglik[d, i] = ll
            if grad is not None and dll is not None:
                grad[slices[i]] += dll
    return LFResult(
        value=float(loglik.sum()),
        grad=grad,
        loglik=loglik,
        n_transitions=int(sum(d.n_steps for d in demos)),
    )


def _check_inputs(
    game: Game, demos: Sequence[Demonstration], leaders: Sequence[int], validate: bool
) -> None:
    """Refuse an empty demonstration set, bad leaders or (with ``validate``) bad demos.

    Raises:
        ValueError: naming the offending argument.
    """
    if len(demos) == 0:
        raise ValueError("demos: expected at least one demonstration")
    if len(leaders) != len(demos):
        raise ValueError(
            f"leaders: expected {len(demos)} entries (one per demo), got {len(leaders)}"
        )
    n = game.n_agents
    for d, lead in enumerate(leaders):
        if not 0 <= int(lead) < n:
            raise ValueError(f"leaders[{d}] = {lead}: expected an agent index in [0, {n})")
    if validate:
        validate_demonstrations(game, demos, "demos")


def _leader_loglik(
    lead_q: tuple[np.ndarray, np.ndarray | None],
    s: np.ndarray,
    a: np.ndarray,
    lam: float,
    gradients: bool,
) -> tuple[float, np.ndarray | None]:
    """The leader's log-likelihood of its actions ``a`` in states ``s``, and its gradient.

    Args:
        lead_q: the leader's ``(q[S, A], dq[S, A, F] or None)`` (:func:`_leader_values`).
        s: the visited states ``[T]``.
        a: the leader's actions ``[T]``.
        lam: its rationality.
        gradients: also return the gradient over its own weights.
    """
    q, dq = lead_q
    rows = np.arange(s.size)
    ll = float(_log_softmax(q[s], lam)[rows, a].sum())
    if not gradients or dq is None:
        return ll, None
    pi = quantal_policy(q[s], lam)
    dqs = dq[s]  # [t, a, f]
    mean = np.einsum("ta,taf->tf", pi, dqs)
    return ll, lam * (dqs[rows, a] - mean).sum(axis=0)


def _others_joint_action(
    demo: Demonstration, others: Sequence[int], n_actions: Sequence[int]
) -> np.ndarray:
    """The others' joint action index per step (C order over the agents in ``others``)."""
    b = np.zeros(demo.n_steps, dtype=np.int64)
    for j in others:
        b = b * n_actions[j] + demo.actions[:, j]
    return b
