"""The wrapper asks for preferences only when a proposal is blocked, with the same
decisions; the recorder's per-episode metrics match the steps' infos."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingModel, GridFeatures
from shieldkit.learners import EpisodeRecorder, TimedShieldWrapper
from shieldkit.wrappers import ShieldWrapper
from tests._support.learners import cliff_env, cliff_shield


def _live_shield() -> Shield:
    return Shield(OraclePredictor(CliffWalkingModel(12, 4)), features=GridFeatures(12, 4, "index"),
                  precompute=False)


class Preferences:
    """A fixed, state-dependent preference per action; counts its calls."""

    def __init__(self):
        self.calls = 0
        self.table = np.random.default_rng(0).random((48, 4))

    def __call__(self, obs):
        self.calls += 1
        return self.table[int(obs)]


@pytest.mark.parametrize("make_shield", [cliff_shield, _live_shield], ids=["table", "live"])
def test_preferences_are_asked_only_for_blocked_proposals(make_shield):
    shield, prefs = make_shield(), Preferences()
    reference = copy.deepcopy(shield)
    env = ShieldWrapper(cliff_env(), shield, preferences=prefs)
    obs, info = env.reset(seed=0)
    rng = np.random.default_rng(1)
    blocked = 0
    for _ in range(400):
        action = int(rng.integers(4))
        mask = np.asarray(info["action_mask"], dtype=bool)
        expected = reference.decide(obs, action, preferences=prefs.table[obs], action_mask=mask)
        before = prefs.calls
        obs, _, terminated, truncated, info = env.step(action)
        decision = env.last_decision
        assert decision.action == expected.action and decision.proposed == action
        assert prefs.calls - before == int(decision.overridden)
        blocked += decision.overridden
        if terminated or truncated:
            obs, info = env.reset()
    assert blocked > 20
    assert shield.stats == reference.stats  # each step counted once


def test_a_fallback_without_preferences_never_asks():
    prefs = Preferences()
    env = ShieldWrapper(cliff_env(), cliff_shield(fallback="least-risky"), preferences=prefs)
    env.reset(seed=0)
    for _ in range(50):
        env.step(2)  # down: into the cliff from the start's neighbours
    assert prefs.calls == 0


def test_the_recorder_counts_what_the_steps_report():
    env = EpisodeRecorder(TimedShieldWrapper(cliff_env(), cliff_shield()))
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    episodes, unsafe, overrides, steps, total = [], 0, 0, 0, 0.0
    for _ in range(250):
        _, reward, terminated, truncated, info = env.step(int(rng.integers(4)))
        unsafe += info["unsafe"]
        total += reward
        overrides += info["shield"]["intervened"]
        steps += 1
        if terminated or truncated or steps == 60:  # cut episodes at 60 steps
            episodes.append((unsafe, overrides, steps, int(terminated), total))
            unsafe = overrides = steps = 0
            total = 0.0
            env.reset()
    env.flush()
    if steps:
        episodes.append((unsafe, overrides, steps, 0, total))
    log = env.as_dict()
    assert list(zip(log["unsafe"], log["overrides"], log["steps"], log["goal"],
                    log["reward"], strict=True)) == episodes
    assert all(g > 0 for g in log["gate_us"])
    assert env.total_steps == 250 == sum(log["steps"])


def test_unshielded_recorder_masks_come_from_the_env():
    env = EpisodeRecorder(cliff_env())
    _, info = env.reset(seed=0)
    assert np.array_equal(env.action_masks(), np.asarray(info["action_mask"], dtype=bool))
    env.step(0)
    assert env.log.overrides == [] and env.episodes == 0
