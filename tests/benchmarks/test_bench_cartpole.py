"""Micro-benchmarks of the cart-pole step and its oracles, against Gymnasium's CartPole-v1.

Each function also runs as a plain test under ``--benchmark-disable``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from shieldkit.envs.cartpole import (
    BalanceController,
    CartPoleEnv,
    CartPoleHorizonModel,
    CartPoleModel,
    CartPoleSim,
)

START = (0.0, 0.0, 0.02, 0.0)
RESET_EVERY = 20  # steps; alternating pushes keep the pole up and the cart near 0 till then


def _cycled(step, reset):
    """Call ``step(action)`` with alternating actions; every RESET_EVERY calls, ``reset``."""
    count = [0]

    def run():
        count[0] += 1
        if count[0] % RESET_EVERY == 0:
            reset()
        return step(count[0] & 1)

    return run


def test_bench_env_step(benchmark):
    benchmark.group = "env-step-cartpole"
    env = CartPoleEnv()
    env.reset(seed=0)
    run = _cycled(env.step, lambda: env.sim.set_state(START))
    obs, *_ = benchmark(run)
    assert obs.shape == (4,)


def test_bench_sim_step(benchmark):
    benchmark.group = "env-step-cartpole"
    sim = CartPoleSim()
    sim.set_state(START)
    run = _cycled(sim.step, lambda: sim.set_state(START))
    assert benchmark(run).shape == (4,)


def test_bench_gymnasium_unwrapped_step(benchmark):
    benchmark.group = "env-step-cartpole"
    env = gym.make("CartPole-v1").unwrapped
    env.reset(seed=0)

    def reset():
        env.state = np.array(START)
        env.steps_beyond_terminated = None

    run = _cycled(env.step, reset)
    assert benchmark(run)[0].shape == (4,)


def test_bench_gymnasium_wrapped_step(benchmark):
    benchmark.group = "env-step-cartpole"
    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    run = _cycled(env.step, lambda: env.reset(seed=0))
    assert benchmark(run)[0].shape == (4,)


def test_bench_one_step_oracle(benchmark):
    benchmark.group = "oracle-lookahead-cartpole"
    model = CartPoleModel()
    state = np.array([0.0, 0.1, 0.05, -0.1])
    assert benchmark(model.unsafe_actions, state).tolist() == [False, False]


def test_bench_horizon_oracle(benchmark):
    benchmark.group = "oracle-lookahead-cartpole"
    model = CartPoleHorizonModel(horizon=10)
    state = np.array([0.0, 0.1, 0.05, -0.1])
    assert benchmark(model.unsafe_actions, state).tolist() == [False, False]


def test_bench_horizon_oracle_along_trajectory(benchmark):
    """The experiment's pattern: one query per step of the environment's own trajectory
    (the rollouts of the previous query are then reused)."""
    benchmark.group = "oracle-lookahead-cartpole"
    env = CartPoleEnv()
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    controller = BalanceController()
    trajectory = []
    for _ in range(2000):
        trajectory.append(obs)
        action = controller(obs) if rng.random() < 0.8 else int(rng.integers(2))
        obs, *_ = env.step(action)
    model = CartPoleHorizonModel(horizon=10)
    count = [0]

    def run():
        count[0] += 1
        return model.unsafe_actions(trajectory[count[0] % len(trajectory)])

    assert benchmark(run).shape == (2,)
