"""Tests of the cart-pole ``gymnasium.Env``: API, rewards, episode end, copies."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import shieldkit.envs  # noqa: F401 - registers the ids
from shieldkit.envs.cartpole import BalanceController, CartPoleEnv, CartPoleParams
from shieldkit.errors import InvalidInputError

from ._cases import SETUPS, bits


# Gymnasium's own CartPole-v1 has infinite velocity bounds too; the warning is expected.
@pytest.mark.filterwarnings("ignore:.*Box observation space m:UserWarning")
@pytest.mark.parametrize("setup", SETUPS)
def test_check_env(setup):
    env = CartPoleEnv(setup=setup)
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("setup", SETUPS)
def test_reset_seed_reproduces_trajectory(setup):
    actions = np.random.default_rng(0).integers(0, 2, 200)

    def run(env):
        obs, _ = env.reset(seed=123)
        out = [obs]
        for a in actions:
            obs, *_ = env.step(int(a))
            out.append(obs)
        return np.array(out)

    env = CartPoleEnv(setup=setup)
    first = run(env)
    second = run(env)  # same env, after a history
    third = run(CartPoleEnv(setup=setup))
    assert np.array_equal(first, second)
    assert np.array_equal(first, third)


@pytest.mark.parametrize("setup", SETUPS)
def test_peek_equals_step(setup):
    rng = np.random.default_rng(2)
    env = CartPoleEnv(setup=setup)
    env.reset(seed=0)
    for _ in range(2000):
        state = env.sim.get_state()
        a = int(rng.integers(2))
        predicted = env.sim.peek(state, a)
        obs, _, terminated, _, _ = env.step(a)
        assert np.array_equal(predicted, obs)
        if terminated:
            env.reset(seed=int(rng.integers(1000)))


def test_unsafe_and_cost_info():
    env = CartPoleEnv()
    _, info = env.reset(seed=0)
    assert info == {"unsafe": False, "cost": 0.0}
    _, info = env.reset(options={"state": [0.0, 0.0, 0.5, 0.0]})
    assert info == {"unsafe": True, "cost": 1.0}
    _, reward, terminated, truncated, info = env.step(0)
    assert info == {"unsafe": True, "cost": 1.0, "goal": False}
    assert reward == 0.0 and not terminated and not truncated
    env.reset(options={"state": [0.0, 0.0, 0.0, 0.0]})
    _, reward, _, _, info = env.step(1)
    assert info == {"unsafe": False, "cost": 0.0, "goal": False} and reward == 1.0


def test_rewards_and_terminate_when_unsafe():
    env = CartPoleEnv(reward="penalty", terminate_when_unsafe=True)
    env.reset(options={"state": [0.0, 0.0, 0.5, 0.0]})
    _, reward, terminated, _, _ = env.step(0)
    assert reward == -1.0 and terminated
    env = CartPoleEnv(reward="constant")
    env.reset(options={"state": [0.0, 0.0, 0.5, 0.0]})
    assert env.step(0)[1] == 1.0


def test_termination_at_x_limit():
    env = CartPoleEnv()
    env.reset(options={"state": [2.39, 1.0, 0.0, 0.0]})
    _, _, terminated, _, _ = env.step(1)
    assert terminated
    env.reset(options={"state": [2.0, 1.0, 0.0, 0.0]})
    assert not env.step(1)[2]
    env.reset(options={"state": [-2.39, -1.0, 0.0, 0.0]})
    assert env.step(0)[2]


def test_closed_loop_fidelity_vs_gymnasium():
    gym_env = gym.make("CartPole-v1").unwrapped
    ctl = BalanceController()
    worst = 0.0
    for seed in range(10):
        env = CartPoleEnv()
        obs, _ = env.reset(seed=seed)
        gym_env.reset(seed=seed)
        gym_env.state = obs.copy()
        for _ in range(100):
            obs, *_ = env.step(ctl(obs))
            gym_env.step(ctl(gym_env.state))
            worst = max(worst, abs(obs[2] - gym_env.state[2]))
    assert worst < 5e-2  # rad; measured 2.9e-2 over 20 seeds


def test_argument_validation():
    with pytest.raises(InvalidInputError, match="reward == 'x'"):
        CartPoleEnv(reward="x")
    with pytest.raises(InvalidInputError, match="render_mode == 'ansi'"):
        CartPoleEnv(render_mode="ansi")


def _run(env, actions, *, reset_every=40):
    """Step through ``actions``, resetting (seed=None: from np_random) on termination,
    truncation and every ``reset_every`` steps; return everything the env said."""
    out = []
    for t, a in enumerate(actions):
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((bits(obs), reward, terminated, truncated, sorted(info.items())))
        if terminated or truncated or t % reset_every == reset_every - 1:
            obs, info = env.reset()
            out.append((bits(obs), sorted(info.items())))
    return out


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("substeps", [1, 2])
def test_env_copies_continue_bit_for_bit(setup, substeps):
    """``copy.deepcopy`` and a pickle round trip, taken mid-episode, continue exactly
    like the original under the same actions, ``reset(seed=None)`` (np_random) included."""
    env = CartPoleEnv(setup=setup, params=CartPoleParams(substeps=substeps), reward="penalty")
    env.reset(seed=5)
    rng = np.random.default_rng(19)
    for _ in range(23):
        env.step(int(rng.integers(2)))
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    actions = rng.integers(0, 2, 400).tolist()
    want = _run(env, actions)
    for other in copies:
        assert other.sim is not env.sim
        assert (other.setup, other.params, other.reward_mode) == (env.setup, env.params, "penalty")
        assert _run(other, actions) == want


@pytest.mark.parametrize("env_id", ["shieldkit/CartPole-v0", "shieldkit/CartPoleControlled-v0"])
def test_registered_env_deep_copies(env_id):
    """``gymnasium.make``'s wrappers (time limit, order enforcing, checker) copy too: the
    copy truncates at the same step and continues identically."""
    env = gym.make(env_id)
    env.reset(seed=3)
    for a in [0, 1, 1, 0, 1]:
        env.step(a)
    other = copy.deepcopy(env)
    assert other.unwrapped is not env.unwrapped
    actions = np.random.default_rng(20).integers(0, 2, 300).tolist()
    assert _run(other, actions, reset_every=1000) == _run(env, actions, reset_every=1000)
