"""Small random MDPs and the brute-force references of the formal analysis, shared by
the suites of ``tests/formal`` (imported as ``tests._support.mdps``).

The references are written from the definitions, on the dense matrix of the MDP:

- finite horizon: ``v_0 = 0``, ``q_h = P(FAIL) + P v_{h-1}``, ``v_h = min`` over the
  available actions, every state, every step (no restriction, no early stop, no graph);
- unbounded: the least probability of ever failing, exactly, as the minimum over every
  memoryless deterministic policy of the solution of its linear system (a minimising
  policy of this kind exists for reachability in a finite MDP).
"""

from __future__ import annotations

import itertools

import numpy as np

from shieldkit.formal import FiniteMDP

__all__ = ["brute_force_risk", "brute_force_values", "chain", "dense", "geometric",
           "random_mdp"]


def random_mdp(rng: np.random.Generator, n_states: int | None = None,
               n_actions: int | None = None, *, unsafe: bool = True,
               unavailable: bool = True) -> FiniteMDP:
    """A small random MDP: 1-3 outcomes per (s, a) among the states, FAIL and DONE
    (self-loops included), some actions without outcomes or unavailable, some unsafe
    states. Every state keeps action 0 available with an outcome."""
    n = int(rng.integers(1, 6)) if n_states is None else n_states
    k = int(rng.integers(1, 4)) if n_actions is None else n_actions
    table = np.zeros((n * k, n + 2))
    for row in range(n * k):
        if unavailable and row % k and rng.random() < 0.15:
            continue  # an action without outcomes
        cols = rng.choice(n + 2, size=int(rng.integers(1, 4)), replace=False)
        weights = rng.random(len(cols)) + 0.05
        table[row, cols] = weights / weights.sum()
    available = (rng.random((n, k)) < 0.85) if unavailable else np.ones((n, k), bool)
    available[:, 0] = True
    unsafe_states = (rng.random(n) < 0.15) if unsafe else None
    rows, cols = np.nonzero(table)
    return FiniteMDP.from_outcomes(n, k, rows, cols, table[rows, cols],
                                   unsafe_states=unsafe_states, available=available)


def dense(mdp: FiniteMDP) -> np.ndarray:
    """P(outcome | s, a), shape (n_states, n_actions, n_states + 2)."""
    return mdp.transitions.toarray().reshape(mdp.n_states, mdp.n_actions, mdp.n_states + 2)


def _fail_closed(mdp: FiniteMDP, table: np.ndarray, q: np.ndarray) -> np.ndarray:
    q = q.copy()
    q[table.sum(axis=2) == 0] = 1.0  # an action without outcomes
    q[mdp.unsafe_states] = 1.0
    return q


def brute_force_values(mdp: FiniteMDP, horizon: int | None) -> np.ndarray:
    """v(s): the least probability of failing within ``horizon`` steps from s (ever,
    exactly, for None), shape (n_states,)."""
    table, n = dense(mdp), mdp.n_states
    if horizon is not None:
        v = np.zeros(n)
        for _ in range(horizon):
            q = _fail_closed(mdp, table, table[:, :, n] + table[:, :, :n] @ v)
            v = np.where(mdp.available, q, np.inf).min(axis=1)
        return v
    best = np.ones(n)
    choices = [np.flatnonzero(mdp.available[s]) for s in range(n)]
    for policy in itertools.product(*choices):
        step = table[np.arange(n), list(policy)].copy()  # (n, n + 2)
        step[mdp.unsafe_states] = 0.0
        step[mdp.unsafe_states, n] = 1.0
        reaches = step[:, n] > 0  # states that can reach FAIL under this policy
        while True:
            more = reaches | ((step[:, :n] > 0) & reaches[None, :]).any(axis=1)
            if (more == reaches).all():
                break
            reaches = more
        x = np.zeros(n)
        idx = np.flatnonzero(reaches)
        if len(idx):
            x[idx] = np.linalg.solve(np.eye(len(idx)) - step[np.ix_(idx, idx)],
                                     step[idx, n])
        best = np.minimum(best, x)
    return best


def brute_force_risk(mdp: FiniteMDP, horizon: int | None) -> np.ndarray:
    """q(s, a) by the definitions of the module docstring, shape (n_states, n_actions)."""
    table, n = dense(mdp), mdp.n_states
    v = np.zeros(n) if horizon == 1 else brute_force_values(
        mdp, None if horizon is None else horizon - 1)
    return _fail_closed(mdp, table, table[:, :, n] + table[:, :, :n] @ v)


def chain(p_fail: float = 0.5) -> FiniteMDP:
    """s0 -> s1 surely; in s1 the only action fails with ``p_fail``, else stays."""
    t = np.zeros((2, 1, 4))
    t[0, 0, 1] = 1.0
    t[1, 0, 2], t[1, 0, 1] = p_fail, 1.0 - p_fail
    rows, cols = np.nonzero(t.reshape(2, 4))
    return FiniteMDP.from_outcomes(2, 1, rows, cols, t.reshape(2, 4)[rows, cols])


def geometric(p_fail: float, p_done: float) -> FiniteMDP:
    """One state: fail with ``p_fail``, end safely with ``p_done``, else stay. The least
    probability of ever failing is ``p_fail / (p_fail + p_done)``."""
    return FiniteMDP.from_outcomes(1, 1, [0, 0, 0], [1, 2, 0],
                                   [p_fail, p_done, 1.0 - p_fail - p_done])
