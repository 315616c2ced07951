"""Confidence regions for the outcome distributions of visited (state, action) pairs.

A pair visited ``n`` times, with ``c_o`` visits ending in each observed outcome ``o`` (a
next state, FAIL or DONE), gets a region of distributions that contains its true
``P(. | s, a)`` with high probability. Three bounds make it, each *time-uniform* (it holds
at every ``n`` at once, so it stays valid when how often a pair is visited depends on its
own outcomes, as it does when a fall ends the episode):

1. **each observed outcome**: ``P(o)`` lies in the beta-binomial mixture confidence
   sequence (Robbins 1970; Howard, Ramdas, McAuliffe and Sekhon 2021, "Time-uniform,
   nonparametric, nonasymptotic confidence sequences", Ann. Statist., sec. on conjugate
   mixtures) ``{p : c ln p + (n - c) ln(1 - p) > ln B(c + 1, n - c + 1) + ln delta}``: the
   uniform-prior mixture of the Bernoulli likelihood ratios is a nonnegative martingale
   under the true ``p``, so by Ville's inequality it ever exceeds ``1 / delta`` with
   probability at most ``delta``.
2. **the unseen mass** ``M_n``, the total probability of the outcomes not observed in
   ``n`` draws, without any assumption: with ``D_n`` the number of distinct outcomes
   observed, a draw is new with probability ``M_{i-1} >= M_n`` given the past, so
   ``exp(-lam D_n + (1 - e^-lam) sum_i M_{i-1})`` is a nonnegative supermartingale and
   (Ville again) ``M_n <= (lam D_n + ln(1 / delta)) / ((1 - e^-lam) n)`` for every ``n``
   at once with probability ``>= 1 - delta``. It is of order ``1 / n`` when every outcome
   has been seen (the rate of the best possible bound: an outcome of probability
   ``ln(1 / delta) / n`` stays unseen with probability ``delta``); the Good-Turing bound
   of McAllester and Schapire (2000), ``N_1 / n + (2 sqrt 2 + sqrt 3) sqrt(ln(3 /
   delta) / n)``, is of order ``1 / sqrt n`` (:func:`good_turing_bound`, for comparison).
3. **with a declared** ``p_min`` (every nonzero transition probability is at least
   ``p_min``; the assumption of PAC statistical model checking, Ashok, Kretinsky and
   Weininger, CAV 2019): at most ``J = floor(1 / p_min)`` outcomes are possible, each
   unseen after ``n0`` draws with probability at most ``(1 - p_min) ** n0``, so a pair
   visited ``n >= n0`` times, ``J (1 - p_min) ** n0 <= delta``, has no unseen outcome
   (its observed support is the true one) with probability ``>= 1 - delta`` (at every
   ``n >= n0`` at once: an outcome unseen after ``n`` draws was unseen after ``n0``); so
   does a pair whose unseen-mass bound (2.) is below ``p_min``, and one whose observed
   outcomes' lower bounds leave less than ``p_min`` for another (three FrozenLake
   outcomes seen: 1/3 each). Every observed outcome has probability at least ``p_min``.
   A pair whose region is then empty (the data refute ``p_min`` at this confidence)
   fails closed, with a warning.

The union bound: ``alpha / 2`` is shared by the outcome bounds of every (available pair,
possible outcome) (``K * m`` of them, ``m`` the number of columns, or ``K * J`` with
``p_min``), ``alpha / 2`` by the unseen-mass bounds of the ``K`` pairs (halved between 2.
and 3. with ``p_min``). ``K`` is fixed before the data: the available pairs.

The robust step (:meth:`ConfidenceRegion.worst_case`) maximises the expected value over
the region exactly: every outcome at its lower bound, the rest of the mass to the
highest-valued outcomes first (the unseen mass to value 1, as if it failed), within the
upper bounds (Givan, Leach and Dean 2000; Nilim and El Ghaoui 2005), vectorised over
all pairs.
"""

from __future__ import annotations

import inspect
import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.special import betaln, xlog1py, xlogy

from shieldkit._validation import check_probability
from shieldkit.errors import InvalidInputError

#: The discovery supermartingale's fixed exponent (fixed before the data, as Ville's
#: inequality needs; near the best for 1-5 distinct outcomes and ln(1/delta) in 8-20).
DISCOVERY_LAMBDA = 2.0


def outside_stacklevel() -> int:
    """The ``stacklevel`` that points a warning raised by the caller of this function at
    the first frame outside shieldkit (the user's line)."""
    level, frame = 1, inspect.currentframe()
    frame = frame.f_back if frame is not None else None  # the caller: level 1
    while frame is not None and str(frame.f_globals.get("__name__", "")).startswith(
            "shieldkit"):
        frame = frame.f_back
        level += 1
    return level


def mixture_interval(successes: np.ndarray, trials: np.ndarray, delta: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Time-uniform confidence interval of a Bernoulli probability (point 1 above).

    Parameters
    ----------
    successes, trials : array-like of int, same shape, ``0 <= successes <= trials``,
        ``trials >= 1``
    delta : float in (0, 1)
        The probability that the interval ever (at any number of trials) misses.

    Returns
    -------
    lower, upper : ndarray of float64, the shape of ``successes``
        Rounded outwards (54 bisection steps, ending on the outer side).
    """
    if not 0 < delta < 1:
        raise InvalidInputError(f"delta == {delta!r}, must be in (0, 1)")
    c = np.asarray(successes, dtype=np.float64)
    n = np.asarray(trials, dtype=np.float64)
    if c.shape != n.shape or (n < 1).any() or (c < 0).any() or (c > n).any():
        raise InvalidInputError("successes and trials must have the same shape, with "
                                "0 <= successes <= trials and trials >= 1")
    threshold = betaln(c + 1.0, n - c + 1.0) + math.log(delta)
    # Both ends in one bisection: the lower end in [0, c / n], the upper in [c / n, 1];
    # ``outer`` is the end outside the set, ``inner`` the one inside it (c / n always is:
    # the mixture is at most the maximum likelihood, and ln delta < 0).
    centre = c / n
    cc, nn, tt = np.tile(c, 2), np.tile(n, 2), np.tile(threshold, 2)
    outer = np.concatenate([np.zeros_like(c), np.ones_like(c)])
    inner = np.tile(centre, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(54):  # to below float64's resolution on [0, 1]
            mid = 0.5 * (outer + inner)
            ok = xlogy(cc, mid) + xlog1py(nn - cc, -mid) > tt
            np.copyto(inner, mid, where=ok)
            np.copyto(outer, mid, where=~ok)
    lower, upper = outer[:c.size].reshape(c.shape), outer[c.size:].reshape(c.shape)
    lower[c == 0] = 0.0
    upper[c == n] = 1.0
    return lower, upper


def unseen_mass_bound(distinct: np.ndarray, trials: np.ndarray, delta: float
                      ) -> np.ndarray:
    """Time-uniform upper bound of the unseen mass, without assumption (point 2 above):
    ``min(1, (lam D + ln(1 / delta)) / ((1 - e^-lam) n))``, ``lam`` =
    :data:`DISCOVERY_LAMBDA`; 1 where ``n == 0``. Shapes as ``distinct``."""
    d = np.asarray(distinct, dtype=np.float64)
    n = np.asarray(trials, dtype=np.float64)
    lam = DISCOVERY_LAMBDA
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = (lam * d + math.log(1.0 / delta)) / ((1.0 - math.exp(-lam)) * n)
    return np.where(n > 0, np.minimum(bound, 1.0), 1.0)


def good_turing_bound(singletons: np.ndarray, trials: np.ndarray, delta: float
                      ) -> np.ndarray:
    """McAllester and Schapire's (2000) bound of the unseen mass at a fixed ``n``:
    ``N_1 / n + (2 sqrt 2 + sqrt 3) sqrt(ln(3 / delta) / n)``, capped at 1 (for
    comparison with :func:`unseen_mass_bound`; not time-uniform)."""
    n1 = np.asarray(singletons, dtype=np.float64)
    n = np.asarray(trials, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = n1 / n + (2 * math.sqrt(2) + math.sqrt(3)) * np.sqrt(math.log(3 / delta) / n)
    return np.where(n > 0, np.minimum(bound, 1.0), 1.0)


def support_visits(p_min: float, delta: float) -> int:
    """The fewest visits ``n0`` with ``floor(1 / p_min) (1 - p_min) ** n0 <= delta``
    (point 3 above): after them no outcome of probability ``>= p_min`` is unseen, with
    probability ``>= 1 - delta``."""
    if p_min >= 1.0:
        return 1
    outcomes = math.floor(1.0 / p_min + 1e-9)
    return max(1, math.ceil(math.log(delta / outcomes) / math.log1p(-p_min)))


@dataclass(frozen=True, eq=False)
class ConfidenceRegion:
    """Per pair (row of the counts), a box on the observed outcomes' probabilities and a
    bound on the unseen mass; see the module docstring.

    Attributes
    ----------
    indptr, indices : ndarray of int
        The observed outcomes of each row (the counts' CSR structure, canonical).
    lower, upper : ndarray of float64, shape (nnz,)
        Bounds of each observed outcome's probability.
    unseen : ndarray of float64, shape (n_rows,)
        Upper bound of the mass on outcomes never observed (1 for an unvisited row, 0 for
        a row whose observed support is trusted).
    visits : ndarray of float64, shape (n_rows,)
    trusted : ndarray of bool, shape (n_rows,)
        The observed support is the true one (only with ``p_min``).
    fail : int
        The column that receives the unseen mass (its value is 1 in every analysis).
    """

    indptr: np.ndarray
    indices: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    unseen: np.ndarray
    visits: np.ndarray
    trusted: np.ndarray
    fail: int

    @classmethod
    def from_counts(cls, counts: sp.csr_matrix, alpha: float, *, pairs: int,
                    p_min: float | None = None) -> ConfidenceRegion:
        """The region of every row of ``counts`` at confidence ``1 - alpha``.

        Parameters
        ----------
        counts : scipy.sparse.csr_matrix of shape (n_rows, n_columns)
            ``N(row, outcome)``; the column ``n_columns - 2`` is FAIL.
        alpha : float in (0, 1)
        pairs : int >= 1
            ``K``: the pairs the union bound covers (the available ones), fixed before
            the data.
        p_min : float in (0, 1], optional
            Declared least nonzero transition probability.

        Returns
        -------
        ConfidenceRegion
        """
        alpha = check_probability(alpha, "alpha")
        if not 0 < alpha < 1:
            raise InvalidInputError(f"alpha == {alpha!r}, must be in (0, 1)")
        if p_min is not None:
            p_min = check_probability(p_min, "p_min")
            if p_min <= 0:
                raise InvalidInputError(f"p_min == {p_min!r}, must be in (0, 1]")
        matrix = sp.csr_matrix(counts, dtype=np.float64, copy=True)
        matrix.sum_duplicates()
        matrix.eliminate_zeros()
        matrix.sort_indices()
        n_rows, n_columns = matrix.shape
        visits = np.asarray(matrix.sum(axis=1)).ravel()
        distinct = np.diff(matrix.indptr)
        row_of = np.repeat(np.arange(n_rows), distinct)
        outcomes = n_columns if p_min is None else math.floor(1.0 / p_min + 1e-9)
        if p_min is not None and distinct.max(initial=0) > outcomes:
            row = int(np.argmax(distinct))
            raise InvalidInputError(
                f"p_min == {p_min!r} is refuted by the data: row {row} has "
                f"{int(distinct[row])} distinct outcomes, more than floor(1 / p_min) == "
                f"{outcomes}")
        lower, upper = (mixture_interval(matrix.data, visits[row_of],
                                         alpha / 2 / (pairs * outcomes))
                        if matrix.nnz else (np.zeros(0), np.zeros(0)))
        if p_min is None:
            unseen = unseen_mass_bound(distinct, visits, alpha / 2 / pairs)
            trusted = np.zeros(n_rows, dtype=bool)
        else:
            refuted = upper < p_min
            if refuted.any():
                warnings.warn(f"p_min == {p_min!r}: {int(refuted.sum())} observed "
                              f"outcomes have an upper confidence bound below it (the "
                              f"data make the assumption unlikely); their bounds are "
                              f"raised to p_min", UserWarning, stacklevel=outside_stacklevel())
            # An observed outcome has a nonzero probability, so at least p_min; an unseen
            # one would need p_min too: no room for it once the observed lower bounds
            # leave less than p_min (three FrozenLake outcomes seen: 1/3 each).
            lower = np.maximum(lower, p_min)
            upper = np.maximum(upper, p_min)
            room = 1.0 - np.bincount(row_of, lower, minlength=n_rows)
            unseen = unseen_mass_bound(distinct, visits, alpha / 4 / pairs)
            trusted = (visits > 0) & ((visits >= support_visits(p_min, alpha / 4 / pairs))
                                      | (unseen < p_min) | (room < p_min * (1 - 1e-12)))
            unseen = np.where(trusted, 0.0, unseen)
            # No distribution left (the lower bounds sum above 1, or the upper ones
            # below it): the data refute p_min at this confidence; such a row fails
            # closed (only possible off the confidence event if the assumption holds).
            top = np.bincount(row_of, upper, minlength=n_rows) + unseen
            empty = (visits > 0) & ((room < -1e-12) | (top < 1.0 - 1e-12))
            if empty.any():
                warnings.warn(f"p_min == {p_min!r}: the data leave no distribution in "
                              f"the confidence region of {int(empty.sum())} pairs (the "
                              f"assumption is refuted at this confidence); they fail "
                              f"closed", UserWarning, stacklevel=outside_stacklevel())
                lower = np.where(empty[row_of], 0.0, lower)
                upper = np.where(empty[row_of], 1.0, upper)
                unseen = np.where(empty, 1.0, unseen)
                trusted &= ~empty
        return cls(matrix.indptr.copy(), matrix.indices.copy(), lower, upper, unseen,
                   visits, trusted, n_columns - 2)

    @property
    def n_rows(self) -> int:
        """Rows (pairs)."""
        return len(self.visits)

    def contains(self, probabilities: sp.spmatrix, tol: float = 0.0) -> np.ndarray:
        """Whether each row of ``probabilities`` (shape (n_rows, n_columns)) lies in the
        region, within ``tol``; unvisited rows contain every distribution. Shape
        (n_rows,), bool."""
        probs = sp.csr_matrix(probabilities, dtype=np.float64)
        row_of = np.repeat(np.arange(self.n_rows), np.diff(self.indptr))
        on_observed = np.asarray(probs[row_of, self.indices]).ravel()
        boxed = (on_observed >= self.lower - tol) & (on_observed <= self.upper + tol)
        ok = np.bincount(row_of, ~boxed, minlength=self.n_rows) == 0
        observed_mass = np.bincount(row_of, on_observed, minlength=self.n_rows)
        total = np.asarray(probs.sum(axis=1)).ravel()
        ok &= total - observed_mass <= self.unseen + tol
        return ok | (self.visits == 0)

    def __post_init__(self) -> None:
        # The entries of the robust step, built once: the observed outcomes, then one
        # "unseen" entry (value 1) per row; row r's entries start at indptr[r] + r.
        n_rows, counts = self.n_rows, np.diff(self.indptr)
        rows = np.repeat(np.arange(n_rows), counts + 1)
        position = np.arange(len(rows)) - (self.indptr[:-1] + np.arange(n_rows))[rows]
        observed = position < counts[rows]
        take = np.flatnonzero(observed)
        columns = np.full(len(rows), self.fail)
        columns[take] = self.indices
        low = np.zeros(len(rows))
        low[take] = self.lower
        cap = np.zeros(len(rows))
        cap[take] = self.upper - self.lower
        cap[~observed] = self.unseen
        remaining = np.maximum(1.0 - np.bincount(rows, low, minlength=n_rows), 0.0)
        # The entries at each position within their row (sorting keeps every row in its
        # place): the robust step sums capacities position by position, within rows.
        later = [np.flatnonzero(position == j) for j in range(1, int(counts.max()) + 1)]
        object.__setattr__(self, "_entries", (rows, columns, ~observed, low, cap, remaining,
                                              later))

    def worst_case(self, values: np.ndarray) -> np.ndarray:
        """``max`` over the region of ``sum_o P(o) values[o]`` per row, with the unseen
        mass at value 1; 1 for an unvisited row.

        Parameters
        ----------
        values : ndarray of float64, shape (n_columns,), in [0, 1]

        Returns
        -------
        ndarray of float64, shape (n_rows,), in [0, 1]
        """
        rows, columns, unseen, low, cap, remaining, later = self._entries  # type: ignore[attr-defined]
        n_rows = self.n_rows
        vals = values[columns]
        vals[unseen] = 1.0
        base = np.bincount(rows, low * vals, minlength=n_rows)
        order = np.lexsort((-vals, rows))  # by row, then the highest value first
        vals, cap_sorted = vals[order], cap[order]
        before = np.zeros(len(rows))  # capacity of the row's higher-valued entries
        for at in later:
            before[at] = before[at - 1] + cap_sorted[at - 1]
        alloc = np.clip(remaining[rows] - before, 0.0, cap_sorted)
        spill = np.maximum(remaining - np.bincount(rows, alloc, minlength=n_rows), 0.0)
        q = base + np.bincount(rows, alloc * vals, minlength=n_rows) + spill
        return np.where(self.visits > 0, np.clip(q, 0.0, 1.0), 1.0)
