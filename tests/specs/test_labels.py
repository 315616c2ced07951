"""Labellers: what each reads (the state entered), what each declares, the grid helpers."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from shieldkit.errors import InvalidInputError
from shieldkit.formal import FiniteMDP
from shieldkit.specs import (
    StateLabels,
    StepLabels,
    TransitionLabels,
    cliff_walking_labels,
    frozen_lake_labels,
    grid_labels,
)


def chain(n: int = 4) -> FiniteMDP:
    """``n`` states in a row; action 0 moves right (the last state stays), action 1 stays."""
    table = np.zeros((n, 2, n))
    for s in range(n):
        table[s, 0, min(s + 1, n - 1)] = 1.0
        table[s, 1, s] = 1.0
    return FiniteMDP.from_arrays(table)


def test_state_labels_from_sets_masks_and_a_function():
    by_sets = StateLabels({"p": [1, 3], "q": np.array([True, False, False, True])})
    assert by_sets.propositions == ("p", "q")
    np.testing.assert_array_equal(by_sets.state_letters(4), [2, 1, 0, 3])
    assert by_sets.of_state(3) == {"p", "q"} and by_sets.of_state(0) == {"q"}
    by_function = StateLabels(lambda s: {"even"} if s % 2 == 0 else set(),
                              propositions=["even"])
    np.testing.assert_array_equal(by_function.state_letters(4), [1, 0, 1, 0])
    assert StateLabels({"p": {2}}).state_letters(3).tolist() == [0, 0, 1]


def test_state_labels_read_the_state_entered():
    labels = StateLabels({"p": [2]})
    assert labels.label(1, 0, 2) == {"p"}
    assert labels.label(2, 0, 3) == set()  # leaving the labelled state: not true
    assert labels(1, 0, np.int64(2)) == {"p"}
    assert labels.initial_label(2) == {"p"}


def test_outcome_letters_are_those_of_the_column():
    mdp = chain()
    letters = StateLabels({"p": [2]}).outcome_letters(mdp)
    matrix = mdp.transitions
    columns = matrix.indices
    np.testing.assert_array_equal(letters, (columns == 2).astype(int))
    assert letters.shape == (matrix.nnz,)


def test_state_label_errors():
    with pytest.raises(InvalidInputError, match=r"needs propositions"):
        StateLabels(lambda s: set())
    with pytest.raises(InvalidInputError, match=r"labels has \['r'\], not declared"):
        StateLabels({"p": [0], "r": [1]}, propositions=["p"])
    with pytest.raises(InvalidInputError, match=r"labels\(1\) returned \['x'\], not declared"):
        StateLabels(lambda s: {"x"} if s else set(), propositions=["p"]).state_letters(2)
    with pytest.raises(InvalidInputError, match=r"holds index 7"):
        StateLabels({"p": [7]}).state_letters(4)
    with pytest.raises(InvalidInputError, match=r"the MDP has 4 states, these labels are for "
                                                r"n_states == 3"):
        StateLabels({"p": [1]}, n_states=3).state_letters(4)
    with pytest.raises(InvalidInputError, match=r"next_observation|state == -1"):
        StateLabels({"p": [1]}).label(0, 0, -1)
    with pytest.raises(InvalidInputError, match=r"labels == 3"):
        StateLabels(3)
    with pytest.raises(InvalidInputError, match=r"expected a bool mask or int state indices"):
        StateLabels({"p": [0.5]})


def test_transition_labels():
    moved = TransitionLabels(lambda s, a, s2: {"moved"} if s2 != s else set(), ["moved"],
                             initial=lambda s: set())
    mdp = chain()
    matrix = mdp.transitions
    rows = np.repeat(np.arange(matrix.shape[0]), np.diff(matrix.indptr))
    expected = (matrix.indices != rows // 2).astype(int)  # the source state is row // k
    np.testing.assert_array_equal(moved.outcome_letters(mdp), expected)
    assert moved.label(0, 0, 1) == {"moved"} and moved.initial_label(0) == set()
    np.testing.assert_array_equal(moved.initial_letters(mdp), [0, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="returned"):
        TransitionLabels(lambda s, a, s2: "moved", ["moved"]).label(0, 0, 1)


def test_step_labels_are_for_run_time_only():
    fast = StepLabels(lambda o, a, o2, info: {"fast"} if abs(o2[1]) > 1 else set(),
                      ["fast"], initial=lambda o, info: set())
    assert fast.label(np.zeros(2), 0, np.array([0.0, 2.0]), {}) == {"fast"}
    assert fast.initial_label(np.zeros(2), {}) == set()
    with pytest.raises(InvalidInputError, match="labels run-time steps only"):
        fast.outcome_letters(chain())
    with pytest.raises(InvalidInputError, match="needs callables"):
        StepLabels("nope", ["fast"])


def test_grid_labels():
    labels = grid_labels(3, 4, {"a": [(0, 1), 11], "b": [(2, 0)]})
    assert labels.of_state(1) == {"a"} and labels.of_state(11) == {"a"}
    assert labels.of_state(8) == {"b"}
    with pytest.raises(InvalidInputError, match=r"cell \(3, 0\), outside the 3 x 4 grid"):
        grid_labels(3, 4, {"a": [(3, 0)]})


def test_frozen_lake_labels_follow_the_map():
    env = gym.make("FrozenLake-v1", map_name="4x4")
    labels = frozen_lake_labels(env, {"checkpoint": [(1, 2)]})
    desc = ["SFFF", "FHFH", "FFFH", "HFFG"]
    names = {"S": "start", "F": "frozen", "H": "hole", "G": "goal"}
    for s in range(16):
        tile = names[desc[s // 4][s % 4]]
        assert labels.of_state(s) == {tile} | ({"checkpoint"} if s == 6 else set())
    assert frozen_lake_labels(desc).state_letters(16).tolist() == \
        frozen_lake_labels(env).state_letters(16).tolist()
    with pytest.raises(InvalidInputError, match="names a tile"):
        frozen_lake_labels(desc, {"hole": [0]})


def test_cliff_walking_labels():
    labels = cliff_walking_labels({"middle": [(1, 5)]})
    assert labels.of_state(36) == {"start"} and labels.of_state(47) == {"goal"}
    edge = [s for s in range(48) if "edge" in labels.of_state(s)]
    assert edge == list(range(25, 35))  # above the cliff cells 37..46
    assert labels.of_state(17) == {"middle"}
