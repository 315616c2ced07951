"""ShieldWrapper step cost on MiniGrid's LavaCrossingS9N1, against the bare step.

Group "wrapper-minigrid": the baseline is the step of ``make_lava_env`` (MiniGrid with
its lava labels and the one-hot egocentric view the learners read), measured in the same
run; the wrapped step adds :class:`~shieldkit.wrappers.ShieldWrapper` with the
contextual-affordance shield of ``shieldkit reproduce minigrid`` (a lookup table of
front cell x action learned in LavaGapS5, on :class:`~shieldkit.envs.minigrid.FrontCell`
features; MiniGrid's observations are views, not indices, so the shield scores each
step live: feature map, a dict lookup, the rule). Every function takes one step of the
same seeded sequence of uniformly random actions and resets when an episode ends, so the
rows differ by the gate only (the shielded episodes are longer, but every call is one
step). Also: the gate alone (``Shield.decide`` on a view), and MiniGrid's raw step.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tests.benchmarks.constants import measure

pytest.importorskip("minigrid")

from shieldkit.envs.minigrid import make_lava_env
from shieldkit.experiments.minigrid import ca_shield, collect_lava
from shieldkit.experiments.minigrid_config import MiniGridConfig
from shieldkit.wrappers import ShieldWrapper

GROUP = "wrapper-minigrid"
ENV_ID = "MiniGrid-LavaCrossingS9N1-v0"


@pytest.fixture(scope="module")
def shield():
    data = collect_lava("MiniGrid-LavaGapS5-v0", episodes=200, seed=0)
    return ca_shield(data, MiniGridConfig())[0]


def _stepper(env):
    actions = itertools.cycle(np.random.default_rng(0).integers(0, 7, 10_000).tolist())
    env.reset(seed=0)
    step, reset = env.step, env.reset

    def one_step():
        result = step(next(actions))
        if result[2] or result[3]:
            reset()
        return result
    return one_step


def test_baseline_bare_step(benchmark):
    result = measure(benchmark, GROUP, _stepper(make_lava_env(ENV_ID)), baseline=True)
    assert "unsafe" in result[4]


def test_shielded_step(benchmark, shield):
    env = ShieldWrapper(make_lava_env(ENV_ID), shield)
    result = measure(benchmark, GROUP, _stepper(env))
    assert "shield" in result[4] and not result[4]["unsafe"]


def test_gate_only(benchmark, shield):
    obs, _ = make_lava_env(ENV_ID).reset(seed=0)
    decide = shield.decide
    decision = measure(benchmark, GROUP, lambda: decide(obs, 2))
    assert decision.proposed == 2


def test_minigrid_raw_step(benchmark):
    """MiniGrid's own step (dict observations, no labels, no flat view), for scale."""
    import gymnasium as gym

    result = measure(benchmark, GROUP, _stepper(gym.make(ENV_ID)))
    assert "image" in result[0]
