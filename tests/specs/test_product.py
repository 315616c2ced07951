"""The product of a FiniteMDP with an automaton: its states and map, its risks (against
path enumeration), its conventions (initial label, terminal states, the MDP's own
failures), and the formal shields built on it unchanged."""

from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np
import pytest
import scipy.sparse.csgraph as csgraph
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldkit.envs.transition_table import frozen_lake_holes
from shieldkit.errors import InvalidInputError
from shieldkit.formal import (
    FiniteMDP,
    RiskBudgetShield,
    analyse,
    delta_shield,
    winning_region,
    winning_region_shield,
)
from shieldkit.specs import (
    ProductMDP,
    StateLabels,
    absence,
    bounded_consecutive,
    frozen_lake_labels,
    precedence,
    product,
    toy_text_mdp,
    universality,
)
from tests.formal.test_storm import _taxi
from tests.specs._reference import automata, labelled_mdps, path_risk

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
LEFT, DOWN, RIGHT, UP = range(4)


def chain(n: int = 4) -> FiniteMDP:
    """``n`` states in a row from state 0; action 0 moves right (the last state stays),
    action 1 stays."""
    table = np.zeros((n, 2, n))
    for s in range(n):
        table[s, 0, min(s + 1, n - 1)] = 1.0
        table[s, 1, s] = 1.0
    initial = np.zeros(n)
    initial[0] = 1.0
    return FiniteMDP.from_arrays(table, initial=initial)


# ---------------------------------------------------------------------- structure
def test_never_p_on_a_chain_by_hand():
    prod = product(chain(), absence("p"), StateLabels({"p": [2]}))
    assert isinstance(prod, ProductMDP) and isinstance(prod, FiniteMDP)
    # (0, ok), (1, ok), then (2, bad): entered, violating, absorbing
    assert [prod.pair(i) for i in range(prod.n_states)] == [(0, 0), (1, 0), (2, 1)]
    assert prod.violating.tolist() == [False, False, True]
    assert prod.successors(1, 0) == {prod.fail: 1.0}  # entering p is failure
    assert prod.successors(2, 1) == {prod.fail: 1.0}  # and stays failure
    assert prod.successors(0, 0) == {1: 1.0}
    np.testing.assert_array_equal(prod.initial, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(analyse(prod, 2).action_risk, [[0, 0], [1, 0], [1, 1]])
    assert prod.state_of(1, 0) == 1 and prod.has_state(2, 1) and not prod.has_state(3, 0)
    np.testing.assert_array_equal(prod.states_of([0, 2, 3, 9], [0, 1, 0, 0]), [0, 2, -1, -1])
    assert prod.start(0) == 0 and prod.step(0, 0, 0, 1) == 1
    assert repr(prod) == ("ProductMDP(n_states=3, n_actions=2, base_states=4, "
                          "automaton_states=2, violating=1)")


def test_the_automaton_reads_the_initial_state():
    prod = product(chain(), universality("p"), StateLabels({"p": [0, 1]}))
    assert prod.pair(0) == (0, 0)
    bad_start = product(chain(), absence("p"), StateLabels({"p": [0]}))
    assert bad_start.violating[bad_start.start(0)]
    assert analyse(bad_start, 1).state_risk[0] == 1.0


def test_only_the_reachable_part_is_built():
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    prod = product(mdp, bounded_consecutive("frozen", 3), frozen_lake_labels(env))
    assert prod.n_states < mdp.n_states * prod.automaton.n_states
    order = csgraph.breadth_first_order(_state_graph(prod), 0, directed=True,
                                        return_predecessors=False)
    # one start (the lake's): every state is reached from it, the violating ones by FAIL
    # (entering one is failure, so the matrix has no column for them)
    assert sorted(order.tolist()) == np.flatnonzero(~prod.violating).tolist()
    assert prod.violating.any()
    # and every pair is unique
    pairs = set(zip(prod.mdp_states.tolist(), prod.automaton_states.tolist(), strict=True))
    assert len(pairs) == prod.n_states


def _state_graph(prod: ProductMDP):
    """The product's state-to-state graph (any action), as a CSR adjacency matrix."""
    import scipy.sparse as sp

    coo = prod.transitions.tocoo()
    keep = coo.col < prod.n_states
    return sp.csr_matrix((np.ones(keep.sum()), (coo.row[keep] // prod.n_actions,
                                                coo.col[keep])),
                         shape=(prod.n_states, prod.n_states))


@SETTINGS
@given(labelled_mdps(), automata(), st.integers(1, 3))
def test_risks_equal_path_enumeration(drawn, automaton, horizon):
    mdp, labels = drawn
    prod = product(mdp, automaton, StateLabels(labels, n_states=mdp.n_states),
                   initial_states=np.arange(mdp.n_states))
    risk = analyse(prod, horizon).action_risk
    for s in range(mdp.n_states):
        for a in range(mdp.n_actions):
            expected = path_risk(mdp, automaton, labels, s, a, horizon)
            assert risk[prod.start(s), a] == pytest.approx(expected, abs=1e-12), (s, a)


def test_the_mdps_own_failures_stay_failures():
    """A specification that is never violated leaves the MDP's risks as they were."""
    env = gym.make("FrozenLake-v1", map_name="4x4", is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    prod = product(mdp, "G (p | !p)", {"p": [5]})
    for horizon in (3, None):
        ours = analyse(prod, horizon).action_risk
        theirs = analyse(mdp, horizon).action_risk
        np.testing.assert_allclose(ours, theirs[prod.mdp_states], atol=1e-9)


def test_initial_states_and_distribution():
    mdp = chain()
    prod = product(mdp, absence("p"), StateLabels({"p": [3]}), initial_states=[1, 2])
    assert prod.start_states.tolist() == [1, 2] and prod.initial is None
    assert {prod.pair(0), prod.pair(1)} == {(1, 0), (2, 0)}
    assert not prod.has_state(0, 0)
    table = np.zeros((3, 1, 3))
    table[:, 0, 2] = 1.0
    spread = FiniteMDP.from_arrays(table, initial=[0.25, 0.75, 0.0])
    prod = product(spread, absence("p"), StateLabels({"p": [1]}))
    np.testing.assert_allclose(prod.initial[prod.states_of([0, 1], [0, 1])], [0.25, 0.75])
    assert prod.initial.sum() == pytest.approx(1.0)
    with pytest.raises(InvalidInputError, match="initial_states is empty"):
        product(mdp, absence("p"), StateLabels({"p": [3]}), initial_states=[])


def test_terminal_states_are_read_then_end_the_episode():
    env = gym.make("FrozenLake-v1", map_name="4x4", is_slippery=False)
    mdp, terminal = toy_text_mdp(env, frozen_lake_holes(env))
    assert np.flatnonzero(terminal).tolist() == [15]  # the holes are unsafe, not terminal
    labels = frozen_lake_labels(env, {"checkpoint": [(1, 2)]})
    prod = product(mdp, precedence("goal", "checkpoint"), labels, terminal_states=terminal)
    assert not np.isin(15, prod.mdp_states)  # entering the goal ends the episode
    waiting, released = prod.state_of(14, 0), prod.state_of(14, 1)
    assert prod.successors(waiting, RIGHT) == {prod.fail: 1.0}  # the goal before the
    assert prod.successors(released, RIGHT) == {prod.done: 1.0}  # checkpoint; after it
    with pytest.raises(InvalidInputError, match="terminal"):
        prod.state_of(15, 1)


def test_toy_text_mdp_refuses_termination_by_transition():
    with pytest.raises(InvalidInputError, match="entered both by a terminating outcome"):
        toy_text_mdp(_taxi())


def test_the_sorted_index_equals_the_dense_one(monkeypatch):
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    args = (mdp, bounded_consecutive("frozen", 2), frozen_lake_labels(env))
    dense = product(*args)
    # the module, not the function of the same name that the package exports
    monkeypatch.setattr(importlib.import_module("shieldkit.specs.product"), "DENSE_PAIRS", 0)
    ordered = product(*args)
    np.testing.assert_array_equal(ordered.mdp_states, dense.mdp_states)
    np.testing.assert_array_equal(ordered.automaton_states, dense.automaton_states)
    assert (ordered.transitions != dense.transitions).nnz == 0
    np.testing.assert_array_equal(ordered.states_of(dense.mdp_states, dense.automaton_states),
                                  np.arange(dense.n_states))
    assert ordered.states_of([0], [2]).tolist() == [dense.states_of([0], [2])[0]]


def test_errors_name_the_argument():
    mdp = chain()
    prod = product(mdp, absence("p"), StateLabels({"p": [2]}))
    with pytest.raises(InvalidInputError, match=r"\(3, 0\) is not a state of the product"):
        prod.state_of(3, 0)
    with pytest.raises(InvalidInputError, match="mdp_state == 'a', must be an int"):
        prod.state_of("a", 0)
    with pytest.raises(InvalidInputError, match=r"index == 5, must be <= 2"):
        prod.pair(5)
    with pytest.raises(InvalidInputError, match="expected int arrays of one shape"):
        prod.states_of([0, 1], [0])
    with pytest.raises(InvalidInputError, match="expected a FiniteMDP"):
        product("mdp", absence("p"), StateLabels({"p": [2]}))
    with pytest.raises(InvalidInputError, match="which the labeller does not declare"):
        product(mdp, precedence("p", "q"), StateLabels({"p": [2]}))


# ---------------------------------------------------------------------- shields
def lake_product(slippery: bool) -> ProductMDP:
    env = gym.make("FrozenLake-v1", map_name="4x4", is_slippery=slippery)
    mdp, terminal = toy_text_mdp(env, frozen_lake_holes(env))
    labels = frozen_lake_labels(env, {"checkpoint": [(1, 2)]})
    return product(mdp, precedence("goal", "checkpoint"), labels, terminal_states=terminal)


def test_delta_shield_on_the_product_forbids_the_goal_before_the_checkpoint():
    prod = lake_product(slippery=False)
    shield = delta_shield(prod, 0.1, 1)
    waiting, released = prod.state_of(14, 0), prod.state_of(14, 1)
    assert shield.action_mask(waiting).tolist() == [True, True, False, True]
    assert shield.action_mask(released).all()
    decision = shield.decide(waiting, RIGHT)
    assert decision.action != RIGHT and decision.action in (LEFT, DOWN, UP)
    assert shield.decide(released, RIGHT).action == RIGHT
    # a hole is a failure in both automaton states: (13 is left of 14; 9 below 5, a hole)
    assert not shield.action_mask(prod.state_of(9, 0))[UP]


def test_delta_shield_decisions_equal_the_risks_it_is_built_on():
    prod = lake_product(slippery=True)
    for horizon, delta in [(1, 0.0), (5, 0.2), (None, 0.5)]:
        shield = delta_shield(prod, delta, horizon)
        risk = analyse(prod, horizon).action_risk
        masks = np.array([shield.action_mask(i) for i in range(prod.n_states)])
        np.testing.assert_array_equal(masks, (risk <= delta) & prod.available)
        # the checkpoint matters: some MDP state is shielded differently by its q
        differs = [s for s in range(16) if prod.has_state(s, 0) and prod.has_state(s, 1)
                   and not np.array_equal(masks[prod.state_of(s, 0)],
                                          masks[prod.state_of(s, 1)])]
        assert differs, (horizon, delta)


def test_winning_region_and_risk_budget_shields_apply_unchanged():
    prod = lake_product(slippery=True)
    region = winning_region(prod)
    shield = winning_region_shield(prod)
    for i in np.flatnonzero(region).tolist():
        for a in np.flatnonzero(shield.action_mask(i)).tolist():
            successors = prod.successors(i, a)
            assert prod.fail not in successors
            assert all(region[c] for c in successors if c < prod.n_states)
    budget = RiskBudgetShield(prod, 0.05)
    start = prod.start(0)
    budget.start_episode(start)
    assert budget.budget == pytest.approx(max(0.05, analyse(prod, None).state_risk[start]))
    assert budget.decide(start, DOWN).action in range(4)
