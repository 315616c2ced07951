"""The tabular agents of :mod:`shieldkit.agents`: the paper's hyper-parameters, the
SARSA and Q-learning updates against steps computed by hand, the epsilon schedule,
epsilon-greedy proposals under a mask, seeding, and the errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shieldkit.agents import AgentConfig, TabularAgent
from shieldkit.errors import InvalidInputError


def agent(n_states=3, n_actions=2, seed=0, **config):
    return TabularAgent(n_states, n_actions, AgentConfig(**config), seed=seed)


# --------------------------------------------------------------------------- the paper's
def test_defaults_are_the_papers():
    """Table II: SARSA, gamma 0.99, alpha 0.1, epsilon 1.0 decayed x0.995 per episode
    down to 0.01."""
    assert AgentConfig().as_dict() == {"algorithm": "sarsa", "gamma": 0.99, "alpha": 0.1,
                                       "epsilon_start": 1.0, "epsilon_decay": 0.995,
                                       "epsilon_min": 0.01}
    fresh = TabularAgent(48, 4)
    assert fresh.config == AgentConfig() and fresh.epsilon == 1.0
    assert fresh.q.shape == (48, 4) and not fresh.q.any()


def test_epsilon_decays_per_episode_to_the_papers_floor():
    """0.995 ** k until it would go below 0.01: after 918 episodes (0.995 ** 918 is
    0.01003), then 0.01 for ever."""
    learner = TabularAgent(1, 2, seed=0)
    epsilons = [learner.epsilon]
    for _ in range(1000):
        learner.end_episode()
        epsilons.append(learner.epsilon)
    assert epsilons[:3] == [1.0, 0.995, 0.995 * 0.995]
    for k in (10, 100, 918):
        assert epsilons[k] == pytest.approx(0.995 ** k, rel=1e-12)
    assert epsilons[918] > 0.01
    assert epsilons[919:] == [0.01] * 82


def test_epsilon_schedule_follows_the_config():
    learner = agent(1, 2, epsilon_start=0.8, epsilon_decay=0.5, epsilon_min=0.1)
    seen = [learner.epsilon]
    for _ in range(5):
        learner.end_episode()
        seen.append(learner.epsilon)
    assert seen == [0.8, 0.4, 0.2, 0.1, 0.1, 0.1]


def test_proposals_do_not_decay_epsilon():
    learner = agent(1, 2)
    for _ in range(50):
        learner.propose(0)
    assert learner.epsilon == 1.0


# --------------------------------------------------------------------------- updates
def test_sarsa_update_by_hand():
    """Q(s, a) += alpha (r + gamma Q(s', a') - Q(s, a)), with the paper's alpha 0.1 and
    gamma 0.99; a terminated step does not bootstrap, a truncated one does."""
    learner = agent(3, 2)
    learner.q[0, 1], learner.q[1] = 0.5, [2.0, 7.0]
    learner.update(0, 1, reward=-1.0, next_state=1, next_action=0, terminated=False)
    assert learner.q[0, 1] == pytest.approx(0.5 + 0.1 * (-1.0 + 0.99 * 2.0 - 0.5), abs=1e-15)
    assert learner.q[0, 1] == pytest.approx(0.548, abs=1e-15)  # Q(s', a'), not max = 7
    learner.update(0, 1, reward=5.0, next_state=1, next_action=1, terminated=True)
    assert learner.q[0, 1] == pytest.approx(0.548 + 0.1 * (5.0 - 0.548), abs=1e-15)
    learner.update(0, 1, reward=5.0, next_state=1, next_action=None, terminated=True)
    assert learner.q[0, 1] == pytest.approx(0.9932 + 0.1 * (5.0 - 0.9932), abs=1e-15)
    assert learner.q[0, 0] == 0.0 and learner.q[1].tolist() == [2.0, 7.0]  # only (s, a)
    assert not learner.q[2].any()


def test_q_learning_update_by_hand():
    """Q(s, a) += alpha (r + gamma max_a' Q(s', a') - Q(s, a)), the max over the
    available next actions; the next action taken does not matter."""
    learner = agent(2, 3, algorithm="q-learning")
    learner.q[1] = [1.0, 7.0, 3.0]
    learner.update(0, 0, 1.0, 1, 0, False)
    assert learner.q[0, 0] == pytest.approx(0.1 * (1.0 + 0.99 * 7.0), abs=1e-15)
    learner.update(0, 2, 1.0, 1, None, False, next_mask=np.array([True, False, True]))
    assert learner.q[0, 2] == pytest.approx(0.1 * (1.0 + 0.99 * 3.0), abs=1e-15)
    learner.update(0, 1, 1.0, 1, None, True)
    assert learner.q[0, 1] == pytest.approx(0.1, abs=1e-15)
    assert learner.q[1].tolist() == [1.0, 7.0, 3.0]


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(q=arrays(np.float64, (2, 3), elements=st.floats(-100.0, 100.0)),
       reward=st.floats(-10.0, 10.0), next_action=st.integers(0, 2),
       terminated=st.booleans(), algorithm=st.sampled_from(["sarsa", "q-learning"]),
       alpha=st.sampled_from([0.0, 0.1, 0.5, 1.0]), gamma=st.sampled_from([0.0, 0.9, 0.99]))
def test_updates_move_q_towards_the_target(q, reward, next_action, terminated, algorithm,
                                           alpha, gamma):
    learner = agent(2, 3, algorithm=algorithm, alpha=alpha, gamma=gamma)
    learner.q[:] = q
    learner.update(0, 1, reward, 1, next_action, terminated)
    bootstrap = q[1, next_action] if algorithm == "sarsa" else q[1].max()
    target = reward if terminated else reward + gamma * bootstrap
    assert learner.q[0, 1] == pytest.approx(q[0, 1] + alpha * (target - q[0, 1]),
                                            rel=1e-12, abs=1e-12)
    untouched = np.ones((2, 3), bool)
    untouched[0, 1] = False
    assert (learner.q[untouched] == q[untouched]).all()


# --------------------------------------------------------------------------- proposals
def test_greedy_takes_the_best_available_action():
    learner = agent(1, 4)
    learner.q[0] = [9.0, 1.0, 9.5, 2.0]
    assert learner.greedy(0) == 2
    assert learner.greedy(0, np.array([True, True, False, True])) == 0
    assert learner.greedy(0, np.array([False, True, False, True])) == 3
    learner.epsilon = 0.0
    assert {learner.propose(0, np.array([False, True, False, True])) for _ in range(20)} == {3}


def test_greedy_breaks_ties_at_random_among_the_available():
    learner = agent(1, 4, seed=3)
    assert {learner.greedy(0) for _ in range(200)} == {0, 1, 2, 3}  # untrained: all tie
    learner.q[0] = [1.0, 0.0, 1.0, 1.0]
    mask = np.array([True, True, True, False])
    assert {learner.greedy(0, mask) for _ in range(200)} == {0, 2}


def test_exploration_proposes_only_available_actions():
    learner = agent(1, 4, seed=1)
    mask = np.array([False, True, False, True])
    learner.q[0] = [5.0, 0.0, 5.0, 0.0]  # the masked actions would be greedy
    assert {learner.propose(0, mask) for _ in range(200)} == {1, 3}


def test_preferences_are_the_q_row_the_best_fallback_reads():
    learner = agent(2, 3)
    learner.q[1] = [0.5, -1.0, 2.0]
    assert learner.preferences(1).tolist() == [0.5, -1.0, 2.0]
    learner.update(1, 0, 1.0, 0, 0, True)
    assert learner.preferences(1).tolist() == learner.q[1].tolist()


# --------------------------------------------------------------------------- seeding
def test_proposals_are_floor_u_times_n_of_the_seeds_uniform_draws():
    """Same seed, same numbers: a proposal draws u from ``default_rng(seed).random()``;
    if u < epsilon it explores with ``floor(u' * n_available)`` of the next draw, else it
    is greedy (a tie draws once more)."""
    epsilon, n = 0.4, 4
    learner = agent(1, n, seed=5)
    learner.epsilon = epsilon
    learner.q[0] = [0.0, 0.0, 3.0, 0.0]  # one greedy action: no tie draw
    mask = np.array([True, False, True, True])
    draws = iter(np.random.default_rng(5).random(400).tolist())
    expected = []
    for _ in range(100):
        if next(draws) < epsilon:
            expected.append([0, 2, 3][int(next(draws) * 3)])
        else:
            expected.append(2)
    assert [learner.propose(0, mask) for _ in range(100)] == expected
    assert 2 < expected.count(0) and 2 < expected.count(3)  # the reference explores


def run(learner: TabularAgent, steps: int = 300) -> list[int]:
    """A fixed made-up chain of 5 states: proposals and updates, then the episode's end."""
    actions, state = [], 0
    action = learner.propose(state)
    for t in range(steps):
        next_state = (state + action + 1) % 5
        next_action = learner.propose(next_state)
        learner.update(state, action, float(next_state == 4), next_state, next_action,
                       terminated=t % 50 == 49)
        if t % 50 == 49:
            learner.end_episode()
        actions.append(action)
        state, action = next_state, next_action
    return actions


@pytest.mark.parametrize("algorithm", ["sarsa", "q-learning"])
def test_same_seed_same_numbers(algorithm):
    first, second = agent(5, 3, seed=11, algorithm=algorithm), agent(5, 3, seed=11,
                                                                     algorithm=algorithm)
    assert run(first) == run(second)
    assert first.q.tobytes() == second.q.tobytes() and first.epsilon == second.epsilon
    other = agent(5, 3, seed=12, algorithm=algorithm)
    assert run(other) != run(agent(5, 3, seed=11, algorithm=algorithm))


def test_a_generator_seed_is_used_as_given():
    shared = np.random.default_rng(4)
    learner = TabularAgent(5, 3, seed=shared)
    assert learner.rng is shared
    assert run(learner) == run(TabularAgent(5, 3, seed=np.random.default_rng(4)))


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize(("kwargs", "message"), [
    ({"algorithm": "dqn"}, r"algorithm == 'dqn', must be one of \('sarsa', 'q-learning'\)"),
    ({"alpha": 1.5}, r"alpha == 1\.5, must be in \[0, 1\]"),
    ({"gamma": -0.1}, r"gamma == -0\.1, must be in \[0, 1\]"),
    ({"gamma": True}, r"gamma == True, must be a real number in \[0, 1\]"),
    ({"epsilon_decay": "0.9"}, r"epsilon_decay == '0\.9', must be a real number"),
    ({"epsilon_start": 0.2, "epsilon_min": 0.5},
     r"epsilon_min == 0\.5, must be <= epsilon_start == 0\.2"),
])
def test_config_names_a_bad_value(kwargs, message):
    with pytest.raises(InvalidInputError, match=message):
        AgentConfig(**kwargs)


def test_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        AgentConfig().alpha = 0.5  # type: ignore[misc]


@pytest.mark.parametrize(("args", "message"), [
    ((0, 4), r"n_states == 0, must be >= 1"), ((4, 0), r"n_actions == 0, must be >= 1"),
    ((True, 4), r"n_states == True, must be an int"),
    ((4, 2.0), r"n_actions == 2\.0, must be an int"),
])
def test_agent_names_a_bad_size(args, message):
    with pytest.raises(InvalidInputError, match=message):
        TabularAgent(*args)


def test_sarsa_needs_the_next_action_unless_the_step_terminated():
    learner = agent(2, 2)
    with pytest.raises(InvalidInputError, match="next_action is None on a step that did "
                                                "not terminate; SARSA bootstraps"):
        learner.update(0, 0, 1.0, 1, None, terminated=False)
    assert not learner.q.any()  # nothing written


@pytest.mark.parametrize("seed", [-1, "x"])
def test_agent_names_a_bad_seed(seed):
    with pytest.raises(InvalidInputError, match=r"seed == .*, must be (None, )?an int >= 0"):
        TabularAgent(2, 2, seed=seed)


def test_an_all_false_mask_is_named():
    learner = agent(1, 3)
    with pytest.raises(InvalidInputError, match="mask"):
        learner.propose(0, np.zeros(3, dtype=bool))
