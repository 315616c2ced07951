"""The tabular agents, the training loop and transition collection."""

import numpy as np
import pytest

from shieldkit import InvalidInputError, OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.evaluation import TransitionData, collect, train_agent


def test_oracle_shield_prevents_every_fall_and_counts_overrides():
    env = CliffWalkingEnv(12, 4)
    shield = Shield(OraclePredictor(CliffWalkingModel(12, 4)),
                    features=GridFeatures(12, 4, "index"))
    log = train_agent(env, shield=shield, episodes=30, seed=3, max_steps=100)
    assert sum(log.unsafe) == 0
    assert sum(log.overrides) > 0
    unshielded = train_agent(env, shield=None, episodes=30, seed=3, max_steps=100)
    assert sum(unshielded.unsafe) > 0
    assert len(log.reward) == 30 and max(log.steps) <= 100


def test_training_is_deterministic_under_a_seed():
    env = CliffWalkingEnv(6, 4)
    first = train_agent(env, shield=None, episodes=20, seed=11, max_steps=100).as_dict()
    second = train_agent(env, shield=None, episodes=20, seed=11, max_steps=100).as_dict()
    del first["gate_us"], second["gate_us"]  # wall time
    assert first == second


def test_horizon_labels_look_ahead_within_an_episode():
    data = TransitionData.from_arrays(observations=np.arange(6), actions=np.zeros(6, int),
                                      unsafe=np.array([False, False, True, False, False, True]),
                                      episode=np.array([0, 0, 0, 1, 1, 1]))
    assert data.horizon_labels(1).tolist() == data.unsafe.tolist()
    assert data.horizon_labels(2).tolist() == [False, True, True, False, True, True]
    # does not look across the episode boundary at index 2 -> 3
    assert data.horizon_labels(3).tolist() == [True, True, True, True, True, True]
    assert data.horizon_labels(3)[2]


def test_collect_records_every_step_with_labels():
    data = collect(CliffWalkingEnv(6, 4), episodes=5, epsilon=0.9, seed=0, max_steps=50)
    assert len(data) == len(data.actions) == len(data.unsafe) == len(data.episode)
    assert set(np.unique(data.episode)) <= set(range(5))
    grid = CliffWalkingEnv(6, 4).grid
    assert np.array_equal(data.unsafe, grid.unsafe[data.observations, data.actions])


def test_truncation_bootstrap_decision_is_not_counted():
    """The action chosen to bootstrap a truncated episode is never executed: it is not
    counted as an override or a gated step."""
    decisions = []

    class RecordingShield(Shield):
        def decide(self, *args, **kwargs):
            decisions.append(super().decide(*args, **kwargs))
            return decisions[-1]

    env = CliffWalkingEnv(12, 4)
    shield = RecordingShield(OraclePredictor(CliffWalkingModel(12, 4)), fallback="random",
                             features=GridFeatures(12, 4, "index"))
    for seed in range(20):
        decisions.clear()
        log = train_agent(env, shield=shield, episodes=1, seed=seed, max_steps=5)
        assert log.steps == [5] and len(decisions) == 6  # 5 executed + the bootstrap one
        assert log.overrides == [sum(d.overridden for d in decisions[:5])]
        assert log.no_safe_action == [sum(d.no_safe_action for d in decisions[:5])]


def test_cartpole_terminations_are_not_goals():
    from shieldkit.discretize import Boxes
    from shieldkit.envs.cartpole import CartPoleEnv

    boxes = Boxes.paper_cartpole()
    log = train_agent(CartPoleEnv(), shield=None, episodes=20, seed=0, max_steps=100,
                      state_index=boxes.cell, n_states=boxes.n_cells)
    assert sum(log.goal) == 0


def test_train_agent_validates_episodes():
    with pytest.raises(InvalidInputError, match="episodes == -1"):
        train_agent(CliffWalkingEnv(6, 4), shield=None, episodes=-1, seed=0)
