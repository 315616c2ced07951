"""Oracle models from Gymnasium toy-text transition tables."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from shieldkit import InvalidInputError, OraclePredictor, oracle_shield
from shieldkit.envs.cliff_walking import CliffGrid
from shieldkit.envs.transition_table import (
    TransitionTableModel,
    cliff_fall,
    frozen_lake_holes,
)
from shieldkit.predictors import SafetyModel
from shieldkit.wrappers import ShieldWrapper


def test_cliff_model_marks_exactly_the_cliff_moves():
    model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
    assert isinstance(model, SafetyModel)
    assert (model.n_states, model.n_actions, model.n_features) == (48, 4, 1)
    # shieldkit's own grid with walls="stay" is Gymnasium's CliffWalking-v1
    np.testing.assert_array_equal(model.unsafe_table, CliffGrid(12, 4, "stay").unsafe)
    assert model.unsafe_actions(np.array([36.0])).tolist() == [False, True, False, False]
    assert model.is_unsafe([25.0], 2) and not model.is_unsafe([25.0], 0)


def test_next_state_alone_sees_nothing_unsafe():
    """The pitfall: a cliff step returns to the start cell, not into a cliff cell."""
    def enters_cliff_cell(state, action, next_state, reward):
        return 37 <= next_state <= 46
    model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), enters_cliff_cell)
    assert not model.unsafe_table.any()


@pytest.mark.parametrize("slippery", [False, True], ids=["deterministic", "slippery"])
def test_gymnasium_cliff_walking_random_policy_never_falls(slippery):
    env = gym.make("CliffWalking-v1", is_slippery=slippery, max_episode_steps=200)
    shield = oracle_shield(env, cliff_fall)
    wrapped = ShieldWrapper(env, shield, unsafe=cliff_fall)
    rng = np.random.default_rng(0)
    wrapped.reset(seed=0)
    falls = unsafe_proposals = 0
    for _ in range(5000):
        _, reward, terminated, truncated, info = wrapped.step(int(rng.integers(4)))
        falls += reward == -100
        unsafe_proposals += info["shield"]["risk"][info["shield"]["proposed"]] == 1.0
        assert info["cost"] == 0.0 and not info["shield"]["no_safe_action"]
        if terminated or truncated:
            wrapped.reset()
    assert falls == 0 and unsafe_proposals > 100


def test_slippery_table_is_worst_case_and_tolerance():
    env = gym.make("CliffWalking-v1", is_slippery=True)
    strict = TransitionTableModel.from_env(env, cliff_fall)
    # from the start cell "up" slips right into the cliff with probability 1/3
    assert strict.unsafe_probability[36].round(3).tolist() == [0.333, 0.333, 0.333, 0.0]
    assert strict.unsafe_actions([36]).tolist() == [True, True, True, False]
    lenient = TransitionTableModel.from_env(env, cliff_fall, tolerance=0.5)
    assert not lenient.unsafe_actions([36]).any()


def test_frozen_lake_holes():
    env = gym.make("FrozenLake-v1", is_slippery=False)
    model = TransitionTableModel.from_env(env, frozen_lake_holes(env))
    # 4x4 map: SFFF / FHFH / FFFH / HFFG; from cell 1, "down" enters the hole at 5
    assert model.is_unsafe([1], 1) and not model.is_unsafe([1], 2)
    oracle = OraclePredictor(model)
    assert oracle.predict_proba([[1.0], [1.0]], [1, 2]).tolist() == [1.0, 0.0]


def test_validation():
    with pytest.raises(InvalidInputError, match="callable"):
        TransitionTableModel({0: {0: []}}, "reward")
    with pytest.raises(InvalidInputError, match="transition table"):
        TransitionTableModel.from_env(gym.make("CartPole-v1"), cliff_fall)
    with pytest.raises(InvalidInputError, match="tolerance"):
        TransitionTableModel({0: {0: []}}, cliff_fall, tolerance=1.0)
    with pytest.raises(InvalidInputError, match="actions"):
        TransitionTableModel({0: {0: []}, 1: {0: [], 1: []}}, cliff_fall)
    model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
    with pytest.raises(InvalidInputError, match="state index"):
        model.unsafe_actions([48.0])
    with pytest.raises(InvalidInputError, match="state indices"):
        model.unsafe_batch(np.array([[0.5]]), np.array([0]))
