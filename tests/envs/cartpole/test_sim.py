"""Tests of the cart-pole simulator: state, step, look-ahead, fidelity, copies."""

from __future__ import annotations

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pymunk
import pytest

from shieldkit.envs.cartpole import CRIB_TOLERANCE, CartPoleParams, CartPoleSim
from shieldkit.errors import InvalidInputError

from ._cases import SETUPS, bits, random_states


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


def test_substeps_reach_the_angle():
    sim = CartPoleSim(CartPoleParams(substeps=4))
    left, right = sim.peek([0.0, 0.0, 0.1, 0.0], 0), sim.peek([0.0, 0.0, 0.1, 0.0], 1)
    assert left[2] > right[2]  # pushing right (1) turns the pole back, decreasing theta


def test_argument_validation():
    with pytest.raises(InvalidInputError, match="setup == 'big'"):
        CartPoleSim(setup="big")
    with pytest.raises(InvalidInputError, match="params =="):
        CartPoleSim(params={"dt": 0.01})
    sim = CartPoleSim()
    with pytest.raises(InvalidInputError, match="action == 2"):
        sim.step(2)
    with pytest.raises(InvalidInputError, match=r"state has shape \(3,\)"):
        sim.set_state([0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="must be finite"):
        sim.peek([0.0, math.inf, 0.0, 0.0], 0)


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("substeps", [1, 2])
def test_copies_continue_bit_for_bit(setup, substeps):
    """A deep copy or a pickled sim, taken mid-trajectory, steps and peeks exactly like
    the original, and shares no pymunk object with it."""
    rng = np.random.default_rng(17)
    sim = CartPoleSim(CartPoleParams(substeps=substeps), setup)
    sim.set_state([0.1, -0.2, 0.05, 0.3])
    for _ in range(37):
        sim.step(int(rng.integers(2)))
    sim.peek([0.0, 0.0, 0.1, 0.0], 1)  # a scratch engine exists
    copies = [copy.deepcopy(sim), pickle.loads(pickle.dumps(sim))]
    for other in copies:
        assert other.space is not sim.space and other.cart is not sim.cart
        assert bits(other.get_state()) == bits(sim.get_state())
        assert (other.params, other.setup, other._euler_angle) == (
            sim.params, sim.setup, sim._euler_angle)
        # the copy's bodies show its state, as after set_state
        assert other.cart.position.x == sim.get_state()[0]
    actions = rng.integers(0, 2, 300).tolist()
    want = [sim.step_tuple(a) for a in actions]
    for other in copies:
        assert bits([other.step_tuple(a) for a in actions]) == bits(want)
        s = random_states(rng, 1)[0]
        assert bits(other.peek(s, 0)) == bits(sim.peek(s, 0))
