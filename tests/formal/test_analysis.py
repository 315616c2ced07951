"""Value iteration of :mod:`shieldkit.formal.analysis` against brute force.

The references (:mod:`tests._support.mdps`) are written from the definitions, on the
dense matrix of the MDP:

- finite horizon: ``v_0 = 0``, ``q_h = P(FAIL) + P v_{h-1}``, ``v_h = min`` over the
  available actions, every state, every step (no restriction, no early stop, no graph);
- unbounded: the least probability of ever failing, exactly, as the minimum over every
  memoryless deterministic policy of the solution of its linear system (a minimising
  policy of this kind exists for reachability in a finite MDP).
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from shieldkit.formal import (
    TOLERANCE,
    FiniteMDP,
    NotConvergedError,
    SafetyAnalysis,
    analyse,
    reach_probability,
)
from tests._support.mdps import (
    brute_force_risk,
    brute_force_values,
    chain,
    geometric,
    random_mdp,
)

HORIZONS = [*range(1, 9), None]


# --------------------------------------------------------------------------- brute force
@pytest.mark.parametrize("seed", range(4))
def test_finite_horizons_equal_brute_force_on_random_mdps(seed):
    rng = np.random.default_rng(seed)
    for _ in range(60):
        mdp = random_mdp(rng)
        for horizon in range(1, 9):
            result = analyse(mdp, horizon)
            np.testing.assert_allclose(result.action_risk, brute_force_risk(mdp, horizon),
                                       rtol=0, atol=1e-12, err_msg=f"{mdp!r} H={horizon}")
            np.testing.assert_allclose(result.state_risk, brute_force_values(mdp, horizon),
                                       rtol=0, atol=1e-12)
            assert result.gap == 0.0 and result.horizon == horizon
            assert result.action_risk_lower is result.action_risk or np.array_equal(
                result.action_risk_lower, result.action_risk)


@pytest.mark.parametrize("seed", range(4))
def test_unbounded_upper_bound_is_sound_and_within_tolerance(seed):
    rng = np.random.default_rng(100 + seed)
    for _ in range(50):
        mdp = random_mdp(rng)
        truth = brute_force_risk(mdp, None)
        for tol in (1e-3, 1e-6, TOLERANCE):
            result = analyse(mdp, None, tol=tol)
            upper, lower = result.action_risk, result.action_risk_lower
            assert result.horizon is None and result.gap <= tol
            assert (upper >= truth - 1e-12).all(), (mdp, tol, upper, truth)
            assert (upper <= truth + tol + 1e-12).all(), (mdp, tol, upper, truth)
            assert (lower <= truth + 1e-12).all() and (lower <= upper).all()


def test_unbounded_agrees_with_many_iterations_from_below():
    """Value iteration run long from 0 approaches the truth from below: the reported
    upper bound is above every iterate and within the tolerance of the last one."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        mdp = random_mdp(rng)
        result = analyse(mdp, None)
        q_long = brute_force_risk(mdp, 3000)
        assert (result.action_risk >= q_long - 1e-12).all()
        assert (result.action_risk <= q_long + 1e-8).all()


def test_horizons_are_monotone_and_below_the_unbounded_bound():
    rng = np.random.default_rng(11)
    for _ in range(40):
        mdp = random_mdp(rng)
        previous = np.zeros((mdp.n_states, mdp.n_actions))
        unbounded = analyse(mdp, None).action_risk
        for horizon in (*range(1, 9), 50, 400):
            q = analyse(mdp, horizon).action_risk
            assert (q >= previous - 1e-15).all()
            assert (q <= unbounded + 1e-12).all()
            previous = q


# --------------------------------------------------------------------------- hand-worked
def test_chain_by_hand():
    mdp = chain(0.5)
    expected = {1: [0.0, 0.5], 2: [0.5, 0.75], 3: [0.75, 0.875], 4: [0.875, 0.9375]}
    for horizon, q in expected.items():
        assert analyse(mdp, horizon).action_risk[:, 0].tolist() == q
    result = analyse(mdp, None)
    assert result.action_risk[:, 0].tolist() == [1.0, 1.0]  # certain failure, by graph
    assert result.iterations == 0


def test_gamble_or_wait_by_hand():
    """s0: gamble (fail 0.1, else done) or go to s1; s1: gamble (fail 0.3) or wait
    forever (a self-loop: safe)."""
    t = np.zeros((2, 2, 2))
    t[0, 1, 1] = 1.0  # s0 --a1--> s1
    t[1, 1, 1] = 1.0  # s1 --a1--> s1
    fail = np.zeros((2, 2))
    done = np.zeros((2, 2))
    fail[0, 0], done[0, 0] = 0.1, 0.9
    fail[1, 0], done[1, 0] = 0.3, 0.7
    rows, cols, probs = [], [], []
    for s, a in itertools.product(range(2), range(2)):
        for col, p in [*((c, t[s, a, c]) for c in range(2)), (2, fail[s, a]),
                       (3, done[s, a])]:
            if p:
                rows.append(2 * s + a)
                cols.append(col)
                probs.append(p)
    mdp = FiniteMDP.from_outcomes(2, 2, rows, cols, probs)
    for horizon in (1, 2, 5, None):
        result = analyse(mdp, horizon)
        np.testing.assert_allclose(result.action_risk, [[0.1, 0.0], [0.3, 0.0]])
        np.testing.assert_array_equal(result.state_risk, [0.0, 0.0])


def test_geometric_by_hand():
    mdp = geometric(0.2, 0.3)
    result = analyse(mdp, None, tol=1e-9)
    assert 0.4 <= result.action_risk[0, 0] <= 0.4 + 1e-9
    assert 0.4 - 1e-9 <= result.action_risk_lower[0, 0] <= 0.4
    assert result.iterations > 1 and 0 < result.gap <= 1e-9
    # H steps: 1 - P(no failure in H steps) = sum_{j<H} 0.5^j * 0.2
    for horizon in (1, 2, 3, 10):
        assert analyse(mdp, horizon).action_risk[0, 0] == pytest.approx(
            0.2 * (1 - 0.5 ** horizon) / 0.5, abs=1e-15)


def test_unavailable_actions_never_in_the_minimum():
    """s0's action 0 would end safely, but is unavailable: v(s0) is action 1's 0.4, and
    s1, which leads to s0, inherits 0.4. The unavailable action's own risk is reported."""
    mdp = FiniteMDP.from_outcomes(2, 2, [0, 1, 1, 2, 3], [3, 2, 3, 0, 0],
                                  [1.0, 0.4, 0.6, 1.0, 1.0],
                                  available=[[False, True], [True, True]])
    for horizon in (2, 3, None):
        result = analyse(mdp, horizon)
        np.testing.assert_allclose(result.state_risk, [0.4, 0.4])
        np.testing.assert_allclose(result.action_risk, [[0.0, 0.4], [0.4, 0.4]])
    assert analyse(mdp, 1).state_risk.tolist() == [0.4, 0.0]


def test_actions_without_outcomes_fail_closed():
    """s0's action 0 has no outcomes (so it is not available) and reads 1.0."""
    mdp = FiniteMDP.from_outcomes(1, 2, [1], [2], [1.0])
    assert not mdp.available[0, 0]
    for horizon in (1, 4, None):
        result = analyse(mdp, horizon)
        assert result.action_risk.tolist() == [[1.0, 0.0]]
        assert result.state_risk.tolist() == [0.0]


def test_unsafe_states_read_one():
    mdp = FiniteMDP.from_outcomes(2, 1, [0, 1], [1, 1], [1.0, 1.0],
                                  unsafe_states=[False, True])
    for horizon in (1, 3, None):
        result = analyse(mdp, horizon)
        assert result.action_risk.tolist() == [[1.0], [1.0]]  # entering s1 is FAIL
        assert result.state_risk.tolist() == [1.0, 1.0]


def test_unsafe_state_entered_through_the_constructor_is_failure():
    """``FiniteMDP.unsafe_states``: "Entering one of these is failure". The builders
    route such outcomes to FAIL; the constructor takes the matrix as it is, and the
    finite-horizon analysis then reads the unsafe state's value as 0."""
    import scipy.sparse as sp

    matrix = sp.csr_matrix(np.array([[0, 1, 0, 0], [1, 0, 0, 0],
                                     [0, 1, 0, 0], [0, 1, 0, 0]], dtype=float))
    mdp = FiniteMDP(2, 2, matrix, np.ones((2, 2), bool), np.array([False, True]))
    assert analyse(mdp, None).action_risk[0].tolist() == [1.0, 0.0]  # holds
    assert analyse(mdp, 1).action_risk[0].tolist() == [1.0, 0.0]  # got [0.0, 0.0]


def test_early_stop_at_a_fixed_point_is_exact():
    """A deterministic chain reaches its fixed point after a few steps; long horizons
    stop early and still equal the brute force."""
    mdp = chain(1.0)
    result = analyse(mdp, 10_000)
    assert result.action_risk[:, 0].tolist() == [1.0, 1.0]
    assert result.iterations < 10
    rng = np.random.default_rng(5)
    for _ in range(10):
        mdp = random_mdp(rng)
        np.testing.assert_allclose(analyse(mdp, 200).action_risk,
                                   brute_force_risk(mdp, 200), rtol=0, atol=1e-12)


def test_not_converged_error():
    mdp = geometric(0.001, 0.001)
    with pytest.raises(NotConvergedError, match=r"gap of .* after 5 iterations"):
        analyse(mdp, None, max_iterations=5)
    assert analyse(mdp, None, tol=1e-6).action_risk[0, 0] == pytest.approx(0.5, abs=1e-6)
    analyse(mdp, 3, max_iterations=1)  # only the unbounded analysis iterates to a gap


def test_results_and_aliases():
    rng = np.random.default_rng(3)
    mdp = random_mdp(rng, 4, 3)
    result = analyse(mdp, 3)
    assert isinstance(result, SafetyAnalysis)
    assert result.action_risk.shape == (4, 3) and result.state_risk.shape == (4,)
    np.testing.assert_array_equal(reach_probability(mdp, 3), result.action_risk)
    np.testing.assert_array_equal(mdp.reach_probability(3), result.action_risk)
    np.testing.assert_array_equal(mdp.reach_probability(), analyse(mdp).action_risk)
    one = analyse(mdp, 1).action_risk
    expected = mdp.one_step_risk()
    expected[np.diff(mdp.transitions.indptr).reshape(4, 3) == 0] = 1.0
    expected[mdp.unsafe_states] = 1.0
    np.testing.assert_array_equal(one, expected)
    assert ((result.action_risk >= 0) & (result.action_risk <= 1)).all()


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"horizon": 0}, r"horizon == 0, must be >= 1"),
    ({"horizon": 2.0}, r"horizon == 2.0, must be an int"),
    ({"tol": 0.0}, r"tol == 0.0, must be a finite number > 0"),
    ({"tol": float("nan")}, r"tol == nan"),
    ({"max_iterations": 0}, r"max_iterations == 0, must be >= 1"),
])
def test_validation_names_the_argument_and_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        analyse(geometric(0.2, 0.3), **kwargs)
