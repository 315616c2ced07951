"""Interval models learned from counts: the counts, the confidence radius, and upper
bounds that hold against the MDP that generated the data."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp

from shieldkit import Shield
from shieldkit.errors import InvalidInputError
from shieldkit.formal import FiniteMDP, IntervalRiskPredictor, TransitionCounts
from tests.formal.test_analysis import brute_force_risk, dense, random_mdp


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


def test_radius_formula():
    counts = TransitionCounts.from_transitions(
        3, 2, [0] * 10 + [1] * 4, [0] * 10 + [1] * 4, [1] * 7 + [2] * 3 + [0] * 4,
        [False] * 10 + [True] * 2 + [False] * 2)
    alpha, pairs = 0.05, 2
    for support, outcomes in (("all", [5, 5]), ("observed", [2, 2])):
        radius = counts.radius(alpha, support).reshape(3, 2)
        for (s, a), visits, m in zip([(0, 0), (1, 1)], [10, 4], outcomes, strict=True):
            expected = math.sqrt(2.0 / visits * (m * math.log(2) + math.log(pairs / alpha)))
            assert radius[s, a] == pytest.approx(expected, rel=1e-12)
        assert np.isinf(radius[[0, 1, 2, 2], [1, 0, 0, 1]]).all()  # never visited
    assert (counts.radius(0.01) > counts.radius(0.1))[[0, 3]].all()


@pytest.mark.parametrize(("alpha", "support", "message"), [
    (0.0, "all", r"alpha == 0\.0, must be in \(0, 1\)"),
    (1.0, "all", r"alpha == 1\.0, must be in \(0, 1\)"),
    (1.5, "all", r"alpha == 1\.5, must be in \[0, 1\]"),
    ("x", "all", r"alpha == 'x'"),
    (0.05, "some", r"support == 'some', must be one of"),
])
def test_radius_validation(alpha, support, message):
    counts = TransitionCounts.from_transitions(2, 1, [0], [0], [1], [False])
    with pytest.raises(InvalidInputError, match=message):
        counts.radius(alpha, support)
    with pytest.raises(InvalidInputError, match=message):
        IntervalRiskPredictor(counts, alpha, support=support).fit()


# --------------------------------------------------------------------------- bounds
@pytest.mark.parametrize("support", ["all", "observed"])
@pytest.mark.parametrize("horizon", [None, 1, 3])
def test_unseen_pairs_fail_closed(support, horizon):
    counts = TransitionCounts.from_transitions(3, 2, [0] * 20, [1] * 20, [0] * 20, [False] * 20,
                                               [True] * 20)
    risk = IntervalRiskPredictor(counts, 0.05, horizon, support).fit().risk_table_
    assert risk[0, 0] == 1.0 and (risk[1:] == 1.0).all()
    assert risk[0, 1] < 1.0  # 20 safe ends


def test_no_data_at_all_fails_closed():
    counts = TransitionCounts.from_transitions(3, 2, [], [], [], [])
    for support in ("observed", "all"):  # "observed" gives all ones
        risk = IntervalRiskPredictor(counts, 0.05, None, support).fit().risk_table_
        assert (risk == 1.0).all()


@pytest.mark.parametrize("horizon", [None, 1, 2, 5])
@pytest.mark.parametrize("support", ["all", "observed"])
def test_bounds_cover_the_generating_mdp(support, horizon):
    """On data drawn from a random MDP, every bound is >= the true least failure
    probability (the confidence is 95 %; the L1 radius is loose enough that no draw
    here comes close). ``observed`` assumes every outcome was seen: the data covers
    the support."""
    rng = np.random.default_rng([len(support), horizon or 0])
    margins = []
    for _ in range(40):
        mdp = random_mdp(rng)
        counts = sample(mdp, rng, cover=support == "observed")
        if not counts.matrix.nnz:
            continue  # every state unsafe, nothing to sample (see the no-data test)
        truth = brute_force_risk(mdp, horizon)
        predictor = IntervalRiskPredictor(counts, 0.05, horizon, support, tol=1e-12,
                                          available=mdp.available).fit()
        bound = predictor.risk_table_
        assert bound.shape == truth.shape and ((bound >= 0) & (bound <= 1)).all()
        assert (bound >= truth - 1e-12).all(), (mdp, bound, truth)
        np.testing.assert_array_equal(
            predictor.state_risk_, np.where(mdp.available, bound, np.inf).min(axis=1))
        margins.append(float((bound - truth).mean()))
    assert len(margins) > 30 and np.mean(margins) > 0.0  # not trivially equal


def exact_counts(mdp: FiniteMDP, per_pair: float = 4e6) -> TransitionCounts:
    """Counts in exact proportion to the true probabilities."""
    table = mdp.transitions.toarray()
    return TransitionCounts(mdp.n_states, mdp.n_actions, sp.csr_matrix(np.round(table
                                                                                * per_pair)))


@pytest.mark.parametrize("horizon", [1, 5])
def test_finite_horizon_bounds_approach_the_truth_with_much_data(horizon):
    """4 million transitions per pair: within a few thousandths per step of the truth."""
    rng = np.random.default_rng(horizon)
    for _ in range(10):
        mdp = random_mdp(rng, unsafe=False, unavailable=False)
        counts = exact_counts(mdp)
        truth = brute_force_risk(mdp, horizon)
        for support in ("observed", "all"):
            bound = IntervalRiskPredictor(counts, 0.05, horizon, support).fit().risk_table_
            assert (bound >= truth - 1e-6).all()  # rounding of the counts
            assert (bound <= truth + 0.005 * horizon).all(), (support, bound - truth)


def test_unbounded_observed_bounds_approach_the_truth_on_frozen_lake():
    import gymnasium as gym

    from shieldkit.envs.transition_table import frozen_lake_holes
    from shieldkit.formal import analyse

    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    bound = IntervalRiskPredictor(exact_counts(mdp, 3e6), 0.05, None, "observed"
                                  ).fit().risk_table_
    truth = analyse(mdp).action_risk
    assert (bound >= truth - 1e-6).all() and (bound <= truth + 0.01).all()
    assert (bound[0] < 1e-6).all()  # the start is winning


def test_unbounded_observed_bound_of_a_safe_self_loop():
    """1000 observations of a self-loop (the only outcome): every model with that support
    is safe for ever; H = 100 gives 0, H = None gives 1."""
    counts = TransitionCounts.from_transitions(1, 1, [0] * 1000, [0] * 1000, [0] * 1000,
                                               [False] * 1000)
    assert IntervalRiskPredictor(counts, 0.05, 100, "observed").fit().risk_table_[0, 0] == 0
    assert IntervalRiskPredictor(counts, 0.05, None, "observed").fit().risk_table_[0, 0] == 0


def test_bounds_order():
    """Lower confidence (larger alpha) and the observed support give smaller bounds."""
    rng = np.random.default_rng(8)
    for _ in range(20):
        mdp = random_mdp(rng)
        counts = sample(mdp, rng, cover=True)
        risk = {(alpha, support): IntervalRiskPredictor(counts, alpha, None, support,
                                                        available=mdp.available
                                                        ).fit().risk_table_
                for alpha in (0.01, 0.2) for support in ("all", "observed")}
        assert (risk[0.01, "all"] >= risk[0.2, "all"] - 1e-12).all()
        assert (risk[0.01, "observed"] >= risk[0.2, "observed"] - 1e-12).all()
        assert (risk[0.2, "all"] >= risk[0.2, "observed"] - 1e-12).all()


def test_deterministic_data_with_observed_support_is_the_empirical_model():
    """One outcome per pair: no mass can move, the bound is the empirical model's risk."""
    n = 4  # a line: 0 -> 1 -> 2 -> 3 -> FAIL with action 0; action 1 ends safely in 2
    states = [0, 1, 2, 3, 2]
    actions = [0, 0, 0, 0, 1]
    counts = TransitionCounts.from_transitions(n, 2, states * 5, actions * 5,
                                               [1, 2, 3, 0, 0] * 5,
                                               [False, False, False, True, False] * 5,
                                               [False, False, False, False, True] * 5)
    risk = IntervalRiskPredictor(counts, 0.05, None, "observed").fit().risk_table_
    assert risk[:, 0].tolist() == [0.0, 0.0, 1.0, 1.0]
    assert risk[2, 1] == 0.0
    assert IntervalRiskPredictor(counts, 0.05, 2, "observed").fit().risk_table_[1, 0] == 0.0
    assert IntervalRiskPredictor(counts, 0.05, 3, "observed").fit().risk_table_[1, 0] == 0.0
    all_support = IntervalRiskPredictor(counts, 0.05, None, "all").fit().risk_table_
    assert (all_support[[0, 1, 2], [0, 0, 1]] > 0).all()


def test_learned_predictor_attributes():
    counts = TransitionCounts.from_transitions(2, 2, [0] * 200 + [1] * 200,
                                               [0] * 200 + [1] * 200, [1] * 400,
                                               [False] * 400, [False] * 200 + [True] * 200)
    predictor = IntervalRiskPredictor(counts, 0.05, available=[[True, True], [True, True]])
    assert predictor.fit() is predictor
    assert (predictor.n_observations, predictor.n_actions_) == (2, 2)
    assert predictor.available_.all() and predictor.risk_table_.shape == (2, 2)
    with pytest.raises(InvalidInputError, match=r"available has shape \(1, 2\)"):
        IntervalRiskPredictor(counts, available=[[True, True]]).fit()


def test_a_shield_on_a_learned_model():
    """Regression (found here; fixed in 3945af4): ``_index`` called ``_mdp()``, which an
    interval predictor refuses, so ``predict_proba`` always raised and a Shield on it
    failed closed on every action."""
    counts = TransitionCounts.from_transitions(2, 2, [0] * 200 + [1] * 200,
                                               [0] * 200 + [1] * 200, [1] * 400,
                                               [False] * 400, [False] * 200 + [True] * 200)
    predictor = IntervalRiskPredictor(counts, 0.05).fit()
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
    expected = math.sqrt(2.0 / 3 * (2 * math.log(2) + math.log(1 / 0.05)))
    assert counts.radius(0.05, "observed")[0] == pytest.approx(expected, rel=1e-12)
