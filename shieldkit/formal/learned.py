"""Models learned from transitions, with a confidence bound: an interval MDP.

The formal counterpart of the paper's contextual affordance: learn where mistakes are
harmless (a controlled setup), then shield with a bound. From the counts ``N(s, a, o)``
of collected transitions (``o`` a next state, FAIL for an unsafe step, DONE for a safe
end) the empirical distribution ``P^(. | s, a)`` is within

    eps(s, a) = sqrt(2 / N(s, a) * (m * ln 2 + ln(K / alpha)))

of the true one in L1 norm, for every one of the K visited pairs at once, with
probability at least ``1 - alpha`` (Weissman et al. 2003's inequality and a union bound;
``m`` outcomes possible: every column with ``support="all"``, the observed ones with
``support="observed"``, which assumes no unseen outcome exists). Robust value iteration
then bounds each action's least failure probability from above over every distribution
in that set. Pairs never seen fail closed (risk 1).

The guarantee: with probability at least ``1 - alpha`` over the data (transitions drawn
from fixed Markov probabilities, as on one map), every ``risk_table_[s, a]`` is at least
the true least probability of failing after ``a`` in ``s``. Shields built on it inherit
their model-based guarantee at that confidence.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp

from shieldkit._validation import check_int, check_positive_float, check_probability
from shieldkit.errors import InvalidInputError
from shieldkit.formal.analysis import TOLERANCE
from shieldkit.formal.predictors import _MDPPredictor

SUPPORTS = ("all", "observed")


class TransitionCounts:
    """``N(s, a, outcome)`` as a sparse matrix (n_states * n_actions, n_states + 2).

    Columns: the next state, then FAIL (an unsafe step), then DONE (a safe episode end).
    """

    def __init__(self, n_states: int, n_actions: int, matrix: sp.csr_matrix):
        self.n_states = check_int(n_states, "n_states", min_value=1)
        self.n_actions = check_int(n_actions, "n_actions", min_value=1)
        if matrix.shape != (n_states * n_actions, n_states + 2):
            raise InvalidInputError(f"counts have shape {matrix.shape}, expected "
                                    f"({n_states * n_actions}, {n_states + 2})")
        self.matrix = sp.csr_matrix(matrix, dtype=np.float64, copy=True)
        # One stored entry per observed outcome: the observed support counts entries, and
        # scipy 1.13 keeps the duplicates of a matrix built from (data, (row, col)).
        self.matrix.sum_duplicates()
        self.matrix.eliminate_zeros()

    @classmethod
    def from_transitions(cls, n_states: int, n_actions: int, states: Any, actions: Any,
                         next_states: Any, unsafe: Any, terminated: Any = None
                         ) -> TransitionCounts:
        """Counts of labelled transitions (arrays of shape (n,)): an unsafe step counts as
        FAIL, a safe terminated one as DONE, any other as its next state."""
        states, actions = np.asarray(states, np.int64), np.asarray(actions, np.int64)
        next_states = np.asarray(next_states, np.int64)
        unsafe = np.asarray(unsafe, dtype=bool)
        ended = (np.zeros(len(states), bool) if terminated is None
                 else np.asarray(terminated, dtype=bool))
        if not (len(states) == len(actions) == len(next_states) == len(unsafe)
                == len(ended)):
            raise InvalidInputError("states, actions, next_states, unsafe and terminated "
                                    "must have the same length")
        for name, values, bound in (("states", states, n_states), ("actions", actions,
                                    n_actions), ("next_states", next_states, n_states)):
            if len(values) and (values.min() < 0 or values.max() >= bound):
                raise InvalidInputError(f"{name} must be in [0, {bound})")
        cols = np.where(unsafe, n_states, np.where(ended, n_states + 1, next_states))
        matrix = sp.csr_matrix((np.ones(len(states)), (states * n_actions + actions, cols)),
                               shape=(n_states * n_actions, n_states + 2))
        return cls(n_states, n_actions, matrix)

    @property
    def visits(self) -> np.ndarray:
        """N(s, a), shape (n_states, n_actions)."""
        return np.asarray(self.matrix.sum(axis=1)).reshape(self.n_states, self.n_actions)

    def radius(self, alpha: float, support: str = "all") -> np.ndarray:
        """eps(s, a) of the module docstring, shape (n_states * n_actions,); inf where a
        pair was never visited."""
        alpha = check_probability(alpha, "alpha")
        if not 0 < alpha < 1:
            raise InvalidInputError(f"alpha == {alpha!r}, must be in (0, 1)")
        if support not in SUPPORTS:
            raise InvalidInputError(f"support == {support!r}, must be one of {SUPPORTS}")
        visits = self.visits.reshape(-1)
        pairs = max(int((visits > 0).sum()), 1)
        outcomes = (np.full(len(visits), self.n_states + 2) if support == "all"
                    else np.diff(self.matrix.indptr))
        with np.errstate(divide="ignore"):
            radius = np.sqrt(2.0 / visits * (outcomes * math.log(2.0)
                                             + math.log(pairs / alpha)))
        radius[visits == 0] = np.inf
        return radius


class IntervalRiskPredictor(_MDPPredictor):
    """Upper bounds of the least failure probability under every model within the
    confidence set of :class:`TransitionCounts` (see the module docstring).

    Parameters
    ----------
    counts : TransitionCounts
    alpha : float in (0, 1), default 0.05
        1 - confidence.
    horizon : int or None, default None
        Steps counted from the action; None: unbounded.
    support : {"all", "observed"}, default "all"
    tol : float
        Unbounded: iteration stops when no bound moves by more than this (every iterate
        is already an upper bound, so stopping early is sound).
    available : array-like of bool, shape (n_states, n_actions), optional
    """

    def __init__(self, counts: TransitionCounts, alpha: float = 0.05,
                 horizon: int | None = None, support: str = "all", tol: float = TOLERANCE,
                 available: Any = None):
        self.counts = counts
        self.alpha = alpha
        self.horizon = horizon
        self.support = support
        self.tol = tol
        self.available = available

    @property
    def n_actions_(self) -> int:  # type: ignore[override]
        return self.counts.n_actions

    @property
    def n_observations(self) -> int:  # type: ignore[override]
        return self.counts.n_states

    def _mdp(self) -> Any:
        raise InvalidInputError("an IntervalRiskPredictor has counts, not one MDP")

    @property
    def available_(self) -> np.ndarray:
        shape = (self.counts.n_states, self.counts.n_actions)
        if self.available is None:
            return np.ones(shape, dtype=bool)
        available = np.asarray(self.available, dtype=bool)
        if available.shape != shape:
            raise InvalidInputError(f"available has shape {available.shape}, expected "
                                    f"{shape}")
        return available

    @property
    def state_risk_(self) -> np.ndarray:
        """min over the available actions of the risk bound, shape (n_states,)."""
        return np.where(self.available_, self.risk_table_, np.inf).min(axis=1)

    def _compute(self) -> np.ndarray:
        counts = self.counts
        n, k = counts.n_states, counts.n_actions
        matrix = counts.matrix
        visits = np.asarray(matrix.sum(axis=1)).ravel()
        seen = visits > 0
        safe_visits = np.where(seen, visits, 1.0)
        estimate = sp.diags(1.0 / safe_visits) @ matrix  # P^, rows of unseen pairs empty
        estimate = estimate.tocsr()
        half = np.minimum(counts.radius(self.alpha, self.support) / 2.0, 1.0)
        starts = estimate.indptr[:-1][seen]
        unavailable = ~self.available_.reshape(-1)
        horizon = (None if self.horizon is None
                   else check_int(self.horizon, "horizon", min_value=1))
        tol = check_positive_float(self.tol, "tol")
        # Finite horizon: v_0 = 0 and H - 1 robust Bellman steps. Unbounded: down from 1,
        # where every iterate bounds the truth from above, until no bound moves by tol.
        values = np.zeros(n + 2) if horizon is not None else np.ones(n + 2)
        values[n], values[n + 1] = 1.0, 0.0
        # Iterating down from 1 cannot leave a safe loop (a "wait" self-loop keeps its 1
        # for ever): with the observed support assumed to be the true one, the states that
        # can avoid FAIL for certain on that support have risk 0 under every model in the
        # set, so they are fixed at 0 (Storm's prob0 step). With support "all" any
        # outcome is possible and no state is surely safe.
        sure = (self._surely_safe(estimate, seen) if horizon is None
                and self.support == "observed" else None)
        if sure is not None:
            values[:n][sure] = 0.0
        steps = horizon - 1 if horizon is not None else None
        done = 0
        while True:
            q = self._robust_q(estimate, values, half, seen, starts)
            if steps is not None and done >= steps:
                break
            state = np.where(unavailable, np.inf, q).reshape(n, k).min(axis=1)
            if sure is not None:
                state[sure] = 0.0
            change = float(np.abs(state - values[:n]).max())
            values[:n] = state
            done += 1
            if steps is None and change <= tol:
                q = self._robust_q(estimate, values, half, seen, starts)
                break
        return q.reshape(n, k)

    def _surely_safe(self, estimate: sp.csr_matrix, seen: np.ndarray) -> np.ndarray:
        """The winning region of the observed support (unseen pairs lead to FAIL)."""
        from shieldkit.formal.graph import winning_region
        from shieldkit.formal.mdp import FiniteMDP

        n, k = self.counts.n_states, self.counts.n_actions
        fail = sp.csr_matrix((np.ones(int((~seen).sum())), (np.flatnonzero(~seen),
                              np.full(int((~seen).sum()), n))), shape=estimate.shape)
        available = self.available_ & seen.reshape(n, k)
        available[~available.any(axis=1)] = True  # unseen everywhere: its FAIL rows
        support = FiniteMDP(n, k, (estimate + fail).tocsr(), available, np.zeros(n, bool))
        return winning_region(support)

    def _robust_q(self, estimate: sp.csr_matrix, values: np.ndarray, half: np.ndarray,
                  seen: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """max over the confidence set of P(FAIL) + P . v, per (s, a): move up to eps/2 of
        mass from the lowest-valued outcomes to the worst one (FAIL, value 1, or the
        worst observed outcome with ``support="observed"``)."""
        q = np.ones(estimate.shape[0])
        if not len(starts):  # nothing observed: every pair fails closed
            return q
        expected = estimate @ values
        outcome_values = values[estimate.indices]
        lowest = np.minimum.reduceat(outcome_values, starts)
        worst = (np.maximum.reduceat(outcome_values, starts) if self.support == "observed"
                 else 1.0)
        q[seen] = np.minimum(1.0, expected[seen] + half[seen] * (worst - lowest))
        return q
