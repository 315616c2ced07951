"""The learner contract's numpy learners: tabular (the default path's numbers) and random."""

from __future__ import annotations

import numpy as np
import pytest

from shieldkit.errors import InvalidInputError
from shieldkit.evaluation import METRICS, train_agent
from shieldkit.evaluation.learner import RandomLearner, TabularLearner, check_budget
from tests._support.learners import cliff_env, cliff_shield


def test_tabular_learner_equals_train_agent():
    ours = TabularLearner().run(cliff_env(), cliff_shield(), seed=4, episodes=6, max_steps=50)
    theirs = train_agent(cliff_env(), shield=cliff_shield(), episodes=6, seed=4,
                         max_steps=50).as_dict()
    for metric in METRICS:
        if metric != "gate_us":
            assert ours[metric] == theirs[metric], metric


def test_a_step_budget_is_exact_and_cuts_the_last_episode():
    log = TabularLearner().run(cliff_env(), None, seed=0, steps=230, max_steps=100)
    assert sum(log["steps"]) == 230
    assert log["steps"][-1] <= 100
    assert len({len(v) for v in log.values()}) == 1


def test_a_step_budget_continues_one_learner():
    """The step budget runs episodes one by one but trains one agent: its first episodes
    equal those of an episode budget."""
    by_steps = TabularLearner().run(cliff_env(), None, seed=2, steps=400, max_steps=100)
    by_episodes = TabularLearner().run(cliff_env(), None, seed=2, episodes=4, max_steps=100)
    assert by_steps["reward"][:4] == by_episodes["reward"]


def test_random_learner_shielded_never_falls():
    free = RandomLearner().run(cliff_env(), None, seed=1, steps=500, max_steps=100)
    safe = RandomLearner().run(cliff_env(), cliff_shield(), seed=1, steps=500, max_steps=100)
    assert sum(free["unsafe"]) > 10  # a random walk falls often
    assert sum(safe["unsafe"]) == 0
    assert sum(safe["overrides"]) > 0
    again = RandomLearner().run(cliff_env(), None, seed=1, steps=500, max_steps=100)
    assert again["reward"] == free["reward"]


def test_random_learner_any_observation_space():
    import gymnasium as gym

    log = RandomLearner().run(gym.make("CartPole-v1"), None, seed=0, episodes=2)
    assert len(log["reward"]) == 2 and np.all(np.array(log["reward"]) > 0)


@pytest.mark.parametrize("episodes, steps", [(None, None), (3, 10), (0, None), (None, 1.5)])
def test_a_budget_is_one_of_episodes_and_steps(episodes, steps):
    with pytest.raises(InvalidInputError):
        check_budget(episodes, steps)
