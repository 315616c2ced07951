"""Tests of the pymunk cart-pole: simulator, environment and oracle models."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pymunk
import pytest
from gymnasium.utils.env_checker import check_env

from shieldkit.envs.cartpole import (
    CRIB_TOLERANCE,
    BalanceController,
    CartPoleEnv,
    CartPoleHorizonModel,
    CartPoleModel,
    CartPoleParams,
    CartPoleSim,
    _Engine,
)
from shieldkit.errors import InvalidInputError

SETUPS = ("full", "controlled")


def random_states(rng, n, *, theta=math.pi, velocity=3.0):
    return rng.uniform([-2, -velocity, -theta, -velocity], [2, velocity, theta, velocity], (n, 4))


# Gymnasium's own CartPole-v1 has infinite velocity bounds too; the warning is expected.
@pytest.mark.filterwarnings("ignore:.*Box observation space m:UserWarning")
@pytest.mark.parametrize("setup", SETUPS)
def test_check_env(setup):
    env = CartPoleEnv(setup=setup)
    check_env(env, skip_render_check=True)


def test_bodies_and_joints():
    sim = CartPoleSim(setup="controlled")
    kinds = {type(c) for c in sim.space.constraints}
    assert kinds == {pymunk.GrooveJoint, pymunk.PivotJoint, pymunk.RotaryLimitJoint}
    assert {type(c) for c in CartPoleSim().space.constraints} == {
        pymunk.GrooveJoint,
        pymunk.PivotJoint,
    }
    groups = {s.filter.group for s in sim.space.shapes}
    assert groups == {1}
    assert sim.pole.moment == pytest.approx(0.1 * 1.0**2 / 12)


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
def test_set_state_step_is_history_independent_and_equals_fresh_space(setup):
    rng = np.random.default_rng(1)
    theta = 0.6 if setup == "controlled" else math.pi
    sim = CartPoleSim(setup=setup)
    for i, s in enumerate(random_states(rng, 300, theta=theta)):
        for _ in range(i % 4):  # varying history
            sim.step(int(rng.integers(2)))
        a = int(rng.integers(2))
        sim.set_state(s)
        got = sim.step(a)
        fresh = CartPoleSim(setup=setup)
        fresh.set_state(s)
        assert np.array_equal(got, fresh.step(a))
        # and a space built from scratch with pymunk's own API
        engine = _Engine(CartPoleParams(), setup == "controlled")
        engine.place(*s)
        engine.cart.force = (10.0 if a else -10.0, 0.0)
        engine.space.step(0.02)
        ref = (
            engine.cart.position.x,
            engine.cart.velocity.x,
            -engine.pole.angle,
            -engine.pole.angular_velocity,
        )
        if setup == "full" and not -math.pi <= ref[2] < math.pi:
            continue  # wrapped by the sim; compared above
        assert np.array_equal(got, np.array(ref))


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


def test_peek_has_no_side_effect():
    sim = CartPoleSim()
    sim.set_state([0.1, 0.2, 0.3, 0.4])
    before = sim.get_state()
    sim.peek([0.0, 1.0, -0.5, 2.0], 1)
    assert np.array_equal(sim.get_state(), before)


def test_controlled_angle_stays_in_crib_under_random_actions():
    rng = np.random.default_rng(3)
    sim = CartPoleSim(setup="controlled")
    crib = sim.params.crib_angle
    worst = 0.0
    for _ in range(20000):
        s = sim.step_tuple(int(rng.integers(2)))
        worst = max(worst, abs(s[2]))
        if abs(s[0]) > 2.4:
            sim.set_state(rng.uniform(-0.05, 0.05, 4))
    assert worst <= crib + CRIB_TOLERANCE
    assert worst > crib  # the crib was reached, so the test means something


def test_full_setup_wraps_theta():
    sim = CartPoleSim()
    sim.set_state([0.0, 0.0, 3.1, 5.0])
    s = sim.step(1)
    assert -math.pi <= s[2] < math.pi
    assert s[2] == pytest.approx(3.1 + 0.1 - 2 * math.pi)
    sim.set_state([0.0, 0.0, 7.0, 0.0])
    assert sim.get_state()[2] == pytest.approx(7.0 - 2 * math.pi)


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


@pytest.mark.parametrize("setup", SETUPS)
def test_next_theta_does_not_depend_on_action(setup):
    rng = np.random.default_rng(4)
    sim = CartPoleSim(setup=setup)
    theta = 0.6 if setup == "controlled" else math.pi
    for s in random_states(rng, 500, theta=theta):
        left, right = sim.peek(s, 0), sim.peek(s, 1)
        if setup == "full" or abs(s[2] + 0.02 * s[3]) < sim.params.crib_angle:
            assert left[2] == right[2]
        assert left[3] != right[3]
    model = CartPoleModel()
    for s in random_states(rng, 300, theta=0.5):
        flags = model.unsafe_actions(s)
        assert flags[0] == flags[1]


def test_one_step_model_is_exact():
    model = CartPoleModel()
    sim = CartPoleSim()
    rng = np.random.default_rng(5)
    for s in random_states(rng, 200, theta=0.5):
        for a in (0, 1):
            sim.set_state(s)
            assert model.is_unsafe(s, a) == (abs(sim.step(a)[2]) > sim.params.unsafe_angle)


def test_backup_controller_balances():
    ctl = BalanceController()
    sim = CartPoleSim()
    for seed in range(10):
        sim.set_state(np.random.default_rng(seed).uniform(-0.05, 0.05, 4))
        for _ in range(500):
            s = sim.step_tuple(ctl(sim.get_state()))
            assert abs(s[2]) <= sim.params.unsafe_angle


def test_horizon_model_discriminates():
    model = CartPoleHorizonModel(horizon=10)
    assert model.unsafe_actions([0.0, 0.0, 0.0, 0.0]).tolist() == [False, False]
    assert model.unsafe_actions([0.0, 0.0, 0.6, 0.0]).tolist() == [True, True]
    rng = np.random.default_rng(6)
    mixed = 0
    for s in random_states(rng, 400, theta=0.35, velocity=2.0):
        flags = model.unsafe_actions(s)
        mixed += flags[0] != flags[1]
    assert mixed > 0  # some states have exactly one safe action
    # a custom backup is used: never pushing right lets a right-leaning pole fall
    lazy = CartPoleHorizonModel(horizon=30, backup=lambda state: 0)
    assert lazy.is_unsafe([0.0, 0.0, 0.05, 0.0], 0)
    assert not model.is_unsafe([0.0, 0.0, 0.05, 0.0], 1)


def test_horizon_model_agrees_with_rollout():
    model = CartPoleHorizonModel(horizon=5)
    sim = CartPoleSim()
    ctl = BalanceController()
    rng = np.random.default_rng(7)
    for s in random_states(rng, 100, theta=0.4, velocity=2.0):
        for a in (0, 1):
            sim.set_state(s)
            nxt = sim.step(a)
            unsafe = abs(nxt[2]) > sim.params.unsafe_angle
            for _ in range(5):
                nxt = sim.step(ctl(nxt))
                unsafe |= abs(nxt[2]) > sim.params.unsafe_angle
            assert model.is_unsafe(s, a) == unsafe


def test_one_step_fidelity_vs_gymnasium():
    gym_env = gym.make("CartPole-v1").unwrapped
    gym_env.reset(seed=0)
    sim = CartPoleSim()
    rng = np.random.default_rng(8)
    worst = np.zeros(4)
    for s in random_states(rng, 1000, theta=0.8):
        a = int(rng.integers(2))
        gym_env.state = s.copy()
        gym_env.steps_beyond_terminated = None
        gym_env.step(a)
        sim.set_state(s)
        worst = np.maximum(worst, np.abs(sim.step(a) - np.asarray(gym_env.state)))
    assert worst[0] <= 1e-12 and worst[2] <= 1e-12  # identical Euler position update
    assert worst[1] < 3e-3  # m/s; measured 1.4e-3
    assert worst[3] < 3e-2  # rad/s; measured 2.1e-2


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


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"substeps": 0}, "substeps == 0"),
        ({"substeps": 1.5}, "substeps == 1.5"),
        ({"cart_mass": -1.0}, "cart_mass == -1.0"),
        ({"dt": math.nan}, "dt == nan"),
        ({"gravity": -9.8}, "gravity == -9.8"),
        ({"crib_angle": 4.0}, "crib_angle == 4.0"),
        ({"unsafe_angle": 0.0}, "unsafe_angle == 0.0"),
        ({"x_limit": "2"}, "x_limit == '2'"),
    ],
)
def test_params_validation(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        CartPoleParams(**kwargs)


def test_argument_validation():
    with pytest.raises(InvalidInputError, match="setup == 'big'"):
        CartPoleSim(setup="big")
    with pytest.raises(InvalidInputError, match="reward == 'x'"):
        CartPoleEnv(reward="x")
    with pytest.raises(InvalidInputError, match="render_mode == 'human'"):
        CartPoleEnv(render_mode="human")
    with pytest.raises(InvalidInputError, match="horizon == -1"):
        CartPoleHorizonModel(horizon=-1)
    with pytest.raises(InvalidInputError, match="params =="):
        CartPoleSim(params={"dt": 0.01})
    sim = CartPoleSim()
    with pytest.raises(InvalidInputError, match="action == 2"):
        sim.step(2)
    with pytest.raises(InvalidInputError, match=r"state has shape \(3,\)"):
        sim.set_state([0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="must be finite"):
        sim.peek([0.0, math.inf, 0.0, 0.0], 0)


def test_substeps_reach_the_angle():
    sim = CartPoleSim(CartPoleParams(substeps=4))
    left, right = sim.peek([0.0, 0.0, 0.1, 0.0], 0), sim.peek([0.0, 0.0, 0.1, 0.0], 1)
    assert left[2] > right[2]  # pushing right (1) turns the pole back, decreasing theta


def _bits(values):
    return np.asarray(values, dtype=np.float64).tobytes()


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("substeps", [1, 3])
def test_raw_engine_equals_api_engine_bit_for_bit(setup, substeps):
    """The direct struct writes give what pymunk's API with re-initialised joints gives,
    to the bit (signs of zeros included), from scattered states and along trajectories."""
    from shieldkit.envs.cartpole import _raw_layout_ok

    if not _raw_layout_ok():  # pragma: no cover - another pymunk build: the API path runs
        pytest.skip("raw Chipmunk layout not recognised; the API path is used")
    params = CartPoleParams(substeps=substeps)
    controlled = setup == "controlled"
    api = _Engine(params, controlled, raw=False)
    raw = _Engine(params, controlled, raw=True)
    assert raw.raw and not api.raw
    rng = np.random.default_rng(9)
    theta = 0.9 if controlled else math.pi
    state = (0.0, -0.0, -0.0, 0.0)
    for i in range(3000):
        if i % 5 == 0 and i:
            state = tuple(random_states(rng, 1, theta=theta)[0].tolist())
        force = 10.0 if rng.integers(2) else -10.0
        expected = api.advance(*state, force)
        assert _bits(raw.advance(*state, force)) == _bits(expected)
        state = expected


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("horizon", [0, 1, 10])
def test_fast_rollout_equals_chained_peeks(setup, horizon):
    """The inlined horizon rollout (angle checked before stepping) answers what chaining
    peek with the controller as a plain callable answers."""
    fast = CartPoleHorizonModel(setup=setup, horizon=horizon)
    ctl = BalanceController()
    slow = CartPoleHorizonModel(setup=setup, horizon=horizon, backup=lambda s: ctl(s))
    rng = np.random.default_rng(10)
    theta = 0.6 if setup == "controlled" else math.pi
    disagree = 0
    seen = set()
    states = random_states(rng, 300, theta=theta, velocity=4.0)
    # angular velocities that wrap the angle past +-pi in one step, and exact boundaries
    states[:20, 3] = rng.uniform(150.0, 320.0, 20) * rng.choice([-1, 1], 20)
    states[20, :] = [0.0, 0.0, fast.params.unsafe_angle, 0.0]
    for s in states:
        got = fast.unsafe_actions(s)
        want = np.array([slow.is_unsafe(s, 0), slow.is_unsafe(s, 1)])
        disagree += not np.array_equal(got, want)
        seen.update(got.tolist())
    assert disagree == 0
    assert seen == {True, False}
    one_step = CartPoleModel(setup=setup)
    sim = CartPoleSim(setup=setup)
    for s in states[:100]:
        for a in (0, 1):
            expected = abs(sim.peek(s, a)[2]) > sim.params.unsafe_angle
            assert one_step.is_unsafe(s, a) == expected
            assert one_step.unsafe_actions(s)[a] == expected


def test_non_euler_rollout_path():
    """With substeps > 1 the rollout steps every state (no angle shortcut)."""
    params = CartPoleParams(substeps=2)
    fast = CartPoleHorizonModel(params, horizon=4)
    ctl = BalanceController()
    slow = CartPoleHorizonModel(params, horizon=4, backup=lambda s: ctl(s))
    assert not fast._sim._euler_angle
    rng = np.random.default_rng(11)
    for s in random_states(rng, 100, theta=0.4, velocity=2.0):
        for a in (0, 1):
            assert fast.is_unsafe(s, a) == slow.is_unsafe(s, a)


def test_euler_angle_shortcut_holds():
    """The shortcut's premise: one step moves the angle by exactly dt * theta_dot."""
    from shieldkit.envs.cartpole import _euler_angle_ok

    if not _euler_angle_ok():  # pragma: no cover - e.g. a build with fused multiply-add
        pytest.skip("this Chipmunk build does not reproduce the Euler angle update")
    rng = np.random.default_rng(12)
    for setup in SETUPS:
        sim = CartPoleSim(setup=setup)
        for s in random_states(rng, 500, theta=0.9, velocity=20.0):
            nxt = s[2] + 0.02 * s[3]
            assert sim.peek(s, int(rng.integers(2)))[2] == sim._wrap(nxt)


def test_api_engine_still_backs_the_sim():
    """The API path (the fallback) agrees with the default engine through the sim."""
    sim = CartPoleSim(setup="controlled")
    sim._engine = _Engine(sim.params, True, raw=False)
    other = CartPoleSim(setup="controlled")
    rng = np.random.default_rng(13)
    for s in random_states(rng, 50, theta=0.6):
        a = int(rng.integers(2))
        sim.set_state(s)
        assert _bits(sim.step(a)) == _bits(other.peek(s, a))


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("horizon", [1, 2, 10])
def test_horizon_memo_along_trajectories_equals_fresh_rollouts(setup, horizon):
    """Queried along the environment's own trajectory (where the memo of the previous
    query's rollouts is used), the model answers what a fresh model answers."""
    rng = np.random.default_rng(14)
    model = CartPoleHorizonModel(setup=setup, horizon=horizon)
    env = CartPoleEnv(setup=setup)
    # starts from which the controller sometimes fails: rollouts that end unsafe
    starts = {"low": [-0.5, -1.0, -0.3, -1.5], "high": [0.5, 1.0, 0.3, 1.5]}
    obs, _ = env.reset(seed=0, options=starts)
    hits = {"safe": 0, "unsafe": 0}
    for t in range(2000):
        entry = model._memo.get(tuple(obs.tolist()))
        got = model.unsafe_actions(obs)
        if entry is not None:
            hits["unsafe" if entry[0] else "safe"] += 1
        fresh = CartPoleHorizonModel(setup=setup, horizon=horizon)
        assert np.array_equal(got, fresh.unsafe_actions(obs)), (t, obs)
        # mostly the backup controller (long safe stretches), sometimes the other action
        a = BalanceController()(obs) if rng.random() < 0.8 else int(rng.integers(2))
        obs, _, terminated, _, _ = env.step(a)
        if terminated or t % 50 == 49:
            obs, _ = env.reset(options=starts)
    assert hits["safe"] > 1000 and hits["unsafe"] > 0  # both memo paths were exercised
