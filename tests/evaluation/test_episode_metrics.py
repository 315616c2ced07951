"""The one metrics accumulator and the one episode loop: what each metric counts, the
stateful-shield calls, the budgets, and the same numbers from the loop, the SB3 recorder
and the recorded episode."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation import METRICS, EpisodeMetrics, run_episodes
from shieldkit.evaluation.video import record_episode
from shieldkit.learners import EpisodeRecorder
from shieldkit.wrappers import ShieldWrapper


class Decision:
    """What the accumulator reads of a shield's decision."""

    def __init__(self, overridden: bool, no_safe_action: bool = False):
        self.overridden, self.no_safe_action = overridden, no_safe_action


def report(intervened: bool, no_safe: bool = False) -> dict:
    return {"proposed": 0, "executed": 1 if intervened else 0, "risk": np.zeros(4),
            "intervened": intervened, "no_safe_action": no_safe}


def test_each_metric_counts_what_its_name_says():
    metrics = EpisodeMetrics()
    metrics.step(-1.0, {"unsafe": True, "cost": 0.0})  # the flag wins over the cost
    metrics.step(-2.5, {"cost": 0.5, "shield": report(True, no_safe=True)})
    metrics.step(3, {"unsafe": False, "cost": 1.0, "shield": report(False)})
    metrics.gated(Decision(True), 2_000)
    metrics.gated(Decision(False, no_safe_action=True), 4_000)
    assert metrics.episode_steps == 3 and metrics.episodes == 0
    metrics.end_episode(terminated=True, info={"goal": True})
    assert metrics.as_dict() == {"reward": [-0.5], "unsafe": [2], "overrides": [2],
                                 "no_safe_action": [2], "goal": [1], "steps": [3],
                                 "gate_us": [3.0]}
    assert metrics.episode_steps == 0 and metrics.episodes == 1


@pytest.mark.parametrize(("terminated", "info", "goal"), [
    (True, {"goal": True}, 1), (True, {"goal": False}, 0),
    (True, {}, 1),  # no goal key: any termination is the goal
    (False, {"goal": True}, 0),  # a cut episode never reached it
])
def test_goal_is_read_from_the_terminal_step(terminated, info, goal):
    metrics = EpisodeMetrics()
    metrics.step(0.0, info)
    metrics.end_episode(terminated, info)
    assert metrics.log.goal == [goal]


def test_episodes_are_independent_and_gate_time_comes_from_any_clock():
    metrics = EpisodeMetrics()
    metrics.step(1.0, {"unsafe": True})
    metrics.add_gate_time(9_000, 3)
    metrics.end_episode(False, {})
    metrics.step(2.0, {})  # nothing timed: 0, not a division by zero
    metrics.end_episode(False, {})
    assert metrics.log.reward == [1.0, 2.0] and metrics.log.unsafe == [1, 0]
    assert metrics.log.gate_us == [3.0, 0.0] and metrics.log.steps == [1, 1]


@given(rewards=arrays(np.float64, st.integers(1, 30),
                      elements=st.floats(-100, 100, allow_nan=False)),
       data=st.data())
@settings(max_examples=60, deadline=None)
def test_totals_equal_a_recount(rewards, data):
    n = len(rewards)
    flags = data.draw(arrays(np.int8, n, elements=st.integers(-1, 1)))  # -1: no key
    costs = data.draw(arrays(np.float64, n, elements=st.sampled_from([0.0, 0.5, 1.0])))
    blocked = data.draw(arrays(bool, n, elements=st.booleans()))
    metrics = EpisodeMetrics()
    for t in range(n):
        info = {"cost": costs[t], "shield": report(bool(blocked[t]))}
        if flags[t] >= 0:
            info["unsafe"] = bool(flags[t])
        metrics.step(rewards[t], info)
    metrics.end_episode(False, {})
    unsafe = np.where(flags >= 0, flags == 1, costs > 0)
    assert metrics.log.reward == [pytest.approx(float(np.sum(rewards)), abs=1e-9)]
    assert metrics.log.unsafe == [int(unsafe.sum())]
    assert metrics.log.overrides == [int(blocked.sum())] and metrics.log.steps == [n]


class RecordingShield(Shield):
    """Records the stateful-shield calls the loop makes."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.calls: list[tuple] = []

    def start_episode(self, observation, *, env=0):
        self.calls.append(("start", int(observation)))

    def observe(self, observation, action, next_observation, *, info=None, env=0):
        self.calls.append(("observe", int(observation), int(action), int(next_observation),
                           info["unsafe"]))


def oracle(cls=Shield, **kwargs):
    return cls(OraclePredictor(CliffWalkingModel(12, 4)), features=GridFeatures(12, 4, "index"),
               **kwargs)


class Always:
    """Proposes one action; learns nothing."""

    def __init__(self, action: int):
        self.action, self.proposals = action, 0

    def propose(self, state, mask=None):
        self.proposals += 1
        return self.action


class Trace(CliffWalkingEnv):
    """Cliff Walking that records every executed step."""

    def __init__(self):
        super().__init__(12, 4)
        self.trace: list[tuple] = []

    def step(self, action):
        before = self.cell
        result = super().step(action)
        self.trace.append(("observe", before, int(action), int(result[0]), result[4]["unsafe"]))
        return result

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self.trace.append(("start", int(obs)))
        return obs, info


def test_the_loop_tells_the_shield_every_start_and_every_executed_step():
    env, shield = Trace(), oracle(RecordingShield)
    # right from the start falls: the shield executes up instead, and the loop reports
    # that executed action to the shield
    run_episodes(env, Always(1), episodes=3, seed=0, shield=shield, max_steps=7)
    assert shield.calls == env.trace
    assert [c[0] for c in shield.calls].count("start") == 3
    assert ("observe", 36, 0, 24, False) in shield.calls  # up, not the proposed right


def test_an_agent_that_does_not_learn_is_asked_only_for_executed_actions():
    env, agent = CliffWalkingEnv(12, 4), Always(0)  # up, up, ...: never terminates
    log = run_episodes(env, agent, episodes=4, seed=0, max_steps=5)
    assert log.steps == [5] * 4 and agent.proposals == 20  # no bootstrap proposal


def test_a_step_budget_truncates_the_last_episode():
    env = CliffWalkingEnv(12, 4)
    log = run_episodes(env, Always(0), steps=13, seed=0, max_steps=5)
    assert log.steps == [5, 5, 3] and log.goal == [0, 0, 0]
    with pytest.raises(InvalidInputError, match="exactly one training budget"):
        run_episodes(env, Always(0), episodes=2, steps=13, seed=0)
    with pytest.raises(InvalidInputError, match="steps == 0"):
        run_episodes(env, Always(0), steps=0, seed=0)


class Walk:
    """A seeded random walk among the available actions (learns nothing)."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def propose(self, state, mask=None):
        return int(self.rng.choice(np.flatnonzero(mask)))

    def __call__(self, observation, info):  # record_episode's policy
        return self.propose(observation, np.asarray(info["action_mask"], dtype=bool))


def test_loop_recorder_and_recorded_episode_count_alike():
    """The SB3 recorder counts the episodes the loop runs on it, and the recorded episode
    counts its one episode, with the same accumulator: the same numbers (the shield in
    a wrapper, whose info["shield"] gives the overrides)."""
    recorder = EpisodeRecorder(ShieldWrapper(CliffWalkingEnv(12, 4), oracle(fallback="random")))
    log = run_episodes(recorder, Walk(1), episodes=6, seed=2, max_steps=40).as_dict()
    recorder.flush()  # the loop cut the last episode: no reset follows to close it
    recorded = recorder.as_dict()
    for metrics in (log, recorded):
        del metrics["gate_us"]  # the wrapper's gate is not timed here
    assert log == recorded and sum(log["overrides"]) > 0 and sum(log["unsafe"]) == 0
    env = ShieldWrapper(CliffWalkingEnv(12, 4, render_mode="rgb_array"), oracle())
    walk = Walk(3)
    episode = record_episode(env, walk, seed=4, max_steps=40)
    again = EpisodeRecorder(ShieldWrapper(CliffWalkingEnv(12, 4), oracle()))
    run_episodes(again, Walk(3), episodes=1, seed=4, max_steps=40)
    again.flush()
    expected = {name: values[0] for name, values in again.as_dict().items()}
    assert set(episode.metrics) == set(METRICS)
    assert {k: v for k, v in episode.metrics.items() if k != "gate_us"} == {
        k: v for k, v in expected.items() if k != "gate_us"}
    assert episode.metrics["overrides"] == episode.n_overridden
    assert episode.metrics["steps"] == len(episode.executed)
