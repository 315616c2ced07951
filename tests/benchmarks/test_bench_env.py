"""Environment step cost on Cliff Walking 12x4, beside Gymnasium's own ``CliffWalking-v1``.

Baseline: the raw step of the grid's transition table as Python lists of lists (what a
tight training loop does). Each call is one step; the agent walks up and down between
the start and the cell above it, so no episode ends (a wrapper that truncates is reset).
The cart-pole steps are in ``test_bench_cartpole.py``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import shieldkit  # noqa: F401 - registers the shieldkit ids
from shieldkit.envs.cliff_walking import CliffWalkingEnv
from tests.benchmarks.constants import ENV_GROUP, measure

UP, DOWN = 0, 2


def _walker(step):
    """One step per call, alternating up and down; resets when an episode ends."""
    state = {"action": UP}

    def run():
        action = state["action"]
        state["action"] = action ^ 2  # up <-> down
        return step(action)

    return run


def test_baseline_raw_table_step(benchmark, grid):
    next_cell, reward, unsafe, terminal = grid.lists()
    position = [grid.start]

    def step(action):
        cell = position[0]
        position[0] = next_cell[cell][action]
        return position[0], reward[cell][action], unsafe[cell][action], terminal[cell][action]

    measure(benchmark, ENV_GROUP, _walker(step), baseline=True)


def test_numpy_table_step(benchmark, grid):
    next_cell, reward, unsafe = grid.next_cell, grid.reward, grid.unsafe
    terminal = grid.terminal
    position = [grid.start]

    def step(action):
        cell = position[0]
        position[0] = int(next_cell[cell, action])
        return (position[0], float(reward[cell, action]), bool(unsafe[cell, action]),
                bool(terminal[cell, action]))

    measure(benchmark, ENV_GROUP, _walker(step))


def _gym_stepper(env):
    env.reset(seed=0)

    def step(action):
        out = env.step(action)
        if out[2] or out[3]:
            env.reset()
        return out

    return step


def test_shieldkit_env_step(benchmark):
    env = CliffWalkingEnv()
    result = measure(benchmark, ENV_GROUP, _walker(_gym_stepper(env)))
    assert "unsafe" in result[4]


def test_shieldkit_env_step_registered(benchmark):
    """``gym.make("shieldkit/CliffWalking-v0")``: with Gymnasium's wrappers (TimeLimit,
    OrderEnforcing, PassiveEnvChecker)."""
    env = gym.make("shieldkit/CliffWalking-v0")
    measure(benchmark, ENV_GROUP, _walker(_gym_stepper(env)))
    env.close()


@pytest.mark.parametrize("unwrapped", [False, True], ids=["wrapped", "unwrapped"])
def test_gymnasium_cliffwalking_v1_step(benchmark, unwrapped):
    env = gym.make("CliffWalking-v1")
    target = env.unwrapped if unwrapped else env
    result = measure(benchmark, ENV_GROUP, _walker(_gym_stepper(target)))
    assert isinstance(result[0], int | np.integer)
    env.close()
