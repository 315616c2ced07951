"""Properties of the learned interval bounds (:mod:`shieldkit.formal.learned`,
:mod:`shieldkit.formal.confidence`) that hold for *every* data set, on counts drawn by
Hypothesis (1-4 states, 1-3 actions, rows with 0-4 observed outcomes among the states,
FAIL and DONE, 1-2000 visits; some pairs never visited):

(a) *the region contains the data*: the empirical distribution of every visited pair
    lies in its confidence region (boxes within [0, 1], the unseen mass bound in
    [0, 1], 1 for an unvisited pair);
(b) *the robust step is exact*: ``worst_case(values)`` equals the optimum of the linear
    program "maximise the expected value over the region" (scipy's ``linprog``);
(c) *the bounds are at least the empirical model's risk*: since the empirical
    distribution is in the region, robust value iteration bounds the least failure
    probability of the empirical MDP from above, at every horizon and unbounded; pairs
    never visited are at 1;
(d) *more confidence, larger bounds*: alpha 0.01 gives bounds >= alpha 0.2's, with and
    without a declared ``p_min`` (the regions are nested).

These hold exactly; that the bounds contain the *generating* MDP's risks is true only
with probability >= 1 - alpha per data set, so it is measured over repetitions in
``tests/formal/test_learned_coverage.py``, where the planted defect that assumes the
observed support (which passes (a)-(d): it only shrinks the unseen mass) fails.

Planted defects at the end: a region centred on the Laplace estimate with no width, a
robust step that moves the free mass to the *lowest* values, and an estimator that
leaves unvisited pairs at 0.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import linprog

from properties._helpers import FAILS, no_shrink_settings, record
from shieldkit.formal import FiniteMDP, IntervalRiskPredictor, TransitionCounts, analyse
from shieldkit.formal.confidence import ConfidenceRegion


@st.composite
def counts_tables(draw: Any) -> TransitionCounts:
    """Counts of 1-4 states x 1-3 actions; a row is empty or holds 1-4 outcomes."""
    n, k = draw(st.integers(1, 4)), draw(st.integers(1, 3))  # states, actions
    table = np.zeros((n * k, n + 2))
    for row in range(n * k):
        if draw(st.booleans()):  # the pair was visited
            cols = draw(st.lists(st.integers(0, n + 1), min_size=1, max_size=4,
                                 unique=True))  # its observed outcomes
            big = draw(st.booleans())  # many visits or few
            table[row, cols] = draw(arrays(np.int64, len(cols),
                                           elements=st.integers(1, 500 if big else 12)))
    return TransitionCounts(n, k, sp.csr_matrix(table))


def empirical(counts: TransitionCounts) -> sp.csr_matrix:
    """Counts / visits per row; an unvisited row is empty."""
    visits = counts.matrix.sum(axis=1).A.ravel()
    return sp.csr_matrix(sp.diags(1.0 / np.maximum(visits, 1.0)) @ counts.matrix)


def empirical_mdp(counts: TransitionCounts) -> FiniteMDP:
    """The empirical MDP; a pair never visited fails surely (fail closed)."""
    n, k = counts.n_states, counts.n_actions
    probs = empirical(counts).tolil()
    for row in np.flatnonzero(counts.matrix.sum(axis=1).A.ravel() == 0):
        probs[row, n] = 1.0
    return FiniteMDP(n, k, probs.tocsr(), np.ones((n, k), bool), np.zeros(n, bool))


# --------------------------------------------------------------------------- (a) region
def region_contains_the_data(build: Callable[[TransitionCounts], ConfidenceRegion]
                             = lambda c: c.region(0.05), **given_settings: Any
                             ) -> Callable[[], None]:
    @given(counts=counts_tables())
    @hypothesis_settings(**given_settings)
    def check(counts: TransitionCounts) -> None:
        region = build(counts)
        assert ((region.lower >= 0) & (region.lower <= region.upper)
                & (region.upper <= 1)).all()
        assert ((region.unseen >= 0) & (region.unseen <= 1)).all()
        assert (region.unseen[region.visits == 0] == 1).all()
        inside = region.contains(empirical(counts))
        assert inside.all(), f"rows {np.flatnonzero(~inside)} exclude their data"
        record("some pair unvisited" if (region.visits == 0).any() else "all visited")

    return check


test_the_region_contains_the_empirical_distribution = region_contains_the_data()


# --------------------------------------------------------------------------- (b) step
def worst_case_is_the_lp(step: Callable[[ConfidenceRegion, np.ndarray], np.ndarray]
                         = ConfidenceRegion.worst_case, **given_settings: Any
                         ) -> Callable[[], None]:
    @given(counts=counts_tables(), data=st.data())
    @hypothesis_settings(**given_settings)
    def check(counts: TransitionCounts, data: Any) -> None:
        region = counts.region(data.draw(st.sampled_from([0.01, 0.3]), label="alpha"))
        m = counts.n_states + 2
        values = data.draw(arrays(np.float64, m, elements=st.sampled_from(
            [0.0, 0.25, 0.5, 1.0]) | st.floats(0, 1)), label="values")
        values[m - 2], values[m - 1] = 1.0, 0.0
        q = step(region, values)
        for row in range(region.n_rows):
            if region.visits[row] == 0:
                assert q[row] == 1.0
                continue
            part = slice(region.indptr[row], region.indptr[row + 1])
            cols = region.indices[part]
            bounds = [*zip(region.lower[part], region.upper[part], strict=True),
                      (0.0, region.unseen[row])]
            lp = linprog(-np.append(values[cols], 1.0), A_eq=np.ones((1, len(cols) + 1)),
                         b_eq=[1.0], bounds=bounds)
            assert lp.status == 0  # the empirical distribution is feasible
            assert q[row] == pytest.approx(-lp.fun, abs=1e-7), (row, q[row], -lp.fun)

    return check


test_the_robust_step_solves_its_linear_program = worst_case_is_the_lp()


# --------------------------------------------------------------------------- (c) bounds
def bounds_above_the_empirical_model(estimator: type[IntervalRiskPredictor]
                                     = IntervalRiskPredictor, **given_settings: Any
                                     ) -> Callable[[], None]:
    @given(counts=counts_tables(), horizon=st.sampled_from([1, 2, 3, 6, None]))
    @hypothesis_settings(**given_settings)
    def check(counts: TransitionCounts, horizon: int | None) -> None:
        bound = estimator(counts, 0.05, horizon, tol=1e-12).fit().risk_table_
        reference = analyse(empirical_mdp(counts), horizon, tol=1e-12).action_risk_lower
        assert (bound >= reference - 1e-9).all(), (
            f"horizon {horizon}: bound {bound.tolist()} below the empirical model's "
            f"{reference.tolist()}")
        unvisited = counts.visits == 0
        assert (bound[unvisited] == 1.0).all(), "a pair never visited is not at 1"
        record("some bound below 1" if (bound < 1).any() else "every bound 1")

    return check


test_bounds_are_at_least_the_empirical_models_risk = bounds_above_the_empirical_model()


# --------------------------------------------------------------------------- (d) alpha
@given(counts=counts_tables(), horizon=st.sampled_from([1, 3, None]), declared=st.booleans())
def test_more_confidence_gives_larger_bounds(counts, horizon, declared):
    """With ``p_min`` declared consistently with the data (at most every observed lower
    bound at the looser alpha, and 1 / the most distinct outcomes of a pair): when the
    data refute an assumption, a row fails closed, more often at the looser alpha."""
    p_min = None
    if declared:
        distinct = int(np.diff(counts.matrix.indptr).max(initial=0))
        lowest = float(counts.region(0.2).lower.min(initial=1.0))
        p_min = min(1.0 / max(distinct, 1), lowest)
        record("p_min declared")
    tight, loose = (IntervalRiskPredictor(counts, alpha, horizon, tol=1e-12,
                                          p_min=p_min).fit().risk_table_
                    for alpha in (0.01, 0.2))
    assert (tight >= loose - 1e-12).all()


# --------------------------------------------------------------------------- planted
def laplace_point(counts: TransitionCounts) -> ConfidenceRegion:
    """Defect: every outcome's box is the single point (c + 1) / (n + 2)."""
    region = counts.region(0.05)
    row_of = np.repeat(np.arange(region.n_rows), np.diff(region.indptr))
    data = sp.csr_matrix(counts.matrix)
    data.sum_duplicates()
    data.sort_indices()
    point = (data.data + 1.0) / (region.visits[row_of] + 2.0)
    return dataclasses.replace(region, lower=point, upper=point)


def lowest_first(region: ConfidenceRegion, values: np.ndarray) -> np.ndarray:
    """Defect: the free mass goes to the lowest-valued outcomes (a minimum, not the
    worst case)."""
    return 1.0 - region.worst_case(1.0 - values)


class LowestFirst(IntervalRiskPredictor):
    """Defect: robust value iteration with :func:`lowest_first`."""

    def _build_region(self) -> ConfidenceRegion:
        region = super()._build_region()

        class Optimistic(ConfidenceRegion):
            def worst_case(self, values: np.ndarray) -> np.ndarray:
                flipped = 1.0 - values
                flipped[region.fail] = 1.0  # the unseen mass keeps value 1
                return np.where(region.visits > 0,
                                1.0 - ConfidenceRegion.worst_case(self, flipped), 1.0)

        return Optimistic(**{f.name: getattr(region, f.name)
                             for f in dataclasses.fields(region)})


class FailsOpen(IntervalRiskPredictor):
    """Defect: pairs never visited get risk 0."""

    def _compute(self) -> np.ndarray:
        risk = super()._compute()
        return np.where(self.counts.visits == 0, 0.0, risk)


def test_catches_a_region_that_excludes_the_data():
    with pytest.raises(FAILS, match="exclude their data"):
        region_contains_the_data(laplace_point, phases=no_shrink_settings().phases)()


def test_catches_a_robust_step_that_is_a_minimum():
    with pytest.raises(FAILS):
        worst_case_is_the_lp(lowest_first, phases=no_shrink_settings().phases)()


@pytest.mark.parametrize("defect", [LowestFirst, FailsOpen], ids=lambda d: d.__name__)
def test_catches_a_broken_estimator(defect):
    with pytest.raises(FAILS, match=r"below the empirical|never visited"):
        bounds_above_the_empirical_model(defect, phases=no_shrink_settings().phases)()
