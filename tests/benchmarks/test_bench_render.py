"""What an ``rgb_array`` frame costs, against the environment's own step (the baseline).

One group per environment; each call is one ``step`` (the baseline) or one ``render``
(drawn with numpy from the current state, a new array per call). Report the ratio
render / step of one run (``pytest tests/benchmarks/test_bench_render.py
--benchmark-enable``).
"""

from __future__ import annotations

import pytest

from shieldkit.envs.cartpole import BalanceController, CartPoleEnv
from shieldkit.envs.cliff_walking import CliffWalkingEnv
from tests.benchmarks.constants import measure

CLIFF_GROUP = "rgb_array frame against a step: Cliff Walking 12x4 (720 x 240)"
CARTPOLE_GROUP = "rgb_array frame against a step: cart-pole (600 x 400)"
UP, DOWN = 0, 2


@pytest.fixture
def cliff():
    env = CliffWalkingEnv(12, 4, render_mode="rgb_array")
    env.reset(seed=0)
    return env


@pytest.fixture
def cartpole():
    env = CartPoleEnv("full", render_mode="rgb_array")
    env.reset(seed=0)
    return env


def test_baseline_cliff_step(benchmark, cliff):
    state = {"action": UP}

    def step():
        action = state["action"]
        state["action"] = action ^ 2  # up <-> down: the episode never ends
        return cliff.step(action)

    measure(benchmark, CLIFF_GROUP, step, baseline=True)


def test_cliff_render(benchmark, cliff):
    cliff.step(UP)
    frame = measure(benchmark, CLIFF_GROUP, cliff.render)
    assert frame.shape == (240, 720, 3)


def test_baseline_cartpole_step(benchmark, cartpole):
    controller = BalanceController()
    state = {"obs": cartpole.sim.get_state()}

    def step():
        # The balancing controller keeps the pole up, so no episode ends.
        obs = cartpole.step(controller(state["obs"]))[0]
        state["obs"] = obs
        return obs

    measure(benchmark, CARTPOLE_GROUP, step, baseline=True)


@pytest.mark.parametrize("theta", [0.0, 0.6])
def test_cartpole_render(benchmark, cartpole, theta):
    """Upright (the pole's box is narrow) and leaning (a wider box to fill)."""
    cartpole.reset(options={"state": [0.3, 0.0, theta, 0.0]})
    frame = measure(benchmark, CARTPOLE_GROUP, cartpole.render)
    assert frame.shape == (400, 600, 3)
