"""Tests of the engine: its exact step on both paths, and how the path is chosen."""

from __future__ import annotations

import copy
import math
import os
import pickle
import sys
import warnings

import numpy as np
import pymunk
import pytest

from shieldkit.envs.cartpole import CartPoleParams, CartPoleSim, _chipmunk
from shieldkit.envs.cartpole import engine as engine_module
from shieldkit.envs.cartpole.engine import PUBLIC_ENV, _Engine, _euler_angle_ok, raw_path_status

from ._cases import SETUPS, bits, random_states


def _raw_or_skip():
    ok, reason = raw_path_status()
    if not ok:  # pragma: no cover - another pymunk build: the public path runs
        pytest.skip(f"raw Chipmunk path unavailable: {reason}")


def _fresh_space_step(params, controlled, state, force):
    """One control step on a space built from scratch and driven by pymunk's own API."""
    fresh = _Engine(params, controlled, raw=False)
    fresh.place(*state)
    for _ in range(params.substeps):
        fresh.cart.force = (force, 0.0)
        fresh.space.step(params.dt / params.substeps)
    return (fresh.cart.position.x, fresh.cart.velocity.x, -fresh.pole.angle,
            -fresh.pole.angular_velocity)


@pytest.fixture
def fresh_choice(monkeypatch):
    """A process that has not chosen its path yet; restored afterwards."""
    monkeypatch.setattr(engine_module, "_raw_status", None)
    monkeypatch.setattr(engine_module, "_warned", False)
    monkeypatch.setattr(_chipmunk, "ffi", None)
    monkeypatch.setattr(_chipmunk, "lib", None)
    monkeypatch.delenv(PUBLIC_ENV, raising=False)


def _count_warnings(make):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        made = [make() for _ in range(3)]
    return made, [w for w in caught if issubclass(w.category, RuntimeWarning)]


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
@pytest.mark.parametrize("substeps", [1, 3])
def test_raw_engine_equals_public_engine_bit_for_bit(setup, substeps):
    """The direct struct writes give what pymunk's public API with fresh joints gives,
    to the bit (signs of zeros included), from scattered states and along trajectories."""
    _raw_or_skip()
    params = CartPoleParams(substeps=substeps)
    controlled = setup == "controlled"
    public = _Engine(params, controlled, raw=False)
    raw = _Engine(params, controlled, raw=True)
    assert raw.raw and not public.raw
    rng = np.random.default_rng(9)
    theta = 0.9 if controlled else math.pi
    state = (0.0, -0.0, -0.0, 0.0)
    for i in range(3000):
        if i % 5 == 0 and i:
            state = tuple(random_states(rng, 1, theta=theta)[0].tolist())
        force = 10.0 if rng.integers(2) else -10.0
        expected = public.advance(*state, force)
        assert bits(raw.advance(*state, force)) == bits(expected)
        state = expected


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("substeps", [1, 2])
def test_public_path_equals_raw_path_and_fresh_space(setup, substeps):
    """Both paths give, to the bit, what a space built from scratch gives: from scattered
    states (all of the sample box, angles past the crib, fast spins) and along
    trajectories, where each path's previous step leaves its impulses behind."""
    _raw_or_skip()
    params = CartPoleParams(substeps=substeps)
    controlled = setup == "controlled"
    public = _Engine(params, controlled, raw=False)
    raw = _Engine(params, controlled, raw=True)
    rng = np.random.default_rng(15)
    low, high = np.array([-2.4, -3.0, -math.pi, -4.0]), np.array([2.4, 3.0, math.pi, 4.0])
    scattered = rng.uniform(low, high, (400, 4))
    scattered[:40, 3] *= 50.0  # spins that wrap the angle within a step
    for state in scattered.tolist():
        force = 10.0 if rng.integers(2) else -10.0
        want = bits(_fresh_space_step(params, controlled, state, force))
        assert bits(public.advance(*state, force)) == want
        assert bits(raw.advance(*state, force)) == want
    for start in rng.uniform(-0.05, 0.05, (8, 4)).tolist():
        state = tuple(start)
        for _ in range(60):
            force = 10.0 if state[2] + 0.5 * state[3] > 0.0 or rng.random() < 0.2 else -10.0
            want = _fresh_space_step(params, controlled, state, force)
            assert bits(public.advance(*state, force)) == bits(want)
            assert bits(raw.advance(*state, force)) == bits(want)
            state = want


def test_public_path_replaces_the_joints():
    """The public path swaps in new joints each step (the only public way to clear their
    impulses), in the same order, with the crib's error bias."""
    eng = _Engine(CartPoleParams(), True, raw=False)
    before = eng.constraints
    eng.advance(0.0, 0.0, 0.7, 3.0, 10.0)
    after = eng.constraints
    assert [type(c) for c in after] == [pymunk.GrooveJoint, pymunk.PivotJoint,
                                        pymunk.RotaryLimitJoint]
    assert not set(map(id, before)) & set(map(id, after))
    assert list(eng.space.constraints) == list(after)
    assert after[2].error_bias == 0.0 and after[2].impulse > 0.0


def test_euler_angle_shortcut_holds():
    """The shortcut's premise: one step moves the angle by exactly dt * theta_dot."""
    if not _euler_angle_ok():  # pragma: no cover - e.g. a build with fused multiply-add
        pytest.skip("this Chipmunk build does not reproduce the Euler angle update")
    rng = np.random.default_rng(12)
    for setup in SETUPS:
        sim = CartPoleSim(setup=setup)
        for s in random_states(rng, 500, theta=0.9, velocity=20.0):
            nxt = s[2] + 0.02 * s[3]
            assert sim.peek(s, int(rng.integers(2)))[2] == sim._wrap(nxt)


def test_public_engine_still_backs_the_sim():
    """The public path (the fallback) agrees with the default engine through the sim."""
    sim = CartPoleSim(setup="controlled")
    sim._engine = _Engine(sim.params, True, raw=False)
    other = CartPoleSim(setup="controlled")
    rng = np.random.default_rng(13)
    for s in random_states(rng, 50, theta=0.6):
        a = int(rng.integers(2))
        sim.set_state(s)
        assert bits(sim.step(a)) == bits(other.peek(s, a))


def test_default_path_is_raw_where_available():
    ok, reason = raw_path_status()
    assert (reason == "") == ok
    forced = os.environ.get(PUBLIC_ENV) == "1"
    assert _Engine(CartPoleParams(), False).raw == (ok and not forced)


def _trajectory(sim, n=200):
    rng = np.random.default_rng(16)
    sim.set_state([0.01, -0.02, 0.03, 0.0])
    return bits([sim.step_tuple(int(rng.integers(2))) for _ in range(n)])


@pytest.mark.parametrize(
    ("break_it", "match"),
    [
        ("import", "pymunk._chipmunk_cffi could not be imported"),
        ("version", "pymunk 6.6.0 is outside the verified range 7.x"),
        ("check", "self-check failed"),
        ("raise", "self-check raised"),
    ],
)
def test_public_path_is_taken_and_warns_once_when_raw_is_unusable(
    fresh_choice, monkeypatch, break_it, match
):
    """Without the private module (or with an unverified pymunk, or a failing
    self-check) the engine runs on public pymunk, says so once per process, and steps
    exactly as the raw path does."""
    want = _trajectory(CartPoleSim(setup="controlled"))  # whichever path is default here
    monkeypatch.setattr(engine_module, "_raw_status", None)
    monkeypatch.setattr(engine_module, "_warned", False)
    if break_it == "import":
        monkeypatch.setitem(sys.modules, "pymunk._chipmunk_cffi", None)
    elif break_it == "version":
        monkeypatch.setattr(pymunk, "version", "6.6.0")
    elif break_it == "check":
        monkeypatch.setattr(_chipmunk, "check_raw_layout", lambda make_engine: False)
    else:
        def boom(make_engine):
            raise AttributeError("no such field")

        monkeypatch.setattr(_chipmunk, "check_raw_layout", boom)
    if break_it in ("import", "version"):
        # The public path must not touch the private module at all.
        monkeypatch.setattr(_chipmunk, "ffi", None)
        monkeypatch.setattr(_chipmunk, "lib", None)
    sims, caught = _count_warnings(lambda: CartPoleSim(setup="controlled"))
    assert len(caught) == 1
    message = str(caught[0].message)
    assert match in message and "fast raw-Chipmunk path is off" in message
    assert "same results" in message and PUBLIC_ENV in message
    assert raw_path_status() == (False, raw_path_status()[1])
    for sim in sims:
        assert not sim._engine.raw
        assert _trajectory(sim) == want
    # still once: later engines, models and envs stay silent
    _, later = _count_warnings(lambda: _Engine(CartPoleParams(substeps=2), False))
    assert later == []


def test_environment_variable_forces_the_public_path(monkeypatch):
    want = _trajectory(CartPoleSim())
    monkeypatch.setenv(PUBLIC_ENV, "1")
    monkeypatch.setattr(engine_module, "_warned", False)
    sims, caught = _count_warnings(CartPoleSim)
    assert caught == []  # chosen on purpose: no warning
    for sim in sims:
        assert not sim._engine.raw and not sim._scratch_advance().engine.raw
        assert _trajectory(sim) == want
    monkeypatch.setenv(PUBLIC_ENV, "0")
    assert _Engine(CartPoleParams(), False).raw == raw_path_status()[0]


def test_raw_request_fails_clearly_without_the_private_module(fresh_choice, monkeypatch):
    monkeypatch.setitem(sys.modules, "pymunk._chipmunk_cffi", None)
    with pytest.raises(RuntimeError, match="raw=True, but the raw Chipmunk path is unavail"):
        _Engine(CartPoleParams(), False, raw=True)


@pytest.mark.parametrize("raw", [None, False])
def test_engine_pickles_and_copies_as_its_arguments(raw):
    eng = _Engine(CartPoleParams(substeps=2), True, raw=raw)
    eng.advance(0.1, 0.2, 0.3, 0.4, 10.0)
    for other in (copy.deepcopy(eng), pickle.loads(pickle.dumps(eng))):
        assert other is not eng and other.space is not eng.space
        assert (other.params, other.controlled, other.raw) == (eng.params, True, eng.raw)
        state = (0.5, -0.25, 0.6, 2.0)
        assert bits(other.advance(*state, -10.0)) == bits(eng.advance(*state, -10.0))
