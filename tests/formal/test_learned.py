"""Interval models learned from counts: the counts, the confidence region and its
bounds, and upper bounds that hold against the MDP that generated the data.

The coverage in repeated experiments is measured in
:mod:`tests.formal.test_learned_coverage`; exact properties in
``properties/test_learned_bounds.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.stats import binomtest

from shieldkit import Shield
from shieldkit.errors import InvalidInputError
from shieldkit.formal import FiniteMDP, IntervalRiskPredictor, TransitionCounts, analyse
from shieldkit.formal.confidence import (
    DISCOVERY_LAMBDA,
    good_turing_bound,
    mixture_interval,
    support_visits,
    unseen_mass_bound,
)
from tests._support.mdps import brute_force_risk, dense, random_mdp


def sample(mdp: FiniteMDP, rng: np.random.Generator, *, low: int = 1, high: int = 300,
           cover: bool = False) -> TransitionCounts:
    """Transitions drawn from ``mdp``: 1-300 per (s, a) with outcomes (unsafe states are
    never entered, so never sampled); ``cover``: each possible outcome at least once."""
    table, n = dense(mdp), mdp.n_states
    states, actions, outcomes = [], [], []
    for s in np.flatnonzero(~mdp.unsafe_states):
        for a in range(mdp.n_actions):
            probs = table[s, a]
            if not probs.sum():
                continue
            drawn = rng.choice(n + 2, size=int(rng.integers(low, high + 1)), p=probs)
            if cover:
                drawn = np.concatenate([drawn, np.flatnonzero(probs)])
            states += [s] * len(drawn)
            actions += [a] * len(drawn)
            outcomes += drawn.tolist()
    outcomes = np.array(outcomes, dtype=np.int64)
    return TransitionCounts.from_transitions(n, mdp.n_actions, states, actions,
                                             np.where(outcomes < n, outcomes, 0),
                                             outcomes == n, outcomes == n + 1)


def exact_counts(mdp: FiniteMDP, per_pair: float = 4e6) -> TransitionCounts:
    """Counts in exact proportion to the true probabilities."""
    table = mdp.transitions.toarray()
    return TransitionCounts(mdp.n_states, mdp.n_actions,
                            sp.csr_matrix(np.round(table * per_pair)))


# --------------------------------------------------------------------------- counts
def test_counts_from_transitions():
    counts = TransitionCounts.from_transitions(
        3, 2, states=[0, 0, 0, 1, 1, 2], actions=[0, 0, 1, 1, 1, 0],
        next_states=[1, 1, 2, 0, 0, 2], unsafe=[False, False, True, False, True, True],
        terminated=[False, False, False, True, True, False])
    assert counts.matrix.shape == (6, 5)
    np.testing.assert_array_equal(counts.visits, [[2, 1], [0, 2], [1, 0]])
    m = counts.matrix.toarray()
    assert m[0].tolist() == [0, 2, 0, 0, 0]  # (0, 0) -> 1, twice
    assert m[1].tolist() == [0, 0, 0, 1, 0]  # unsafe: FAIL
    assert m[3].tolist() == [0, 0, 0, 1, 1]  # a safe end (DONE) and an unsafe end (FAIL)
    assert m[4].tolist() == [0, 0, 0, 1, 0]
    no_ends = TransitionCounts.from_transitions(2, 1, [0, 1], [0, 0], [1, 1], [False, False])
    assert no_ends.matrix.toarray().tolist() == [[0, 2 - 1, 0, 0], [0, 1, 0, 0]]


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"states": [0, 1]}, "same length"),
    ({"states": [3]}, r"states must be in \[0, 3\)"),
    ({"actions": [-1]}, r"actions must be in \[0, 2\)"),
    ({"next_states": [5]}, r"next_states must be in \[0, 3\)"),
])
def test_counts_validation(kwargs, message):
    args = {"states": [0], "actions": [0], "next_states": [0], "unsafe": [False]} | kwargs
    with pytest.raises(InvalidInputError, match=message):
        TransitionCounts.from_transitions(3, 2, **args)
    with pytest.raises(InvalidInputError, match=r"counts have shape \(2, 2\)"):
        TransitionCounts(3, 2, sp.csr_matrix((2, 2)))
    with pytest.raises(InvalidInputError, match=r"n_states == 0"):
        TransitionCounts(0, 2, sp.csr_matrix((0, 2)))
    with pytest.raises(InvalidInputError, match="counts must be >= 0"):
        TransitionCounts(1, 1, sp.csr_matrix(np.array([[-1.0, 0, 0]])))


def test_deprecated_radius_keeps_its_formula():
    counts = TransitionCounts.from_transitions(
        3, 2, [0] * 10 + [1] * 4, [0] * 10 + [1] * 4, [1] * 7 + [2] * 3 + [0] * 4,
        [False] * 10 + [True] * 2 + [False] * 2)
    alpha, pairs = 0.05, 2
    for support, outcomes in (("all", [5, 5]), ("observed", [2, 2])):
        with pytest.warns(DeprecationWarning, match="TransitionCounts.radius"):
            radius = counts.radius(alpha, support).reshape(3, 2)
        for (s, a), visits, m in zip([(0, 0), (1, 1)], [10, 4], outcomes, strict=True):
            expected = math.sqrt(2.0 / visits * (m * math.log(2) + math.log(pairs / alpha)))
            assert radius[s, a] == pytest.approx(expected, rel=1e-12)
        assert np.isinf(radius[[0, 1, 2, 2], [1, 0, 0, 1]]).all()  # never visited
    with pytest.warns(DeprecationWarning), pytest.raises(InvalidInputError,
                                                         match="support == 'some'"):
        counts.radius(0.05, "some")


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize(("kwargs", "message"), [
    ({"alpha": 0.0}, r"alpha == 0\.0, must be in \(0, 1\)"),
    ({"alpha": 1.0}, r"alpha == 1\.0, must be in \(0, 1\)"),
    ({"alpha": 1.5}, r"alpha == 1\.5, must be in \[0, 1\]"),
    ({"alpha": "x"}, r"alpha == 'x'"),
    ({"p_min": 0.0}, r"p_min == 0\.0, must be in \(0, 1\]"),
    ({"p_min": 2}, r"p_min == 2\.0, must be in \[0, 1\]"),
    ({"support": "some"}, r"support == 'some', must be None"),
    ({"support": "observed"}, r"support == 'observed' is removed: .* declare p_min="),
    ({"horizon": 0}, r"horizon == 0, must be >= 1"),
    ({"max_iterations": 0}, r"max_iterations == 0, must be >= 1"),
])
def test_predictor_validation(kwargs, message):
    counts = TransitionCounts.from_transitions(2, 1, [0], [0], [1], [False])
    with pytest.raises(InvalidInputError, match=message):
        IntervalRiskPredictor(counts, **kwargs).fit()


def test_support_all_is_deprecated_and_means_the_default():
    counts = TransitionCounts.from_transitions(2, 1, [0] * 30, [0] * 30, [1] * 30,
                                               [False] * 15 + [True] * 15)
    with pytest.warns(DeprecationWarning, match=r"support='all'.* is deprecated"):
        old = IntervalRiskPredictor(counts, 0.05, 3, "all").fit().risk_table_
    np.testing.assert_array_equal(old, IntervalRiskPredictor(counts, 0.05, 3).fit()
                                  .risk_table_)


def test_p_min_refuted_by_the_data():
    counts = TransitionCounts.from_transitions(4, 1, [0] * 4, [0] * 4, [0, 1, 2, 3],
                                               [False] * 4)
    with pytest.raises(InvalidInputError, match=r"p_min == 0\.3.* refuted .* 4 distinct "
                                                r"outcomes, more than floor\(1 / p_min\)"):
        IntervalRiskPredictor(counts, p_min=0.3).fit()
    rare = TransitionCounts.from_transitions(2, 1, [0] * 1000, [0] * 1000,
                                             [1] * 999 + [0], [False] * 1000)
    with pytest.warns(UserWarning) as caught:
        risk = IntervalRiskPredictor(rare, p_min=0.2).fit().risk_table_
    messages = " | ".join(str(w.message) for w in caught)
    assert "upper confidence bound below it" in messages
    assert "leave no distribution" in messages and risk[0, 0] == 1.0  # fails closed


# --------------------------------------------------------------------------- the bounds
def test_mixture_interval():
    lower, upper = mixture_interval(np.array([0, 3, 10, 500]), np.array([10, 10, 10, 1000]),
                                    0.01)
    assert lower[0] == 0.0 and upper[2] == 1.0
    assert (lower <= np.array([0, 0.3, 1, 0.5])).all()
    assert (upper >= np.array([0, 0.3, 1, 0.5])).all()
    # the boundary: c ln p + (n - c) ln(1 - p) = ln B(c + 1, n - c + 1) + ln delta
    from scipy.special import betaln

    for p in (lower[3], upper[3]):
        assert 500 * math.log(p) + 500 * math.log1p(-p) == pytest.approx(
            betaln(501, 501) + math.log(0.01), abs=1e-9)
    wide_lower, wide_upper = mixture_interval(np.array([500]), np.array([1000]), 1e-6)
    assert wide_lower[0] < lower[3] and wide_upper[0] > upper[3]  # nested in delta
    with pytest.raises(InvalidInputError, match="0 <= successes <= trials"):
        mixture_interval(np.array([3]), np.array([2]), 0.1)


def test_mixture_interval_is_time_uniform():
    """The interval misses at *some* n of 1..300 in at most delta of 2000 sequences
    (binomial test at 1 % of "rate >= 2 delta"), so it stays valid when the number of
    visits depends on the outcomes. A fixed-n interval (Clopper-Pearson at the same
    delta) fails the same check: it is exact at each n, not at all n at once."""
    from scipy.stats import beta

    rng = np.random.default_rng(3)
    delta, p, length, runs = 0.1, 0.3, 300, 2000
    draws = rng.random((runs, length)) < p
    successes = np.cumsum(draws, axis=1)
    trials = np.broadcast_to(np.arange(1, length + 1), successes.shape)
    keys, where = np.unique(successes * (length + 1) + trials, return_inverse=True)
    c, n = keys // (length + 1), keys % (length + 1)

    def ever_missed(lower: np.ndarray, upper: np.ndarray) -> int:
        return int(((lower > p) | (upper < p))[where].reshape(runs, length).any(axis=1)
                   .sum())

    def rejected(missed: int) -> bool:
        return binomtest(missed, runs, 2 * delta, alternative="less").pvalue < 0.01

    missed = ever_missed(*mixture_interval(c, n, delta))
    assert rejected(missed) and missed > 0  # measured: 103 of 2000; not vacuous
    with np.errstate(invalid="ignore"):
        fixed = ever_missed(np.where(c > 0, beta.ppf(delta / 2, c, n - c + 1), 0.0),
                            np.where(c < n, beta.ppf(1 - delta / 2, c + 1, n - c), 1.0))
    assert not rejected(fixed)  # measured: 998 of 2000


def test_unseen_mass_bound_formula_and_time_uniformity():
    lam = DISCOVERY_LAMBDA
    bound = unseen_mass_bound(np.array([3, 3, 0]), np.array([100, 10, 0]), 0.05)
    assert bound[0] == pytest.approx((lam * 3 + math.log(20)) / ((1 - math.exp(-lam)) * 100))
    assert bound[1] == 1.0 and bound[2] == 1.0  # capped; no visit: anything is possible
    # 40 outcomes of probability 0.02 and one of 0.2: in 2000 runs of 400 draws, the
    # unseen mass ever exceeds its bound in at most delta of them
    rng = np.random.default_rng(5)
    probs = np.array([0.2] + [0.02] * 40)
    delta, runs, length = 0.1, 2000, 400
    draws = rng.choice(len(probs), size=(runs, length), p=probs)
    seen = np.zeros((runs, len(probs)), dtype=bool)
    missed = np.zeros(runs, dtype=bool)
    for i in range(length):
        seen[np.arange(runs), draws[:, i]] = True
        unseen = (probs * ~seen).sum(axis=1)
        missed |= unseen > unseen_mass_bound(seen.sum(axis=1), np.full(runs, i + 1), delta)
    assert binomtest(int(missed.sum()), runs, 2 * delta, alternative="less").pvalue < 0.01
    # McAllester and Schapire's bound is of order 1 / sqrt(n): looser with every outcome
    # seen (N_1 = 0) and many visits
    assert good_turing_bound(np.array([0]), np.array([3000]), 0.05)[0] > 10 * \
        unseen_mass_bound(np.array([3]), np.array([3000]), 0.05)[0]


def test_support_visits():
    for p_min, delta in ((1 / 3, 1e-5), (0.05, 1e-3), (0.5, 0.2)):
        n0, outcomes = support_visits(p_min, delta), math.floor(1 / p_min + 1e-9)
        assert outcomes * (1 - p_min) ** n0 <= delta < outcomes * (1 - p_min) ** (n0 - 1)
    assert support_visits(1.0, 0.1) == 1


# --------------------------------------------------------------------------- bounds
@pytest.mark.parametrize("p_min", [None, 1 / 3])
@pytest.mark.parametrize("horizon", [None, 1, 3])
def test_unseen_pairs_fail_closed(p_min, horizon):
    counts = TransitionCounts.from_transitions(3, 2, [0] * 20, [1] * 20, [0] * 20, [False] * 20,
                                               [True] * 20)
    risk = IntervalRiskPredictor(counts, 0.05, horizon, p_min=p_min).fit().risk_table_
    assert risk[0, 0] == 1.0 and (risk[1:] == 1.0).all()
    assert risk[0, 1] < 1.0  # 20 safe ends


def test_no_data_at_all_fails_closed():
    counts = TransitionCounts.from_transitions(3, 2, [], [], [], [])
    for p_min in (None, 0.5):
        for horizon in (None, 4):
            risk = IntervalRiskPredictor(counts, 0.05, horizon, p_min=p_min).fit().risk_table_
            assert (risk == 1.0).all()


@pytest.mark.parametrize("horizon", [None, 1, 2, 5])
@pytest.mark.parametrize("p_min", [None, 0.01])
def test_bounds_cover_the_generating_mdp(p_min, horizon):
    """On data drawn from random MDPs (every nonzero probability >= 0.016, so p_min 0.01
    holds), every bound is >= the true least failure probability."""
    rng = np.random.default_rng([int(p_min is None), horizon or 0])
    margins = []
    for _ in range(40):
        mdp = random_mdp(rng)
        counts = sample(mdp, rng, low=1, high=300)
        if not counts.matrix.nnz:
            continue  # every state unsafe, nothing to sample (see the no-data test)
        truth = brute_force_risk(mdp, horizon)
        predictor = IntervalRiskPredictor(counts, 0.05, horizon, tol=1e-12,
                                          available=mdp.available, p_min=p_min).fit()
        bound = predictor.risk_table_
        assert bound.shape == truth.shape and ((bound >= 0) & (bound <= 1)).all()
        assert (bound >= truth - 1e-12).all(), (mdp, bound, truth)
        np.testing.assert_array_equal(
            predictor.state_risk_, np.where(mdp.available, bound, np.inf).min(axis=1))
        margins.append(float((bound - truth).mean()))
    assert len(margins) > 30 and np.mean(margins) > 0.0  # not trivially equal


@pytest.mark.parametrize("horizon", [1, 5])
def test_finite_horizon_bounds_approach_the_truth_with_much_data(horizon):
    """4 million transitions per pair: within a few thousandths per step of the truth,
    with and without an assumption."""
    rng = np.random.default_rng(horizon)
    for _ in range(10):
        mdp = random_mdp(rng, unsafe=False, unavailable=False)
        counts = exact_counts(mdp)
        truth = brute_force_risk(mdp, horizon)
        for p_min in (None, 0.01):
            bound = IntervalRiskPredictor(counts, 0.05, horizon, p_min=p_min).fit().risk_table_
            assert (bound >= truth - 1e-6).all()  # rounding of the counts
            assert (bound <= truth + 0.005 * horizon).all(), (p_min, bound - truth)


def test_unbounded_bounds_with_p_min_approach_the_truth_on_frozen_lake():
    import gymnasium as gym

    from shieldkit.envs.transition_table import frozen_lake_holes

    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    counts = exact_counts(mdp, 3e6)
    truth = analyse(mdp).action_risk
    bound = IntervalRiskPredictor(counts, 0.05, None, p_min=1 / 3).fit().risk_table_
    assert (bound >= truth - 1e-6).all() and (bound <= truth + 0.01).all()
    assert (bound[0] < 1e-6).all()  # the start is winning
    # without an assumption, "never fails" cannot be certified, but the goal is reached
    # inside the winning region in finite expected time, each step adding its unseen
    # mass (about 1e-5 here)
    plain = IntervalRiskPredictor(counts, 0.05, None).fit()
    assert (plain.risk_table_ >= truth - 1e-6).all()
    assert 1e-5 < plain.state_risk_[0] < 0.01


def test_three_frozen_lake_outcomes_under_p_min_are_exact():
    """With p_min = 1/3, three observed outcomes leave no room for a fourth and each has
    probability 1/3: the bound is the true risk whatever the counts."""
    counts = TransitionCounts(1, 1, sp.csr_matrix(np.array([[5.0, 2.0, 1.0]])))  # 0, F, D
    assert IntervalRiskPredictor(counts, 0.05, 1, p_min=1 / 3).fit().region_.trusted[0]
    for horizon, truth in ((1, 1 / 3), (2, 1 / 3 + 1 / 9), (None, 0.5)):
        bound = IntervalRiskPredictor(counts, 0.05, horizon, p_min=1 / 3,
                                      tol=1e-13).fit().risk_table_[0, 0]
        assert bound == pytest.approx(truth, abs=1e-9)


def test_safe_self_loop_bounds():
    """1000 observations of a self-loop (the only outcome): every model with that
    support is safe for ever. Declared deterministic (p_min = 1), the bound is 0 at any
    horizon; without an assumption the unseen mass of every step adds up (to 1, ever)."""
    counts = TransitionCounts.from_transitions(1, 1, [0] * 1000, [0] * 1000, [0] * 1000,
                                               [False] * 1000)
    for horizon in (100, None):
        assert IntervalRiskPredictor(counts, 0.05, horizon, p_min=1.0).fit(
            ).risk_table_[0, 0] == 0.0
    unseen = unseen_mass_bound(np.array([1]), np.array([1000]), 0.025)[0]
    step = IntervalRiskPredictor(counts, 0.05, 1).fit().risk_table_[0, 0]
    assert step == pytest.approx(unseen, rel=1e-12)
    hundred = IntervalRiskPredictor(counts, 0.05, 100).fit().risk_table_[0, 0]
    assert hundred == pytest.approx(1 - (1 - unseen) ** 100, rel=1e-9)
    assert IntervalRiskPredictor(counts, 0.05, None).fit().risk_table_[0, 0] == 1.0


def test_bounds_order():
    """Lower confidence (larger alpha) gives smaller bounds, with and without p_min."""
    rng = np.random.default_rng(8)
    for _ in range(20):
        mdp = random_mdp(rng)
        counts = sample(mdp, rng, cover=True)
        for p_min in (None, 0.01):
            risk = {alpha: IntervalRiskPredictor(counts, alpha, None, available=mdp.available,
                                                 p_min=p_min).fit().risk_table_
                    for alpha in (0.01, 0.2)}
            assert (risk[0.01] >= risk[0.2] - 1e-12).all()


def test_deterministic_data_declared_deterministic_is_the_empirical_model():
    """One outcome per pair and p_min = 1: no mass can move, the bound is the empirical
    model's risk; without the assumption every bound is positive."""
    n = 4  # a line: 0 -> 1 -> 2 -> 3 -> FAIL with action 0; action 1 ends safely in 2
    states = [0, 1, 2, 3, 2]
    actions = [0, 0, 0, 0, 1]
    counts = TransitionCounts.from_transitions(n, 2, states * 5, actions * 5,
                                               [1, 2, 3, 0, 0] * 5,
                                               [False, False, False, True, False] * 5,
                                               [False, False, False, False, True] * 5)
    risk = IntervalRiskPredictor(counts, 0.05, None, p_min=1.0).fit().risk_table_
    assert risk[:, 0].tolist() == [0.0, 0.0, 1.0, 1.0]
    assert risk[2, 1] == 0.0
    for horizon in (2, 3):  # 1 -> 2, then the safe end
        assert IntervalRiskPredictor(counts, 0.05, horizon, p_min=1.0).fit(
            ).risk_table_[1, 0] == 0.0
    assert IntervalRiskPredictor(counts, 0.05, 3, p_min=1.0).fit().risk_table_[2, 0] == 1.0
    plain = IntervalRiskPredictor(counts, 0.05, None).fit().risk_table_
    assert (plain[[0, 1, 2], [0, 0, 1]] > 0).all()


def test_learned_predictor_attributes():
    counts = TransitionCounts.from_transitions(2, 2, [0] * 200 + [1] * 200,
                                               [0] * 200 + [1] * 200, [1] * 400,
                                               [False] * 400, [False] * 200 + [True] * 200)
    predictor = IntervalRiskPredictor(counts, 0.05, available=[[True, True], [True, True]])
    assert predictor.fit() is predictor
    assert (predictor.n_observations, predictor.n_actions_) == (2, 2)
    assert predictor.available_.all() and predictor.risk_table_.shape == (2, 2)
    assert predictor.region_.n_rows == 4 and not predictor.region_.trusted.any()
    assert predictor.get_params()["p_min"] is None
    with pytest.raises(InvalidInputError, match=r"available has shape \(1, 2\)"):
        IntervalRiskPredictor(counts, available=[[True, True]]).fit()


def test_a_shield_on_a_learned_model():
    """Regression (found here; fixed in 3945af4): ``_index`` called ``_mdp()``, which an
    interval predictor refuses, so ``predict_proba`` always raised and a Shield on it
    failed closed on every action."""
    counts = TransitionCounts.from_transitions(2, 2, [0] * 200 + [1] * 200,
                                               [0] * 200 + [1] * 200, [1] * 400,
                                               [False] * 400, [False] * 200 + [True] * 200)
    predictor = IntervalRiskPredictor(counts, 0.05, 3).fit()
    risk = predictor.risk_table_
    shield = Shield(predictor, threshold=0.5)
    assert shield.action_mask(0).tolist() == (risk[0] <= 0.5).tolist() == [True, False]
    assert shield.is_precomputed and shield.stats.predictor_failures == 0
    np.testing.assert_array_equal(predictor.predict_proba(np.array([[0.0], [1.0]]), [0, 1]),
                                  risk[[0, 1], [0, 1]])


def test_duplicate_entries_count_as_one_observed_outcome():
    """A count matrix with duplicate stored entries (what scipy 1.13 builds from (data,
    (row, col)) with repeated pairs) has the observed support of its distinct outcomes."""
    indptr, indices = np.array([0, 3, 3]), np.array([0, 0, 1])  # row 0: outcome 0 twice
    matrix = sp.csr_matrix((np.ones(3), indices, indptr), shape=(2, 3))
    assert not matrix.has_canonical_format
    counts = TransitionCounts(1, 2, matrix)
    assert counts.visits.tolist() == [[3.0, 0.0]]
    region = counts.region(0.05)
    assert region.indptr.tolist() == [0, 2, 2] and region.indices.tolist() == [0, 1]
    assert region.unseen[0] == pytest.approx(
        unseen_mass_bound(np.array([2]), np.array([3]), 0.025 / 2)[0])
