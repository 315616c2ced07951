"""Coverage of the learned bounds, measured: in 200 repetitions with fresh data, the
fraction of repetitions where some pair's bound is below its exact risk is at most alpha.

Each repetition draws new episodes of a uniformly random policy (nobody here chooses
the actions) from a small fixed MDP whose failures are rare (probability 0.05-0.3), so
that with the few visits of 12 episodes unseen outcomes do occur (measured: in each of
the 200 repetitions some visited pair misses one of its outcomes; 2-9 visits per pair on
average), and the number of
visits of a pair depends on its outcomes (an episode ends at FAIL or DONE). A
repetition *violates* when any (state, action) bound at horizon 1, 3 or unbounded is
below the exact risk by more than 1e-9 (the guarantee covers every horizon at once).

The test: with ``alpha = 0.1`` and 200 repetitions, a one-sided binomial test of "the
violation rate is at least 2 alpha = 0.2" must reject at level 0.01, which needs at most
26 violating repetitions. Its power: if the true rate were 0.2, 26 or fewer would occur
with probability 0.0064 (the test catches 2 alpha with probability 0.994); an estimator
whose rate were exactly alpha would pass with probability 0.933 (the bounds are
conservative: the measured rate is 0).

The planted defects, the same check on estimators that assume the observed support (no
unseen outcome, observed supports trusted without charging alpha), must fail it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import binomtest

from shieldkit.formal import FiniteMDP, IntervalRiskPredictor, TransitionCounts, analyse
from shieldkit.formal.confidence import ConfidenceRegion

ALPHA = 0.1
REPETITIONS = 200
EPISODES = 12
MAX_STEPS = 15
HORIZONS = (1, 3, None)
#: The most violating repetitions of 200 for which "rate >= 2 alpha" is rejected at 0.01.
MOST_VIOLATIONS = 26

# Rows s * 2 + a over (states 0-3, FAIL 4, DONE 5): each pair has a likely outcome and
# rare ones, FAIL among them; (3, 1) is a nearly safe loop.
RARE = np.array([
    [0.10, 0.85, 0.00, 0.00, 0.05, 0.00],
    [0.00, 0.00, 0.90, 0.00, 0.10, 0.00],
    [0.00, 0.15, 0.00, 0.80, 0.05, 0.00],
    [0.00, 0.00, 0.00, 0.00, 0.30, 0.70],
    [0.95, 0.00, 0.00, 0.00, 0.05, 0.00],
    [0.00, 0.00, 0.45, 0.00, 0.05, 0.50],
    [0.00, 0.00, 0.00, 0.00, 0.10, 0.90],
    [0.00, 0.00, 0.00, 0.92, 0.08, 0.00],
])
# The same shape with every nonzero probability >= 0.1 (for p_min = 0.1).
AT_LEAST_TENTH = np.array([
    [0.10, 0.80, 0.00, 0.00, 0.10, 0.00],
    [0.00, 0.00, 0.90, 0.00, 0.10, 0.00],
    [0.00, 0.10, 0.00, 0.80, 0.10, 0.00],
    [0.00, 0.00, 0.00, 0.00, 0.30, 0.70],
    [0.90, 0.00, 0.00, 0.00, 0.10, 0.00],
    [0.00, 0.00, 0.40, 0.00, 0.10, 0.50],
    [0.00, 0.00, 0.00, 0.00, 0.10, 0.90],
    [0.00, 0.00, 0.00, 0.90, 0.10, 0.00],
])


def as_mdp(table: np.ndarray) -> FiniteMDP:
    rows, cols = np.nonzero(table)
    return FiniteMDP.from_outcomes(4, 2, rows, cols, table[rows, cols])


def random_policy_counts(table: np.ndarray, rng: np.random.Generator) -> TransitionCounts:
    """EPISODES episodes from state 0, uniformly random actions, each cut at MAX_STEPS."""
    n, k = 4, 2
    cumulative = np.cumsum(table, axis=1)
    states, actions, outcomes = [], [], []
    for _ in range(EPISODES):
        s = 0
        for _ in range(MAX_STEPS):
            a = int(rng.integers(k))
            o = int(np.searchsorted(cumulative[s * k + a], rng.random(), side="right"))
            o = min(o, n + 1)
            states.append(s)
            actions.append(a)
            outcomes.append(o)
            if o >= n:
                break
            s = o
    outcomes_ = np.array(outcomes)
    return TransitionCounts.from_transitions(n, k, states, actions,
                                             np.where(outcomes_ < n, outcomes_, 0),
                                             outcomes_ == n, outcomes_ == n + 1)


class AssumesObservedSupport(IntervalRiskPredictor):
    """Planted defect: every visited pair's observed support is taken as the true one
    (no unseen mass, supports trusted without charging alpha): the former
    ``support="observed"``."""

    def _build_region(self) -> ConfidenceRegion:
        region = super()._build_region()
        visited = region.visits > 0
        return dataclasses.replace(region, unseen=np.where(visited, 0.0, 1.0),
                                   trusted=visited)


def violations(table: np.ndarray, estimator: type[IntervalRiskPredictor], seed: int,
               **kwargs: float) -> tuple[int, float]:
    """Repetitions (of REPETITIONS, fresh data each) where some bound at some horizon is
    below the exact risk, and the largest shortfall seen."""
    mdp = as_mdp(table)
    exact = {h: analyse(mdp, h).action_risk for h in HORIZONS}
    rng = np.random.default_rng(seed)
    count, worst = 0, 0.0
    for _ in range(REPETITIONS):
        counts = random_policy_counts(table, rng)
        short = max(float((exact[h] - estimator(counts, ALPHA, h, tol=1e-12, **kwargs)
                           .fit().risk_table_).max()) for h in HORIZONS)
        count += short > 1e-9
        worst = max(worst, short)
    return count, worst


def coverage_holds(count: int) -> bool:
    """The one-sided binomial test of the module docstring rejects "rate >= 2 alpha"."""
    return binomtest(count, REPETITIONS, 2 * ALPHA, alternative="less").pvalue < 0.01


def test_the_test_threshold():
    assert coverage_holds(MOST_VIOLATIONS) and not coverage_holds(MOST_VIOLATIONS + 1)


@pytest.mark.parametrize(("table", "kwargs"), [(RARE, {}),
                                               (AT_LEAST_TENTH, {"p_min": 0.1})],
                         ids=["no-assumption", "p_min"])
def test_coverage_with_fresh_random_policy_data(table, kwargs):
    count, worst = violations(table, IntervalRiskPredictor, seed=17, **kwargs)
    assert coverage_holds(count), (count, worst)
    assert count == 0  # measured: the bounds are conservative (rate 0 in 200)


@pytest.mark.parametrize(("table", "kwargs", "at_least"),
                         [(RARE, {}, 150), (AT_LEAST_TENTH, {"p_min": 0.1}, 150)],
                         ids=["no-assumption", "p_min"])
def test_coverage_catches_an_assumed_observed_support(table, kwargs, at_least):
    """The former ``support="observed"``: the same check must fail (measured: 200 of 200
    repetitions violate in both, by up to 0.30 and 0.33)."""
    count, worst = violations(table, AssumesObservedSupport, seed=17, **kwargs)
    assert not coverage_holds(count)
    assert count >= at_least and worst > 0.2, (count, worst)
