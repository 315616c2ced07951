"""Stable-Baselines3 adapters on tiny Cliff Walking runs: shielded runs never fall, the
fallback executes the learner's own best permitted action, same seed same numbers."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

from shieldkit.errors import InvalidInputError
from shieldkit.evaluation import METRICS
from shieldkit.learners import make_learner, sb3
from shieldkit.learners.recorder import TimedShieldWrapper
from tests._support.learners import cliff_env, cliff_shield

#: Small enough for a few hundred steps to train at all.
PARAMS = {"dqn": {"learning_starts": 50, "buffer_size": 1000},
          "ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 2},
          "a2c": {"n_steps": 8},
          "maskable-ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 2}}
STEPS = 300


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_shielded_runs_never_fall_and_unshielded_runs_do(name):
    learner = make_learner(name, **PARAMS[name])
    free = learner.run(cliff_env(), None, seed=3, steps=STEPS, max_steps=100)
    safe = learner.run(cliff_env(), cliff_shield(), seed=3, steps=STEPS, max_steps=100)
    for log in (free, safe):
        assert set(log) == set(METRICS)
        assert sum(log["steps"]) == STEPS  # the budget is exact, the last episode cut
        assert len({len(v) for v in log.values()}) == 1
    assert sum(free["unsafe"]) > 0
    assert sum(safe["unsafe"]) == 0
    assert sum(free["overrides"]) == 0 and sum(free["gate_us"]) == 0
    assert all(g > 0 for g in safe["gate_us"])
    if name == "maskable-ppo":  # preemptive: it only proposes permitted actions
        assert sum(safe["overrides"]) == 0
    else:
        assert sum(safe["overrides"]) > 0


@pytest.mark.parametrize("name", ["dqn", "ppo"])
def test_same_seed_same_numbers(name):
    learner = make_learner(name, **PARAMS[name])
    runs = [learner.run(cliff_env(), cliff_shield(), seed=s, steps=200, max_steps=50)
            for s in (5, 5, 6)]
    assert _equal_but_time(runs[0], runs[1])  # gate_us is wall time
    assert not _equal_but_time(runs[0], runs[2])


def _equal_but_time(a, b):
    return all(a[m] == b[m] for m in METRICS if m != "gate_us")


class RecordingWrapper(TimedShieldWrapper):
    """Keeps every gate's decision and the preferences the wrapper asked for."""

    def __init__(self, env, shield, *, preferences=None):
        self.asked = []
        self.gated = []

        def recorded(observation):
            values = preferences(observation)
            self.asked.append(values)
            return values

        super().__init__(env, shield, preferences=None if preferences is None else recorded)
        RecordingWrapper.last = self

    def _gate(self, obs, action):
        before = len(self.asked)
        decision = super()._gate(obs, action)
        self.gated.append((decision, self.asked[-1] if len(self.asked) > before else None))
        return decision


@pytest.mark.parametrize("name", ["dqn", "ppo", "a2c"])
def test_the_fallback_executes_the_learners_best_permitted_action(name, monkeypatch):
    """Fails if the model's preferences were ignored: with the oracle's 0/1 risks, the
    fallback without preferences takes the first least-risky action instead."""
    monkeypatch.setattr(sb3, "TimedShieldWrapper", RecordingWrapper)
    make_learner(name, **PARAMS[name]).run(cliff_env(), cliff_shield(), seed=1, steps=STEPS,
                                           max_steps=100)
    overridden = [(d, p) for d, p in RecordingWrapper.last.gated if d.overridden]
    assert len(overridden) > 20
    assert all(p is not None for _, p in overridden)  # asked for every blocked proposal
    for decision, prefs in overridden:
        best = np.flatnonzero(decision.permitted)[np.argmax(prefs[decision.permitted])]
        assert decision.action == best
    # the preferences are the learner's own (they vary), not a constant
    assert len({tuple(np.round(p, 6)) for _, p in overridden}) > 1
    # and it matters: the first permitted action is not always the best one
    assert any(d.action != np.flatnonzero(d.permitted)[0] for d, _ in overridden)
    # a permitted proposal never pays for a forward pass
    assert len(RecordingWrapper.last.asked) < len(RecordingWrapper.last.gated)


def test_preferences_off_leaves_the_fallback_without_them(monkeypatch):
    monkeypatch.setattr(sb3, "TimedShieldWrapper", RecordingWrapper)
    make_learner("dqn", preferences=False, **PARAMS["dqn"]).run(
        cliff_env(), cliff_shield(), seed=1, steps=100, max_steps=100)
    assert RecordingWrapper.last.asked == []


def test_an_episode_budget_stops_after_that_many_episodes():
    log = make_learner("ppo", **PARAMS["ppo"]).run(cliff_env(), cliff_shield(), seed=0,
                                                   episodes=3, max_steps=20)
    assert len(log["steps"]) == 3 and log["steps"] == [20, 20, 20]


def test_an_episode_budget_without_an_episode_limit_is_refused():
    with pytest.raises(InvalidInputError, match="max_steps"):
        make_learner("dqn").run(cliff_env(), None, seed=0, episodes=3)


def test_a_shielded_continuous_action_space_is_refused():
    import gymnasium as gym

    with pytest.raises(InvalidInputError, match="Discrete action space"):
        make_learner("ppo").run(gym.make("Pendulum-v1"), cliff_shield(), seed=0, steps=10)


def test_unknown_algorithm_parameters_are_named():
    with pytest.raises(InvalidInputError, match="n_stepz"):
        make_learner("ppo", n_stepz=3)
    with pytest.raises(InvalidInputError, match="seed"):
        make_learner("dqn", seed=3)  # the run's seed is the comparison's


def test_torch_threads_are_restored():
    import torch

    before = torch.get_num_threads()
    make_learner("a2c", threads=1, **PARAMS["a2c"]).run(cliff_env(), None, seed=0, steps=20)
    assert torch.get_num_threads() == before


def _recording_algorithm(monkeypatch, name):
    """Patch the algorithm class with one that keeps what it stores: DQN's replay buffer
    (read after the run), PPO/A2C's rollout buffers at every update (public methods
    only: ``learn`` and ``train``; no ``__init__``, whose signature names the
    parameters)."""
    base = sb3.algorithm_class(name)

    class Keeping(base):
        built: ClassVar[list] = []

        def learn(self, *args, **kwargs):
            Keeping.built.append(self)
            self.rollouts = []
            return super().learn(*args, **kwargs)

        def train(self, *args, **kwargs):
            if hasattr(self, "rollout_buffer"):
                import torch

                buffer = self.rollout_buffer
                obs = torch.as_tensor(buffer.observations)
                actions = buffer.actions.reshape(-1)
                with torch.no_grad():
                    now = self.policy.get_distribution(self.policy.obs_to_tensor(
                        obs.numpy().reshape(-1))[0]).log_prob(torch.as_tensor(actions))
                self.rollouts.append((actions.copy(), buffer.log_probs.reshape(-1).copy(),
                                      now.numpy()))
            super().train(*args, **kwargs)

    monkeypatch.setattr(sb3, "algorithm_class", lambda _: Keeping)
    monkeypatch.setattr(sb3, "TimedShieldWrapper", RecordingWrapper)
    return Keeping


@pytest.mark.parametrize("learn_from", ["executed", "proposed"])
def test_dqn_stores_the_executed_action(monkeypatch, learn_from):
    Keeping = _recording_algorithm(monkeypatch, "dqn")
    make_learner("dqn", learn_from=learn_from, **PARAMS["dqn"]).run(
        cliff_env(), cliff_shield(), seed=1, steps=STEPS, max_steps=100)
    model, gated = Keeping.built[-1], RecordingWrapper.last.gated
    stored = model.replay_buffer.actions[:model.replay_buffer.pos].reshape(-1)
    executed = np.array([d.action for d, _ in gated])[:len(stored)]
    proposed = np.array([d.proposed for d, _ in gated])[:len(stored)]
    assert (executed != proposed).sum() > 20
    assert np.array_equal(stored, executed if learn_from == "executed" else proposed)
    # so a blocked action is never in the buffer when learning from the executed one
    shield = cliff_shield()
    observations = model.replay_buffer.observations[:len(stored)].reshape(-1)
    blocked = [not shield.action_mask(int(o))[a] for o, a in zip(observations, stored,
                                                                  strict=True)]
    assert (sum(blocked) == 0) == (learn_from == "executed")


@pytest.mark.parametrize(("name", "preferences"), [("ppo", True), ("a2c", True),
                                                   ("ppo", False)])
def test_on_policy_learners_store_executed_actions_with_their_log_probs(monkeypatch, name,
                                                                        preferences):
    """With preferences, the log-probabilities come from the rollout's own logits; without
    them (nothing cached), from a forward pass: the policy's either way."""
    Keeping = _recording_algorithm(monkeypatch, name)
    make_learner(name, preferences=preferences, **PARAMS[name]).run(
        cliff_env(), cliff_shield(), seed=1, steps=STEPS, max_steps=100)
    gated = RecordingWrapper.last.gated
    executed = np.array([d.action for d, _ in gated])
    rollouts = Keeping.built[-1].rollouts
    assert rollouts
    offset = 0
    for actions, stored, now in rollouts:
        assert np.array_equal(actions, executed[offset:offset + len(actions)])
        # the stored log-probabilities are the policy's, for the stored (executed) actions
        np.testing.assert_allclose(stored, now, rtol=1e-5, atol=1e-6)
        offset += len(actions)
    proposed = np.array([d.proposed for d, _ in gated])[:offset]
    assert (proposed != executed[:offset]).sum() > 10  # the shield changed stored steps


class CheckingWrapper(TimedShieldWrapper):
    """Compares every preference the source answers with a fresh forward pass."""

    def __init__(self, env, shield, *, preferences=None):
        import torch

        self.source, self.checked = preferences, 0

        def checked(observation):
            values = preferences(observation)
            policy = preferences.model.policy
            with torch.no_grad():
                tensor, _ = policy.obs_to_tensor(observation)
                fresh = (policy.q_net(tensor)[0] if preferences.algorithm == "dqn" else
                         policy.get_distribution(tensor).distribution.probs[0]).numpy()
            np.testing.assert_allclose(values, fresh, rtol=1e-5, atol=1e-7)
            self.checked += 1
            return values

        super().__init__(env, shield, preferences=checked)
        CheckingWrapper.last = self


@pytest.mark.parametrize("name", ["dqn", "ppo"])
def test_reused_preferences_equal_a_fresh_forward_pass(name, monkeypatch):
    monkeypatch.setattr(sb3, "TimedShieldWrapper", CheckingWrapper)
    make_learner(name, **PARAMS[name]).run(cliff_env(), cliff_shield(), seed=2, steps=STEPS,
                                           max_steps=100)
    source = CheckingWrapper.last.source
    assert CheckingWrapper.last.checked == source.reused + source.computed > 20
    assert source.reused > source.computed  # SB3's own forward pass serves most queries
