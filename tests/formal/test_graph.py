"""Graph analysis of :mod:`shieldkit.formal.graph` against hand-worked MDPs and against
the probabilities of the brute force in :mod:`tests._support.mdps`: a state's
failure distance exceeds H exactly where its least failure probability within H steps
is 0, the winning region is where it is 0 for ever, certain failure where it is 1."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from shieldkit.envs.transition_table import frozen_lake_holes
from shieldkit.formal import (
    NEVER,
    FiniteMDP,
    certain_failure,
    failure_distance,
    winning_actions,
    winning_region,
)
from tests._support.mdps import (
    brute_force_risk,
    brute_force_values,
    chain,
    dense,
    random_mdp,
)


def line(length: int) -> FiniteMDP:
    """States 0 .. length - 1; action 0 steps right (the last state's step fails),
    action 1 stays (safe) in every state but the first two."""
    rows, cols = [], []
    for s in range(length):
        rows.append(2 * s)
        cols.append(s + 1 if s + 1 < length else length)  # FAIL after the last
        if s >= 2:
            rows.append(2 * s + 1)
            cols.append(s)
    return FiniteMDP.from_outcomes(length, 2, rows, cols, np.ones(len(rows)))


def test_distances_by_hand():
    mdp = line(5)
    dist = failure_distance(mdp)
    # states 0 and 1 must step right; 2, 3, 4 can stay for ever
    assert dist.state.tolist() == [NEVER] * 5
    mdp = chain(0.5)
    dist = failure_distance(mdp)
    assert dist.state.tolist() == [2, 1]
    assert dist.row.tolist() == [2, 1]
    # a line whose waiting is not allowed: every state is forced towards FAIL
    forced = FiniteMDP.from_outcomes(4, 1, [0, 1, 2, 3], [1, 2, 3, 4], np.ones(4))
    assert failure_distance(forced).state.tolist() == [4, 3, 2, 1]
    assert failure_distance(forced, max_distance=2).state.tolist() == [NEVER, NEVER, 2, 1]
    assert not winning_region(forced).any()
    assert certain_failure(forced).all()


def test_row_distance_counts_the_action_and_ignores_unavailable_rows():
    """s0: action 0 -> s1 (s1 fails surely next step), action 1 -> FAIL now but is
    unavailable; action 2 -> DONE."""
    mdp = FiniteMDP.from_outcomes(2, 3, [0, 1, 2, 3], [1, 2, 3, 2], np.ones(4),
                                  available=[[True, False, True], [True, True, True]])
    dist = failure_distance(mdp)
    assert dist.row.tolist()[:3] == [2, NEVER, NEVER]
    assert dist.state.tolist() == [NEVER, 1]  # s1: its only available row fails
    assert winning_region(mdp).tolist() == [True, False]
    assert winning_actions(mdp).tolist() == [[False, False, True], [False, False, False]]


@pytest.mark.parametrize("seed", range(3))
def test_distance_is_where_the_risk_becomes_positive(seed):
    """D(s) <= H exactly where v_H(s) > 0; row(s, a) <= H exactly where q_H(s, a) > 0
    (available actions)."""
    rng = np.random.default_rng(seed)
    for _ in range(60):
        mdp = random_mdp(rng)
        dist = failure_distance(mdp)
        for horizon in range(1, 9):
            v = brute_force_values(mdp, horizon)
            q = brute_force_risk(mdp, horizon)
            safe = ~mdp.unsafe_states
            np.testing.assert_array_equal((dist.state <= horizon)[safe], (v > 0)[safe])
            rows = dist.row.reshape(mdp.n_states, mdp.n_actions)
            available = mdp.available & safe[:, None]
            np.testing.assert_array_equal((rows <= horizon)[available],
                                          (q > 0)[available])
            limited = failure_distance(mdp, max_distance=horizon)
            expected = np.where(dist.state <= horizon, dist.state, NEVER)
            np.testing.assert_array_equal(limited.state, expected)
        assert (dist.row.reshape(mdp.n_states, -1)[~mdp.available] == NEVER).all()


@pytest.mark.parametrize("seed", range(3))
def test_regions_match_the_exact_probabilities(seed):
    rng = np.random.default_rng(50 + seed)
    for _ in range(60):
        mdp = random_mdp(rng)
        v = brute_force_values(mdp, None)
        q = brute_force_risk(mdp, None)
        region = winning_region(mdp)
        np.testing.assert_array_equal(region, (v == 0) & ~mdp.unsafe_states)
        assert not (region & mdp.unsafe_states).any()
        np.testing.assert_array_equal(certain_failure(mdp), np.isclose(v, 1.0, atol=1e-12))
        keeps = winning_actions(mdp)
        np.testing.assert_array_equal(keeps, (q == 0) & mdp.available & region[:, None])
        # the definition: every outcome is DONE or a winning state
        table = dense(mdp)
        inside = np.concatenate([region, [False, True]])
        by_definition = ((table > 0) <= inside).all(axis=2) & mdp.available
        np.testing.assert_array_equal(keeps, by_definition & region[:, None])
        np.testing.assert_array_equal(winning_actions(mdp, region), keeps)
        np.testing.assert_array_equal(mdp.winning_region(), region)


def test_winning_states_always_have_a_winning_action():
    rng = np.random.default_rng(9)
    for _ in range(100):
        mdp = random_mdp(rng)
        np.testing.assert_array_equal(winning_actions(mdp).any(axis=1), winning_region(mdp))


def test_frozen_lake_8x8_slippery_region():
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    region = winning_region(mdp)
    assert region.sum() == 28 and region[0]
    holes = np.asarray(env.unwrapped.desc).reshape(-1) == b"H"
    assert not (region & holes).any()
    assert certain_failure(mdp)[holes].all()
    assert not certain_failure(mdp)[0]
