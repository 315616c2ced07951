"""Properties of what is learned from: collected labels and the Stable-Baselines3 adapter.

(a) *Horizon labels*: ``horizon_labels(unsafe, episode, H)[t]`` is True exactly when one
    of steps ``t .. t + H - 1`` of the same episode is unsafe (drawn label and episode
    arrays); and ``collect_transitions`` on Cliff Walking (drawn grid, seed, budget,
    time limit and horizon) records one-step labels that replaying its own actions from
    its own observations reproduces, horizon labels by that rule, the censored labels
    (False labels whose window runs past a truncated end) and ``with_horizon`` alike.
(b) *The SB3 adapter learns from the executed action*: a shielded DQN, PPO or A2C run
    (drawn seed, budget, fallback, preferences on or off) stores, for every step, the
    action the shield executed -- the action the environment itself received -- in
    DQN's replay buffer and in PPO's / A2C's rollout buffer, the latter with the
    policy's log-probability of that action.

Planted defects at the end: horizon labels whose window is one step too long, and an
adapter that stores the proposed action.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import shieldkit.evaluation.dataset as dataset_module
from properties._helpers import FAILS, no_shrink_settings, plant, record
from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.evaluation import collect_transitions

#: The library's own labelling, kept for the planted defect (which wraps it).
HORIZON_LABELS = dataset_module.horizon_labels


# --------------------------------------------------------------------------- (a) labels
def reference_labels(unsafe: np.ndarray, episode: np.ndarray, horizon: int) -> np.ndarray:
    """The rule, written as a loop: a step of the same episode within the window."""
    n = len(unsafe)
    return np.array([any(unsafe[j] and episode[j] == episode[t]
                         for j in range(t, min(t + horizon, n))) for t in range(n)],
                    dtype=bool)


def reference_censored(labels: np.ndarray, episode: np.ndarray, truncated: np.ndarray,
                       horizon: int) -> np.ndarray:
    """False labels whose window of ``horizon`` steps reaches past a truncated end."""
    n = len(labels)
    out = np.zeros(n, dtype=bool)
    for t in range(n):
        end = t
        while end + 1 < n and episode[end + 1] == episode[t]:
            end += 1
        out[t] = (not labels[t]) and bool(truncated[end]) and end - t + 1 < horizon
    return out


@st.composite
def labelled_episodes(draw: Any) -> tuple[np.ndarray, np.ndarray]:
    """One-step labels and contiguous episode indices (episodes of 1 step or more)."""
    n = draw(st.integers(0, 40))
    unsafe = draw(arrays(bool, n, elements=st.booleans(), fill=st.nothing()))
    starts = draw(arrays(bool, n, elements=st.booleans(), fill=st.nothing()))
    if n:
        starts[0] = True
    return unsafe, np.cumsum(starts) - 1


def _cliff_replay(env: CliffWalkingEnv, cell: int, action: int) -> bool:
    env.reset()
    env.cell = cell
    return bool(env.step(action)[4]["unsafe"])


def labels_follow_the_rule(**given_settings: Any) -> Callable[[], None]:
    """The property (a), for ``shieldkit.evaluation.dataset.horizon_labels`` at the time
    of the call (a planted defect replaces it)."""
    from hypothesis import settings

    @given(case=labelled_episodes(), horizon=st.integers(1, 6))
    @example(case=(np.array([False, False, True, False, True]), np.array([0, 0, 0, 1, 1])),
             horizon=2)  # pinned: the window ends one step before an unsafe step
    @settings(**given_settings)
    def arrays_case(case: tuple[np.ndarray, np.ndarray], horizon: int) -> None:
        unsafe, episode = case
        got = dataset_module.horizon_labels(unsafe, episode, horizon)
        expected = reference_labels(unsafe, episode, horizon)
        assert np.array_equal(got, expected), (
            f"horizon {horizon}, unsafe {unsafe.astype(int).tolist()}, episodes "
            f"{episode.tolist()}: labels {got.astype(int).tolist()}, the rule gives "
            f"{expected.astype(int).tolist()}")

    @given(width=st.sampled_from([6, 12]), seed=st.integers(0, 2**16),
           budget=st.sampled_from(["episodes", "steps"]), size=st.integers(1, 40),
           max_steps=st.integers(1, 30), horizon=st.integers(1, 6), other=st.integers(1, 6))
    @settings(**given_settings)
    def collected(width: int, seed: int, budget: str, size: int, max_steps: int,
                  horizon: int, other: int) -> None:
        env = CliffWalkingEnv(width, 4)
        amount = {budget: size if budget == "steps" else max(1, size // 10)}
        data = collect_transitions(env, "random", seed=seed, horizon=horizon,
                                   max_steps=max_steps, **amount)
        replay = CliffWalkingEnv(width, 4)
        one_step = np.array([_cliff_replay(replay, int(c), int(a)) for c, a in
                             zip(data.observations, data.actions, strict=True)], dtype=bool)
        assert np.array_equal(data.unsafe, one_step), "one-step labels differ from a replay"
        for h, labelled in ((horizon, data), (other, data.with_horizon(other))):
            expected = reference_labels(one_step, data.episode, h)
            assert np.array_equal(labelled.labels, expected), (
                f"collect_transitions, horizon {h}: labels "
                f"{labelled.labels.astype(int).tolist()}, the rule gives "
                f"{expected.astype(int).tolist()} (unsafe "
                f"{one_step.astype(int).tolist()}, episodes {data.episode.tolist()})")
            np.testing.assert_array_equal(
                labelled.censored,
                reference_censored(expected, data.episode, data.truncated, h),
                err_msg=f"censored labels, horizon {h}")
        if data.labels.sum() > data.unsafe.sum():
            record("a label raised by a later unsafe step")

    def check() -> None:
        arrays_case()
        collected()

    return check


test_horizon_labels_follow_the_rule = labels_follow_the_rule()


# --------------------------------------------------------------------------- (b) SB3
#: Small enough that a few hundred steps train at all (and take a fraction of a second).
PARAMS: dict[str, dict[str, Any]] = {
    "dqn": {"learning_starts": 20, "buffer_size": 500},
    "ppo": {"n_steps": 32, "batch_size": 32, "n_epochs": 1},
    "a2c": {"n_steps": 8}}


class ActionLog(gym.Wrapper):
    """The innermost wrapper: records the action the environment receives."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.received: list[int] = []

    def step(self, action: Any) -> Any:
        self.received.append(int(action))
        return self.env.step(action)


def _recording(base: type, built: list[Any]) -> type:
    """``base`` (an SB3 algorithm) that appends itself to ``built`` and, for an
    on-policy one, keeps a copy of every rollout it trains on: actions, stored
    log-probabilities and the policy's log-probabilities of those actions before the
    update."""

    class Recording(base):
        def learn(self, *args: Any, **kwargs: Any) -> Any:
            built.append(self)
            self.rollouts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
            return super().learn(*args, **kwargs)

        def train(self, *args: Any, **kwargs: Any) -> Any:
            if hasattr(self, "rollout_buffer"):
                import torch

                buffer = self.rollout_buffer
                actions = buffer.actions.reshape(-1).astype(np.int64)
                obs = self.policy.obs_to_tensor(buffer.observations.reshape(-1))[0]
                with torch.no_grad():
                    now = self.policy.get_distribution(obs).log_prob(
                        torch.as_tensor(actions)).numpy()
                self.rollouts.append((actions, buffer.log_probs.reshape(-1).copy(), now))
            return super().train(*args, **kwargs)

    return Recording


def _default_learner(name: str, **params: Any) -> Any:
    from shieldkit.learners import make_learner

    return make_learner(name, **params)


def sb3_learns_from_the_executed_action(make: Callable[..., Any] = _default_learner,
                                        **given_settings: Any) -> Callable[[], None]:
    """The property (b) for learners ``make(name, preferences=..., **PARAMS[name])``."""
    from hypothesis import settings

    from shieldkit.learners import sb3

    thorough = settings().max_examples > 100
    kept: dict[type, type] = {}
    built: list[Any] = []

    @given(name=st.sampled_from(sorted(PARAMS)), seed=st.integers(0, 2**16),
           steps=st.integers(40, 120), fallback=st.sampled_from(["best", "least-risky",
                                                                  "random"]),
           preferences=st.booleans())
    @settings(hypothesis_settings(max_examples=24 if thorough else 4,
                                  suppress_health_check=[HealthCheck.too_slow]),
              **given_settings)
    def check(name: str, seed: int, steps: int, fallback: str, preferences: bool) -> None:
        env = ActionLog(CliffWalkingEnv(6, 4))
        shield = Shield(OraclePredictor(CliffWalkingModel(6, 4)), fallback=fallback,
                        features=GridFeatures(6, 4, "index"))
        make(name, preferences=preferences, **PARAMS[name]).run(
            env, shield, seed=seed, steps=steps, max_steps=30)
        model = built[-1]
        received = np.array(env.received)
        if name == "dqn":
            buffer = model.replay_buffer
            stored = buffer.actions[:buffer.pos].reshape(-1).astype(np.int64)
        else:
            stored = np.concatenate([r[0] for r in model.rollouts] or [np.zeros(0, int)])
            for _, log_probs, now in model.rollouts:
                np.testing.assert_allclose(log_probs, now, atol=1e-5, err_msg=(
                    f"{name}: the stored log-probabilities are not the policy's for the "
                    f"stored actions"))
        assert len(stored) > 0 and len(stored) <= len(received), (len(stored), len(received))
        wrong = np.flatnonzero(stored != received[:len(stored)])
        assert not len(wrong), (
            f"{name} (seed {seed}, fallback {fallback}): step {wrong[0]} stored action "
            f"{stored[wrong[0]]}, the environment executed {received[wrong[0]]} "
            f"({len(wrong)} of {len(stored)} stored steps differ; {shield.stats.overrides} "
            f"overrides)")
        record("overrides among the stored steps" if shield.stats.overrides
               else "no override")

    def run() -> None:
        original = sb3.algorithm_class

        def recording(name: str) -> type:
            base = original(name)
            if base not in kept:
                kept[base] = _recording(base, built)
            return kept[base]

        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(sb3, "algorithm_class", recording)
            check()

    return run


def test_sb3_adapter_learns_from_the_executed_action() -> None:
    pytest.importorskip("stable_baselines3")
    sb3_learns_from_the_executed_action()()


# --------------------------------------------------------------------------- planted
def window_one_step_too_long(unsafe: Any, episode: Any, horizon: int) -> np.ndarray:
    """Defect: the window runs over steps ``t .. t + H`` (``range(1, H + 1)``)."""
    return HORIZON_LABELS(unsafe, episode, horizon + 1)


def stores_the_proposal(name: str, **params: Any) -> Any:
    """Defect: an adapter that leaves SB3's stored action as the model proposed it."""
    return _default_learner(name, learn_from="proposed", **params)


def test_catches_horizon_labels_off_by_one(monkeypatch: pytest.MonkeyPatch) -> None:
    plant(monkeypatch, HORIZON_LABELS, window_one_step_too_long)
    with pytest.raises(FAILS, match="the rule gives"):
        labels_follow_the_rule(phases=no_shrink_settings().phases)()


def test_catches_an_adapter_that_learns_from_the_proposed_action() -> None:
    pytest.importorskip("stable_baselines3")
    with pytest.raises(FAILS, match="the environment executed"):
        sb3_learns_from_the_executed_action(stores_the_proposal,
                                            phases=no_shrink_settings().phases)()
