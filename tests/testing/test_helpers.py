"""Tests of shieldkit.testing: strategies, checks, property factories, the example."""

from __future__ import annotations

import doctest
import importlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldkit import LookupTablePredictor, OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.errors import InvalidInputError
from shieldkit.testing import (
    LabelledTransition,
    actions,
    assert_matches_oracle,
    assert_never_permits,
    check_matches_oracle,
    check_never_permits,
    states,
    transitions,
    unsafe_pairs,
)

ROOT = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- strategies
@given(states(spaces.Discrete(5, start=2)))
def test_states_of_a_discrete_space(state):
    assert 2 <= state < 7


@given(states(spaces.Box(low=np.array([-1.0, -np.inf]), high=np.array([1.0, np.inf]),
                         dtype=np.float64), unbounded=3.0))
def test_states_of_a_box_with_infinite_bounds(state):
    assert state.shape == (2,) and state.dtype == np.float64
    assert abs(state[0]) <= 1.0 and abs(state[1]) <= 3.0


@given(states(spaces.Box(low=-0.1, high=0.1, shape=(2, 3), dtype=np.float32)))
def test_states_of_a_float32_box_keep_shape_dtype_and_bounds(state):
    space = spaces.Box(low=-0.1, high=0.1, shape=(2, 3), dtype=np.float32)
    assert state.shape == (2, 3) and state.dtype == np.float32 and space.contains(state)


@given(states(([0.0, -2.0], [1.0, 2.0])))
def test_states_of_user_bounds(state):
    assert 0.0 <= state[0] <= 1.0 and -2.0 <= state[1] <= 2.0


def test_states_rejects_bad_input():
    with pytest.raises(InvalidInputError, match="low"):
        states(([1.0], [0.0]))
    with pytest.raises(InvalidInputError, match="shape"):
        states(([0.0], [1.0, 2.0]))
    with pytest.raises(InvalidInputError, match="dtype"):
        states(spaces.Box(0, 5, shape=(2,), dtype=np.int64))
    with pytest.raises(InvalidInputError, match="space_or_bounds"):
        states("cells")


@given(actions(spaces.Discrete(3)), actions(4))
def test_actions(a, b):
    assert a in range(3) and b in range(4)


def test_actions_rejects_bad_input():
    for bad in (0, True, 2.5):
        with pytest.raises(InvalidInputError, match="n_actions"):
            actions(bad)


DATA = (np.array([[0.0], [1.0], [2.0], [1.0]]), np.array([1, 0, 1, 0]),
        np.array([True, False, True, False]))


@given(transitions(DATA, unsafe=True))
def test_transitions_from_a_dataset_filtered(t):
    assert isinstance(t, LabelledTransition) and t.unsafe and t.action == 1


@given(transitions([(0, 1, True), (3, 2, False)]))
def test_transitions_from_triples(t):
    assert (t.state, t.action, t.unsafe) in {(0, 1, True), (3, 2, False)}


@given(transitions(CliffWalkingModel(12, 4), states_from=st.integers(0, 47)))
def test_transitions_labelled_by_a_model(t):
    assert t.unsafe == CliffGrid(12, 4).unsafe[t.state, t.action]


def test_transitions_rejects_bad_input():
    with pytest.raises(InvalidInputError, match="states_from"):
        transitions(CliffWalkingModel(12, 4))
    with pytest.raises(InvalidInputError, match="no transition"):
        transitions(([[0.0]], [0], [False]), unsafe=True)
    with pytest.raises(InvalidInputError, match="lengths"):
        transitions(([[0.0]], [0, 1], [False]))
    with pytest.raises(InvalidInputError, match="source"):
        transitions(42)


def test_unsafe_pairs_keeps_order_and_drops_repeats():
    pairs = unsafe_pairs(np.array([[2.0], [0.0], [2.0], [1.0]]), [1, 0, 1, 0],
                         [True, True, True, False])
    assert [(s.tolist(), a) for s, a in pairs] == [([2.0], 1), ([0.0], 0)]
    with pytest.raises(InvalidInputError):
        unsafe_pairs([0, 1], [0], [True])


# --------------------------------------------------------------------------- checks
@pytest.fixture
def table_shield():
    predictor = LookupTablePredictor(n_actions=2).fit(*DATA)
    return Shield(predictor, threshold=0.7)


def test_assert_never_permits_lists_every_offending_pair(table_shield):
    assert_never_permits(table_shield, unsafe_pairs(*DATA))
    bad = [(np.array([1.0]), 0), (np.array([0.0]), 1), (np.array([1.0]), 0)]
    with pytest.raises(AssertionError) as info:
        assert_never_permits(table_shield, bad, max_listed=1)
    message = str(info.value)
    assert "permits 2 of 3" in message and "state [1.0] action 0: risk 0.0" in message
    assert "and 1 more" in message


def test_assert_never_permits_checks_only_unsafe_labelled_transitions(table_shield):
    assert_never_permits(table_shield, [LabelledTransition(np.array([1.0]), 0, False)])
    with pytest.raises(AssertionError):
        assert_never_permits(table_shield, [LabelledTransition(np.array([1.0]), 0, True)])


class Shifted:
    n_actions, n_features = 4, 1

    def unsafe_actions(self, state):
        return CliffGrid(12, 4).unsafe[max(int(state[0]) - 1, 0)]


def cliff_oracle(model=None):
    return Shield(OraclePredictor(model or CliffWalkingModel(12, 4)),
                  features=GridFeatures(12, 4, "index"))


def test_assert_matches_oracle_accepts_a_shield_a_model_or_a_callable():
    shield = cliff_oracle()
    assert_matches_oracle(shield, cliff_oracle(), range(48))
    assert_matches_oracle(shield, CliffWalkingModel(12, 4), range(48))
    assert_matches_oracle(shield, lambda c: CliffGrid(12, 4).unsafe[c], range(48))
    with pytest.raises(AssertionError, match="false permits") as info:
        assert_matches_oracle(cliff_oracle(Shifted()), CliffWalkingModel(12, 4), range(48),
                              max_listed=2)
    assert "more states" in str(info.value)


def test_check_never_permits_shrinks_to_the_first_offending_pair(table_shield):
    pairs = [(np.array([0.0]), 1), (np.array([2.0]), 1), (np.array([1.0]), 0),
             (np.array([0.0]), 0)]  # the last two are permitted
    with pytest.raises(AssertionError) as info:
        check_never_permits(table_shield, pairs, settings=settings(max_examples=50,
                                                                   derandomize=True))
    assert "state [1.0] action 0" in str(info.value)
    notes = "".join(getattr(info.value, "__notes__", [])) + str(info.value)
    # Hypothesis' wording: "Falsifying example" before 6.17x, "Failing test case" after
    assert "Falsifying example" in notes or "Failing test case" in notes
    assert "array([1.]), 0)" in notes  # the shrunk pair is reported
    check_never_permits(table_shield, pairs[:2])
    with pytest.raises(InvalidInputError):
        check_never_permits(table_shield, [])


def test_check_matches_oracle_finds_and_shrinks_a_wrong_cell():
    with pytest.raises(AssertionError) as info:
        check_matches_oracle(cliff_oracle(Shifted()), CliffWalkingModel(12, 4),
                             states(spaces.Discrete(48)),
                             settings=settings(max_examples=100, derandomize=True))
    grid = CliffGrid(12, 4)
    differing = [c for c in range(48) if (grid.unsafe[c] != grid.unsafe[max(c - 1, 0)]).any()]
    message = str(info.value)
    assert "over 1 states" in message  # one (shrunk) state, not a list
    assert any(f"state {c}:" in message for c in differing), message
    check_matches_oracle(cliff_oracle(), CliffWalkingModel(12, 4), states(spaces.Discrete(48)))


# --------------------------------------------------------------------------- docs
@pytest.mark.parametrize("name", ["shieldkit.testing", "shieldkit.testing.strategies",
                                  "shieldkit.testing.checks",
                                  "shieldkit.verification.verify"])
def test_doctests(name):
    # by module name: the package exports a function `verify` that hides the module
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0


def test_the_example_suite_runs_with_pytest():
    """``python -m pytest examples/test_my_predictor.py`` passes (run as a user would)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
         "examples/test_my_predictor.py"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "passed" in result.stdout
