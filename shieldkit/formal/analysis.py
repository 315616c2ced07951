"""Safety analysis of a finite MDP by value iteration: the least probability of failing.

For a horizon H (the action itself counts as the first step),

- ``v_0(s) = 0``, ``v_k(s) = min_a q_k(s, a)`` over the available actions, and
- ``q_k(s, a) = P(FAIL | s, a) + sum_{s'} P(s' | s, a) v_{k-1}(s')``

(DONE contributes 0), so ``q_H(s, a)`` is the least probability of reaching the unsafe set
within H steps after taking ``a`` in ``s`` when every later step acts as safely as
possible: Storm's ``Pmin=? [F<=H-1 "unsafe"]`` of the successors, expanded by one step
for the action (and ``min_a q_H`` is Storm's ``Pmin=? [F<=H "unsafe"]``;
:mod:`shieldkit.formal.storm` checks both). ``H = 1`` is the one-step risk.

The iteration is vectorised (one sparse product and a strided minimum per step, no loop
over states), restricted to the states whose value can be positive within the horizon
(:func:`~shieldkit.formal.graph.failure_distance`: the others are exactly 0), and stops
early at an exact fixed point. For ``H = None`` (unbounded), the winning region is fixed
at 0 and the states that fail with certainty at 1 (graph search), and *interval
iteration* runs a lower bound up from 0 and an upper bound down from 1 until they are
within ``tol``: the reported risk is the upper bound, so it never understates the truth
and overstates it by at most ``tol``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from shieldkit._validation import check_int, check_positive_float
from shieldkit.errors import ShieldkitError
from shieldkit.formal._sparse import add_matvec
from shieldkit.formal.graph import (
    NEVER,
    _certain_failure,
    _failure_distance,
    _state_to_rows,
    failure_distance,
)

if TYPE_CHECKING:
    from shieldkit.formal.mdp import FiniteMDP

#: The default tolerance of the unbounded analysis (sound: an upper bound within it).
TOLERANCE = 1e-10


class NotConvergedError(ShieldkitError):
    """Interval iteration did not close the gap within the allowed iterations."""


class SafetyAnalysis(NamedTuple):
    """Result of :func:`analyse`.

    Attributes
    ----------
    action_risk : ndarray of shape (n_states, n_actions)
        q(s, a): the least probability of failing within the horizon after taking ``a``
        in ``s`` (unbounded: an upper bound within ``gap`` of it). 1.0 for an action
        without outcomes and in the unsafe states.
    state_risk : ndarray of shape (n_states,)
        min over the available actions of ``action_risk``.
    action_risk_lower : ndarray of shape (n_states, n_actions)
        A lower bound (equal to ``action_risk`` for a finite horizon).
    horizon : int or None
    gap : float
        Largest difference between the upper and lower bound (0 for a finite horizon).
    iterations : int
        Bellman updates run.
    """

    action_risk: np.ndarray
    state_risk: np.ndarray
    action_risk_lower: np.ndarray
    horizon: int | None
    gap: float
    iterations: int


class _Restricted(NamedTuple):
    states: np.ndarray  # the iterated states, ascending
    matrix: object  # CSR rows of their actions, columns of the iterated states
    base: np.ndarray  # constant part per row: P(FAIL) (+ P(certain failure)), +inf if
    # the action is unavailable


def _failing(mdp: FiniteMDP, fixed_one: np.ndarray | None) -> np.ndarray:
    """A vector over the transitions' columns: 1 at FAIL and at the states of the mask
    ``fixed_one`` (shape (n_states,)), 0 elsewhere (DONE too); shape (n_states + 2,)."""
    out = np.zeros(mdp.n_states + 2)
    if fixed_one is not None:
        out[:mdp.n_states][fixed_one] = 1.0
    out[mdp.fail] = 1.0
    return out


def _restrict(mdp: FiniteMDP, states: np.ndarray, fixed_one: np.ndarray | None) -> _Restricted:
    k = mdp.n_actions
    rows = (states[:, None] * k + np.arange(k)).reshape(-1)
    block = mdp.transitions[rows]
    base = np.zeros(len(rows))
    # P(FAIL) (+ P(certain failure)) per row: one product, no column slicing
    add_matvec(block, _failing(mdp, fixed_one), base)
    base[~mdp.available.reshape(-1)[rows]] = np.inf
    matrix = block[:, states].tocsr()
    return _Restricted(states, matrix, base)


def _bellman(system: _Restricted, x: np.ndarray, work: np.ndarray, out: np.ndarray,
             k: int) -> np.ndarray:
    """``out[i] = min_a (base + matrix @ x)[i * k + a]``."""
    np.copyto(work, system.base)
    add_matvec(system.matrix, x, work)
    return _action_min(work, k, out)


def _action_min(work: np.ndarray, k: int, out: np.ndarray) -> np.ndarray:
    """``out[i] = min_a work[i * k + a]`` by strided minima (numpy's ``min(axis=1)`` over
    a length-k axis is several times slower)."""
    if k == 1:
        np.copyto(out, work)
        return out
    np.minimum(work[0::k], work[1::k], out=out)
    for a in range(2, k):
        np.minimum(out, work[a::k], out=out)
    return out


def _action_values(mdp: FiniteMDP, v: np.ndarray) -> np.ndarray:
    """q = P(FAIL) + P @ v over every (s, a), with the fail-closed conventions."""
    matrix = mdp.transitions
    extended = np.concatenate([v, [1.0, 0.0]])  # FAIL counts 1, DONE 0: one product
    q = np.zeros(matrix.shape[0])
    add_matvec(matrix, extended, q)
    q = q.reshape(mdp.n_states, mdp.n_actions)
    q[(np.diff(matrix.indptr) == 0).reshape(q.shape)] = 1.0  # no outcomes: fail closed
    q[mdp.unsafe_states] = 1.0
    np.minimum(q, 1.0, out=q)  # rounding may pass 1 by an ulp
    return q


def _state_values(mdp: FiniteMDP, q: np.ndarray) -> np.ndarray:
    masked = np.where(mdp.available, q, np.inf).reshape(-1)
    return _action_min(masked, mdp.n_actions, np.empty(mdp.n_states))


def analyse(mdp: FiniteMDP, horizon: int | None = None, *, tol: float = TOLERANCE,
            max_iterations: int = 1_000_000) -> SafetyAnalysis:
    """The least probability of failing, per (state, action), within ``horizon`` steps.

    Parameters
    ----------
    mdp : FiniteMDP
    horizon : int >= 1 or None
        Steps counted from the action itself; None: unbounded (ever).
    tol : float
        Unbounded only: the largest gap between the reported upper bound and the truth.
    max_iterations : int
        Unbounded only: raise :class:`NotConvergedError` beyond this many updates.

    Returns
    -------
    SafetyAnalysis
    """
    k = mdp.n_actions
    if horizon is not None:
        horizon = check_int(horizon, "horizon", min_value=1)
        dist = failure_distance(mdp, max_distance=horizon)
        states = np.flatnonzero((dist.state <= horizon - 1) & ~mdp.unsafe_states)
        x = np.zeros(len(states))
        iterations = 0
        if len(states):
            system = _restrict(mdp, states, None)
            work = np.empty(len(system.base))
            nxt = np.empty_like(x)
            for _ in range(horizon - 1):
                _bellman(system, x, work, nxt, k)
                iterations += 1
                if np.array_equal(nxt, x):
                    break  # an exact fixed point: further steps change nothing
                x, nxt = nxt, x
        v = np.zeros(mdp.n_states)
        v[states] = x
        q = _action_values(mdp, v)
        return SafetyAnalysis(q, _state_values(mdp, q), q, horizon, 0.0, iterations)
    tol = check_positive_float(tol, "tol")
    max_iterations = check_int(max_iterations, "max_iterations", min_value=1)
    reverse = _state_to_rows(mdp)  # one transpose for both graph searches
    dist = _failure_distance(mdp, None, reverse)
    region = (dist.state == NEVER) & ~mdp.unsafe_states
    certain = _certain_failure(mdp, region, reverse)
    states = np.flatnonzero(~region & ~certain & ~mdp.unsafe_states)
    lower, upper = np.zeros(len(states)), np.ones(len(states))
    iterations, gap = 0, 0.0
    if len(states):
        system = _restrict(mdp, states, certain)
        work = np.empty(len(system.base))
        spare_lower, spare_upper = np.empty_like(lower), np.empty_like(upper)
        gap = 1.0
        while gap > tol:
            if iterations >= max_iterations:
                raise NotConvergedError(
                    f"interval iteration left a gap of {gap!r} after {iterations} "
                    f"iterations (tol == {tol!r}); raise max_iterations")
            lower, spare_lower = _bellman(system, lower, work, spare_lower, k), lower
            upper, spare_upper = _bellman(system, upper, work, spare_upper, k), upper
            iterations += 1
            np.subtract(upper, lower, out=spare_upper)
            gap = float(spare_upper.max())
    results = []
    for values in (upper, lower):
        v = certain.astype(np.float64)
        v[states] = values
        results.append(_action_values(mdp, v))
    q_upper, q_lower = results
    return SafetyAnalysis(q_upper, _state_values(mdp, q_upper), q_lower, None, gap,
                          iterations)


def reach_probability(mdp: FiniteMDP, horizon: int | None = None, *,
                      tol: float = TOLERANCE) -> np.ndarray:
    """:func:`analyse`'s ``action_risk``, shape (n_states, n_actions)."""
    return analyse(mdp, horizon, tol=tol).action_risk
