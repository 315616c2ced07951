"""Models learned from transitions, with a confidence bound: robust value iteration.

The formal counterpart of the paper's contextual affordance: learn where mistakes are
harmless (a controlled setup), then shield with a bound. From the counts ``N(s, a, o)``
of collected transitions (``o`` a next state, FAIL for an unsafe step, DONE for a safe
end), every visited pair gets a confidence region of outcome distributions
(:class:`~shieldkit.formal.confidence.ConfidenceRegion`: a time-uniform interval per
observed outcome, and a bound on the mass of the outcomes never observed, which is
valued as a failure). Robust value iteration then bounds each action's least failure
probability from above over every model in those regions. Pairs never seen fail closed
(risk 1).

The guarantee: with probability ≥ 1 − α over the data, if the transitions of each
visited pair are i.i.d. draws from a fixed distribution (the outcome of a pair's k-th
visit is independent of everything before it; how often a pair is visited may depend on
the data, as when a fall ends the episode) [and if every nonzero transition probability
is ≥ ``p_min``, when ``p_min`` is given], every ``risk_table_[s, a]`` is at least the
true least probability of failing within the horizon after ``a`` in ``s``, at every
horizon and unbounded at once. With ``p_min`` the observed support of a pair is trusted
where missing an outcome is unlikely, and that chance is charged to ``alpha``; nothing
else is assumed. Shields built on it inherit their model-based guarantee on the same
terms.

Without ``p_min`` nothing is assumed about unseen outcomes, so no state is surely safe:
every step carries some unseen mass, valued as a failure. A finite-horizon bound adds
these up; the unbounded bound comes down from 1 only where the data show a way to a safe
end (DONE), so far, rarely visited regions, and safe loops that never end, stay at 1
(fail closed). ``support="observed"``, which assumed that no unseen outcome exists, is
gone: no confidence level covered it.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from shieldkit._validation import check_int, check_positive_float, check_probability
from shieldkit.errors import InvalidInputError
from shieldkit.formal.analysis import TOLERANCE
from shieldkit.formal.confidence import ConfidenceRegion, outside_stacklevel
from shieldkit.formal.graph import winning_region
from shieldkit.formal.mdp import FiniteMDP
from shieldkit.formal.predictors import _MDPPredictor

#: The former ``support`` spellings (see :class:`IntervalRiskPredictor`).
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
        if self.matrix.nnz and (self.matrix.data < 0).any():
            raise InvalidInputError("counts must be >= 0")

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

    def region(self, alpha: float, p_min: float | None = None, pairs: int | None = None
               ) -> ConfidenceRegion:
        """The confidence region of every pair (:mod:`shieldkit.formal.confidence`).

        Parameters
        ----------
        alpha : float in (0, 1)
        p_min : float in (0, 1], optional
            Declared least nonzero transition probability.
        pairs : int, optional
            The pairs of the union bound; default every (state, action).

        Returns
        -------
        ConfidenceRegion
            Rows ``s * n_actions + a``.
        """
        pairs = (self.n_states * self.n_actions if pairs is None
                 else check_int(pairs, "pairs", min_value=1))
        return ConfidenceRegion.from_counts(self.matrix, alpha, pairs=pairs, p_min=p_min)

    def radius(self, alpha: float, support: str = "all") -> np.ndarray:
        """Deprecated: the L1 radius of Weissman et al.'s (2003) inequality, shape
        (n_states * n_actions,), inf where a pair was never visited.
        ``IntervalRiskPredictor`` no longer uses it (:meth:`region` is tighter and
        sound); removed in shieldkit 0.4."""
        warnings.warn("TransitionCounts.radius is deprecated and unused by "
                      "IntervalRiskPredictor (see TransitionCounts.region); it will be "
                      "removed in shieldkit 0.4", DeprecationWarning, stacklevel=2)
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
    """Upper bounds of the least failure probability under every model in the
    confidence regions of the counts (see the module docstring).

    Guarantee: with probability ≥ 1 − α over the data, if the transitions of each
    visited pair are i.i.d. draws from a fixed distribution [and if every nonzero
    transition probability is ≥ ``p_min``, when ``p_min`` is given], every
    ``risk_table_[s, a]`` is ≥ the true least probability of failing within ``horizon``
    steps after ``a`` in ``s`` (ever, for ``horizon=None``), and ``state_risk_[s]`` ≥ the
    true ``v(s)``. The union bound covers the available pairs (``available``, fixed
    before the data).

    Parameters
    ----------
    counts : TransitionCounts
    alpha : float in (0, 1), default 0.05
        1 - confidence.
    horizon : int or None, default None
        Steps counted from the action; None: unbounded.
    support : None
        Deprecated. ``"all"`` (the former default) warns and is the default region;
        ``"observed"`` (which assumed that every outcome of a visited pair had been
        observed: unsound) raises :class:`~shieldkit.errors.InvalidInputError` that
        points to ``p_min``.
    tol : float
        Unbounded: iteration stops when no bound moves by more than this (every iterate
        is already an upper bound, so stopping early is sound).
    available : array-like of bool, shape (n_states, n_actions), optional
        The actions the agent may take (default all); the union bound covers these
        pairs, so fix it before looking at the data.
    p_min : float in (0, 1], optional
        Declared least nonzero transition probability (an assumption, part of the
        guarantee; FrozenLake's slips: 1/3). Tightens the bounds and lets the unbounded
        analysis fix the states that are surely safe on the trusted supports at 0.
    max_iterations : int, default 100000
        Unbounded: stop after this many robust Bellman updates (sound: an upper bound).
    """

    def __init__(self, counts: TransitionCounts, alpha: float = 0.05,
                 horizon: int | None = None, support: str | None = None,
                 tol: float = TOLERANCE, available: Any = None, *,
                 p_min: float | None = None, max_iterations: int = 100_000):
        self.counts = counts
        self.alpha = alpha
        self.horizon = horizon
        self.support = support
        self.tol = tol
        self.available = available
        self.p_min = p_min
        self.max_iterations = max_iterations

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

    @property
    def region_(self) -> ConfidenceRegion:
        """The confidence region the bounds are computed over (rows s * n_actions + a)."""
        region = vars(self).get("_region")
        if region is None:
            region = self._region = self._build_region()
        return region

    def _check_support(self) -> None:
        support = self.support
        if support is None:
            return
        if support == "all":
            warnings.warn("IntervalRiskPredictor(support='all') is deprecated: the "
                          "default region assumes nothing about unseen outcomes (and is "
                          "tighter than the former L1 ball); drop the argument (removed "
                          "in shieldkit 0.4)", DeprecationWarning,
                          stacklevel=outside_stacklevel())
            return
        if support == "observed":
            raise InvalidInputError(
                "support == 'observed' is removed: it assumed that every possible outcome "
                "of a visited pair had been observed, which no confidence level covers; "
                "declare p_min=<the least nonzero transition probability> instead, which "
                "trusts an observed support only when missing an outcome is unlikely "
                "and charges that chance to alpha")
        raise InvalidInputError(f"support == {support!r}, must be None (deprecated: "
                                f"'all')")

    def _build_region(self) -> ConfidenceRegion:
        self._check_support()
        pairs = max(int(self.available_.sum()), 1)
        return self.counts.region(self.alpha, self.p_min, pairs)

    def _surely_safe(self, region: ConfidenceRegion) -> np.ndarray:
        """States that avoid FAIL for certain when every trusted pair keeps to its
        observed support and every other pair may fail: the winning region of that
        support, a subset of the true one on the confidence event. Shape (n_states,)."""
        n, k = self.counts.n_states, self.counts.n_actions
        if not region.trusted.any():
            return np.zeros(n, dtype=bool)
        available = self.available_.copy()
        stuck = ~available.any(axis=1)  # no action at all: never surely safe
        available[stuck] = True
        trusted = region.trusted & ~np.repeat(stuck, k)
        rows = np.arange(n * k)
        fail = sp.csr_matrix((np.ones(n * k), (rows, np.full(n * k, n))),
                             shape=self.counts.matrix.shape)
        support = sp.csr_matrix(sp.diags(trusted.astype(np.float64)) @ self.counts.matrix
                                + sp.diags((~trusted).astype(np.float64)) @ fail)
        sums = np.asarray(support.sum(axis=1)).ravel()
        support = sp.csr_matrix(sp.diags(1.0 / sums) @ support)
        return winning_region(FiniteMDP(n, k, support, available, np.zeros(n, dtype=bool)))

    def _compute(self) -> np.ndarray:
        counts = self.counts
        n, k = counts.n_states, counts.n_actions
        horizon = (None if self.horizon is None
                   else check_int(self.horizon, "horizon", min_value=1))
        tol = check_positive_float(self.tol, "tol")
        max_iterations = check_int(self.max_iterations, "max_iterations", min_value=1)
        region = self.region_
        unavailable = ~self.available_.reshape(-1)
        # Finite horizon: v_0 = 0 and H - 1 robust Bellman steps. Unbounded: down from 1,
        # where every iterate bounds the truth from above (the robust operator is
        # monotone and above the true one on the confidence event), with the surely safe
        # states fixed at 0 (Storm's prob0 step; none without p_min).
        values = np.zeros(n + 2) if horizon is not None else np.ones(n + 2)
        values[n], values[n + 1] = 1.0, 0.0
        sure = self._surely_safe(region) if horizon is None else np.zeros(n, bool)
        values[:n][sure] = 0.0
        steps = horizon - 1 if horizon is not None else max_iterations
        for _ in range(steps):
            q = region.worst_case(values)
            state = np.where(unavailable, 1.0, q).reshape(n, k).min(axis=1)
            state[sure] = 0.0
            change = float(np.abs(state - values[:n]).max())
            values[:n] = state
            if horizon is None and change <= tol:
                break
        return region.worst_case(values).reshape(n, k)
