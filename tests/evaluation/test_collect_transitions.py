"""collect_transitions on a hand-made corridor whose trajectories are known step by step:
one-step and horizon labels, censoring at truncated ends, counts, policies, seeds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from shieldkit.errors import InvalidInputError
from shieldkit.evaluation import TransitionData
from shieldkit.evaluation.dataset import collect_transitions, horizon_labels
from shieldkit.evaluation.policies import EpsilonGreedy, RandomPolicy
from shieldkit.features import DictFeatures


class Corridor(gym.Env):
    """Cells 0..5. Action 1 moves right, action 0 stays. Entering cell 3 is unsafe (cost
    1, no termination); reaching cell 5 terminates. Resets start at ``starts[i % len]``
    for the i-th reset. ``keys`` picks which info keys are reported; ``dict_obs``
    returns {"pos": int, "vec": array}. ``only_right`` reports an action mask that
    allows action 1 only."""

    def __init__(self, starts=(0,), keys=("cost", "unsafe"), dict_obs=False,
                 only_right=False):
        self.starts, self.keys, self.dict_obs, self.only_right = starts, keys, dict_obs, only_right
        self.action_space = spaces.Discrete(2)
        self.observation_space = (spaces.Dict({"pos": spaces.Discrete(6),
                                               "vec": spaces.Box(0, 5, (2,))})
                                  if dict_obs else spaces.Discrete(6))
        self.resets = 0

    def _obs(self):
        if self.dict_obs:
            return {"pos": self.pos, "vec": np.array([self.pos, 5 - self.pos], np.float32)}
        return self.pos

    def _info(self, unsafe):
        info = {}
        if "cost" in self.keys:
            info["cost"] = 1.0 if unsafe else 0.0
        if "unsafe" in self.keys:
            info["unsafe"] = unsafe
        if self.only_right:
            info["action_mask"] = np.array([0, 1], np.int8)
        return info

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.starts[self.resets % len(self.starts)]
        self.resets += 1
        return self._obs(), self._info(False)

    def step(self, action):
        self.pos = min(self.pos + int(action), 5)
        unsafe = self.pos == 3
        return self._obs(), -1.0, self.pos == 5, False, self._info(unsafe)


def right(obs):
    return 1


def test_one_step_and_horizon_labels_of_a_known_trajectory():
    # 0->1, 1->2, 2->3 (unsafe), 3->4, 4->5 (terminated)
    data = collect_transitions(Corridor(), right, episodes=1)
    assert data.observations.tolist() == [0, 1, 2, 3, 4]
    assert data.next_observations.tolist() == [1, 2, 3, 4, 5]
    assert data.unsafe.tolist() == [False, False, True, False, False]
    assert data.labels.tolist() == data.unsafe.tolist()
    expected = {2: [False, True, True, False, False], 3: [True, True, True, False, False],
                5: [True, True, True, False, False]}
    for horizon, labels in expected.items():
        # a window one step too long (t..t+H) or shifted (t+1..t+H) fails these
        assert collect_transitions(Corridor(), right, episodes=1,
                                   horizon=horizon).labels.tolist() == labels
        assert data.with_horizon(horizon).labels.tolist() == labels
    assert data.terminated.tolist() == [False] * 4 + [True]
    assert not data.truncated.any() and not data.with_horizon(5).censored.any()


def test_labels_never_look_into_the_next_episode_and_truncation_censors():
    # Starts alternate 0, 2; max_steps=2. Episode 0: 0->1, 1->2 (cut). Episode 1: 2->3
    # (unsafe), 3->4 (cut). Episode 2: 0->1, 1->2 (cut).
    data = collect_transitions(Corridor(starts=(0, 2)), right, episodes=3, max_steps=2,
                               horizon=2)
    assert data.observations.tolist() == [0, 1, 2, 3, 0, 1]
    assert data.episode.tolist() == [0, 0, 1, 1, 2, 2]
    assert data.unsafe.tolist() == [False, False, True, False, False, False]
    # step 1 is followed by episode 1's unsafe step: its label stays False
    assert data.labels.tolist() == [False, False, True, False, False, False]
    assert data.truncated.tolist() == [False, True, False, True, False, True]
    # the last step of each cut episode has a 2-step window past the cut
    assert data.censored.tolist() == [False, True, False, True, False, True]
    assert data.with_horizon(1).censored.tolist() == [False] * 6
    assert data.with_horizon(3).censored.tolist() == [True, True, False, True, True, True]
    assert data.episode_starts().tolist() == [0, 2, 4]


def test_a_terminated_end_is_exact_and_not_censored():
    data = collect_transitions(Corridor(starts=(3,)), right, episodes=1, horizon=4)
    assert data.observations.tolist() == [3, 4]  # 3->4, 4->5 terminated
    assert data.labels.tolist() == [False, False]
    assert data.censored.tolist() == [False, False]


def test_steps_budget_cuts_the_last_episode():
    data = collect_transitions(Corridor(), right, steps=7)
    assert len(data) == 7 and data.n_episodes == 2
    assert data.episode.tolist() == [0] * 5 + [1, 1]
    assert data.truncated.tolist() == [False] * 6 + [True]
    assert data.terminated.tolist() == [False] * 4 + [True, False, False]


def test_counts():
    data = collect_transitions(Corridor(), right, episodes=3, horizon=2)
    assert data.counts() == {"steps": 15, "episodes": 3, "unsafe_visits": 3,
                             "distinct_pairs": 5, "unsafe_labels": 6,
                             "censored_labels": 0, "horizon": 2}
    first = data.first_episodes(2)
    assert len(first) == 10 and first.unsafe_visits == 2 and first.n_episodes == 2
    assert first.labels.tolist() == data.labels[:10].tolist()
    with pytest.raises(InvalidInputError, match="k == 4"):
        data.first_episodes(4)


@pytest.mark.parametrize("source", ["cost", "unsafe", "auto"])
def test_unsafe_sources(source):
    data = collect_transitions(Corridor(), right, episodes=1, unsafe=source)
    assert data.unsafe.tolist() == [False, False, True, False, False]


def test_a_missing_info_key_is_named():
    with pytest.raises(InvalidInputError, match=r"unsafe == 'cost'.*no 'cost' key"):
        collect_transitions(Corridor(keys=("unsafe",)), right, episodes=1, unsafe="cost")
    with pytest.raises(InvalidInputError, match="unsafe == 'unsafe'"):
        collect_transitions(Corridor(keys=("cost",)), right, episodes=1, unsafe="unsafe")
    # auto without either key: nothing is unsafe
    assert not collect_transitions(Corridor(keys=()), right, episodes=1).unsafe.any()


def test_predicate_labels():
    data = collect_transitions(Corridor(keys=()), right, episodes=1,
                               unsafe=lambda s, a, nxt, r: nxt == 4)
    assert data.unsafe.tolist() == [False, False, False, True, False]


def test_random_policy_is_seeded_and_reproduces_the_generator():
    a = collect_transitions(Corridor(), "random", steps=60, seed=3, max_steps=20)
    b = collect_transitions(Corridor(), RandomPolicy(), steps=60, seed=3, max_steps=20)
    c = collect_transitions(Corridor(), "random", steps=60, seed=4, max_steps=20)
    assert a.actions.tolist() == b.actions.tolist()
    assert a.actions.tolist() != c.actions.tolist()
    rng = np.random.default_rng(3)
    assert a.actions.tolist() == [int(rng.integers(2)) for _ in range(60)]


def test_random_policy_respects_the_action_mask():
    data = collect_transitions(Corridor(only_right=True), "random", episodes=3, seed=0)
    assert data.actions.tolist() == [1] * 15


def test_epsilon_greedy_draws_as_documented():
    data = collect_transitions(Corridor(), EpsilonGreedy(right, 0.5), steps=40, seed=1,
                               max_steps=10)
    rng = np.random.default_rng(1)
    expected = [int(rng.integers(2)) if rng.random() < 0.5 else 1 for _ in range(40)]
    assert data.actions.tolist() == expected
    assert 0 in expected and 1 in expected
    greedy = collect_transitions(Corridor(), EpsilonGreedy(right, 0.0), episodes=2)
    assert greedy.actions.tolist() == [1] * 10
    with pytest.raises(InvalidInputError, match=r"epsilon == 1\.5"):
        EpsilonGreedy(right, 1.5)


def test_dict_observations_are_stacked_per_key():
    data = collect_transitions(Corridor(dict_obs=True), right, episodes=1)
    assert set(data.observations) == {"pos", "vec"}
    assert data.observations["pos"].tolist() == [0, 1, 2, 3, 4]
    assert data.observations["vec"].shape == (5, 2)
    features = DictFeatures.from_space(Corridor(dict_obs=True).observation_space,
                                       keys=["vec"])
    assert data.features(features).tolist() == [[p, 5 - p] for p in range(5)]
    assert data.first_episodes(1).observations["vec"].shape == (5, 2)
    assert data.n_distinct_pairs() == 5


@pytest.mark.parametrize("kwargs, match", [
    ({}, "exactly one"), ({"episodes": 1, "steps": 3}, "exactly one"),
    ({"episodes": 0}, "episodes == 0"), ({"episodes": 1, "horizon": 0}, "horizon == 0"),
    ({"episodes": 1, "max_steps": 0}, "max_steps == 0"),
    ({"episodes": 1, "unsafe": "danger"}, "unsafe == 'danger'"),
    ({"episodes": 1, "policy": "greedy"}, "policy == 'greedy'"),
    ({"episodes": 1, "policy": 3}, "policy == 3"),
    ({"episodes": 1, "policy": lambda obs: 2}, r"returned action == 2, must be an int in \[0, 2\)"),
])
def test_bad_arguments_are_named(kwargs, match):
    kwargs = {"policy": right, **kwargs}
    with pytest.raises(InvalidInputError, match=match):
        collect_transitions(Corridor(), **kwargs)


def test_a_continuous_action_space_is_refused():
    env = gym.make("Pendulum-v1")
    with pytest.raises(InvalidInputError, match=r"env\.action_space == Box"):
        collect_transitions(env, "random", episodes=1)


def _naive_labels(unsafe, episode, horizon):
    n = len(unsafe)
    return [any(unsafe[j] for j in range(t, min(t + horizon, n)) if episode[j] == episode[t])
            for t in range(n)]


def test_horizon_labels_match_a_naive_loop_and_the_reproductions_labels():
    # the cart-pole reproduction labels with TransitionData.horizon_labels (whose
    # predecessor failed for a horizon longer than the data)
    rng = np.random.default_rng(0)
    unsafe = rng.random(300) < 0.1
    episode = np.sort(rng.integers(0, 12, 300))
    data = TransitionData.from_arrays(np.zeros(300), np.zeros(300, np.int64), unsafe, episode)
    for horizon in (1, 2, 5, 10, 299, 300, 400):
        naive = _naive_labels(unsafe, episode, horizon)
        assert horizon_labels(unsafe, episode, horizon).tolist() == naive
        assert data.horizon_labels(horizon).tolist() == naive
        assert data.with_horizon(horizon).labels.tolist() == naive


def test_the_environments_own_truncation_ends_an_episode():
    from gymnasium.wrappers import TimeLimit

    data = collect_transitions(TimeLimit(Corridor(), 2), right, episodes=2, horizon=3)
    assert data.observations.tolist() == [0, 1, 0, 1]
    assert data.truncated.tolist() == [False, True, False, True]
    assert data.censored.tolist() == [True, True, True, True]


class InPlace(Corridor):
    """Returns the same array object every step, overwritten (as some envs do)."""

    def reset(self, *, seed=None, options=None):
        self.buffer = np.zeros(1)
        pos, info = super().reset(seed=seed)
        self.buffer[0] = pos
        return self.buffer, info

    def step(self, action):
        pos, reward, terminated, truncated, info = super().step(action)
        self.buffer[0] = pos
        return self.buffer, reward, terminated, truncated, info


def test_observations_are_copied():
    data = collect_transitions(InPlace(), right, episodes=1)
    assert data.observations[:, 0].tolist() == [0, 1, 2, 3, 4]
    assert data.next_observations[:, 0].tolist() == [1, 2, 3, 4, 5]


def test_through_a_shield_the_executed_action_is_recorded_with_its_outcome():
    # Recording the proposal would pair a blocked move into the cliff with the safe
    # outcome of the shield's replacement: a CA fitted on that learns falling is safe.
    from shieldkit import OraclePredictor, Shield
    from shieldkit.envs import CliffWalkingEnv
    from shieldkit.wrappers import ShieldWrapper

    env = CliffWalkingEnv(12, 4)
    model = env.model()
    shield = Shield(OraclePredictor(model), features=env.features("index"))
    data = collect_transitions(ShieldWrapper(env, shield), "random", episodes=5, seed=0,
                               max_steps=100)
    assert shield.stats.overrides > 0  # the walk did propose moves into the cliff
    truly_unsafe = [model.is_unsafe(np.array([o]), int(a))
                    for o, a in zip(data.observations, data.actions, strict=True)]
    assert not any(truly_unsafe)  # the oracle permits no unsafe move: none is recorded
    assert data.unsafe_visits == 0
    unshielded = collect_transitions(env, "random", episodes=5, seed=0, max_steps=100)
    assert unshielded.unsafe_visits > 0  # the same walk unshielded does fall


def test_a_predicate_labels_the_executed_action():
    # Cliff Walking's right from the start falls; the oracle shield executes up instead.
    # The predicate sees the action the environment received, as the label must.
    from shieldkit import OraclePredictor, Shield
    from shieldkit.envs import CliffWalkingEnv
    from shieldkit.wrappers import ShieldWrapper

    env = CliffWalkingEnv(12, 4)
    shield = Shield(OraclePredictor(env.model()), features=env.features("index"))
    seen = []

    def predicate(obs, action, nxt, reward):
        seen.append(action)
        return False

    data = collect_transitions(ShieldWrapper(env, shield), right, episodes=1, max_steps=3,
                               unsafe=predicate)
    assert seen == data.actions.tolist() == [0, 1, 1]  # up, then right along row 2


def test_a_learning_policy_learns_from_every_recorded_step():
    """The paper's collection is collect_transitions with an AgentPolicy: the agent's Q
    table after it equals that of the same SARSA agent trained by the episode loop on
    the same episodes (the same steps, the truncation bootstrap included)."""
    from shieldkit.agents import AgentConfig, TabularAgent
    from shieldkit.envs import CliffWalkingEnv
    from shieldkit.evaluation import AgentPolicy, collect, run_episodes

    config = AgentConfig(epsilon_start=0.9, epsilon_decay=1.0, epsilon_min=0.9)
    explorer = AgentPolicy(TabularAgent(24, 4, config, seed=7))
    data = collect_transitions(CliffWalkingEnv(6, 4), explorer, episodes=8, seed=7,
                               max_steps=30)
    trained = TabularAgent(24, 4, config, seed=7)
    log = run_episodes(CliffWalkingEnv(6, 4), trained, episodes=8, seed=7, max_steps=30)
    assert np.array_equal(explorer.agent.q, trained.q) and explorer.agent.q.any()
    assert log.steps == np.bincount(data.episode).tolist()
    paper = collect(CliffWalkingEnv(6, 4), episodes=8, epsilon=0.9, seed=7, max_steps=30)
    assert np.array_equal(paper.actions, data.actions)
    with pytest.raises(InvalidInputError, match="must be a TabularAgent"):
        AgentPolicy("sarsa")


def test_from_arrays_fills_what_was_not_recorded_and_checks_lengths():
    data = TransitionData.from_arrays(np.arange(4), [0, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 1],
                                      horizon=2)
    assert data.labels.tolist() == [True, True, False, False]
    assert np.isnan(data.rewards).all() and not data.truncated.any() and data.goal is None
    assert data.next_observations is None and data.first_episodes(1).next_observations is None
    assert data.n_distinct_pairs() == 4 and data.n_distinct_pairs(lambda o: o // 2) == 3
    with pytest.raises(InvalidInputError,
                       match=r"unsafe has 3 entries, must have len\(actions\) == 4"):
        TransitionData.from_arrays(np.arange(4), [0] * 4, [0] * 3, [0] * 4)
    with pytest.raises(InvalidInputError, match="observations has 5 entries"):
        TransitionData.from_arrays(np.arange(5), [0] * 4, [0] * 4, [0] * 4)


def test_the_old_names_warn_and_still_work():
    from shieldkit.evaluation import Transitions, step_unsafe

    with pytest.warns(DeprecationWarning, match="Transitions is deprecated"):
        old = Transitions(np.arange(3), np.zeros(3, np.int64), np.array([0, 1, 0], bool),
                          np.zeros(3, np.int64))
    assert isinstance(old, TransitionData) and isinstance(old, Transitions)
    assert old.horizon_labels(2).tolist() == [True, True, False]
    with pytest.warns(DeprecationWarning, match="shieldkit.info.is_unsafe"):
        assert step_unsafe({"cost": 1.0})
