"""Tests of the cart-pole oracles: the one-step and horizon models, the backup rule."""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest

from shieldkit.envs.cartpole import (
    BalanceController,
    CartPoleEnv,
    CartPoleHorizonModel,
    CartPoleModel,
    CartPoleParams,
    CartPoleSim,
)
from shieldkit.errors import InvalidInputError

from ._cases import SETUPS, random_states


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
    """horizon=5: the action (step 1), then 4 steps of the backup."""
    model = CartPoleHorizonModel(horizon=5)
    sim = CartPoleSim()
    ctl = BalanceController()
    rng = np.random.default_rng(7)
    for s in random_states(rng, 100, theta=0.4, velocity=2.0):
        for a in (0, 1):
            sim.set_state(s)
            nxt = sim.step(a)
            unsafe = abs(nxt[2]) > sim.params.unsafe_angle
            for _ in range(4):
                nxt = sim.step(ctl(nxt))
                unsafe |= abs(nxt[2]) > sim.params.unsafe_angle
            assert model.is_unsafe(s, a) == unsafe


def _labels_of_a_rollout(sim, state, action, steps):
    """The horizon labels (``horizon_labels``, horizon ``steps``) of the first step of
    an episode that takes ``action`` in ``state`` and then follows the backup."""
    from shieldkit.evaluation import horizon_labels

    ctl = BalanceController()
    sim.set_state(state)
    nxt, unsafe = sim.step(action), []
    for t in range(steps):
        if t:
            nxt = sim.step(ctl(nxt))
        unsafe.append(bool(abs(nxt[2]) > sim.params.unsafe_angle))
    return horizon_labels(unsafe, np.zeros(steps, dtype=int), steps)


@pytest.mark.parametrize("horizon", [1, 2, 4, 10])
def test_horizon_counts_as_the_labels_count(horizon):
    """Issue 18, item 4: one convention. ``CartPoleHorizonModel(horizon=H)`` flags an
    action exactly when the horizon-H label of taking it (then the backup) is True; with
    H + 1 states (0.1.0's count) some of these states disagree."""
    model = CartPoleHorizonModel(horizon=horizon)
    one_further = CartPoleHorizonModel(horizon=horizon + 1)
    sim = CartPoleSim()
    rng = np.random.default_rng(30 + horizon)
    differs = 0
    # fast poles: the backup fails late in some rollouts, at step H + 1 in a few
    for s in random_states(rng, 300, theta=0.3, velocity=4.0):
        for a in (0, 1):
            label = _labels_of_a_rollout(sim, s, a, horizon)[0]
            assert model.is_unsafe(s, a) == label, (s, a)
            differs += one_further.is_unsafe(s, a) != label
    assert differs > 0


def test_horizon_one_is_the_one_step_model():
    one_step, horizon_one = CartPoleModel(), CartPoleHorizonModel(horizon=1)
    rng = np.random.default_rng(8)
    states = random_states(rng, 300, theta=0.5, velocity=2.0)
    got = np.array([horizon_one.unsafe_actions(s) for s in states])
    np.testing.assert_array_equal(got, [one_step.unsafe_actions(s) for s in states])
    assert got.any() and not got.all()


def test_argument_validation():
    with pytest.raises(InvalidInputError, match="horizon == -1"):
        CartPoleHorizonModel(horizon=-1)
    with pytest.raises(InvalidInputError, match=r"horizon == 0, must be an int >= 1 \(the "
                                                r"action is step 1\)"):
        CartPoleHorizonModel(horizon=0)


def test_a_saved_look_ahead_is_kept():
    """The description stores the backup's steps (``horizon - 1``): what 0.1.0 stored as
    ``"horizon"``, so its files keep their look-ahead, and no key is read two ways."""
    params = CartPoleParams()
    model = CartPoleHorizonModel(params, "full", horizon=6, backup=BalanceController(0.4))
    config = model.to_config()
    assert config["backup_steps"] == 5 and "horizon" not in config
    again = CartPoleHorizonModel.from_config(config)
    assert repr(again) == repr(model) and again.horizon == 6
    old = {"params": config["params"], "setup": "full", "horizon": 5, "backup_gain": 0.4}
    from_0_1_0 = CartPoleHorizonModel.from_config(old)  # 0.1.0: 5 backup steps
    assert from_0_1_0.horizon == 6
    rng = np.random.default_rng(9)
    for s in random_states(rng, 100, theta=0.4, velocity=2.0):
        assert np.array_equal(from_0_1_0.unsafe_actions(s), model.unsafe_actions(s))


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("horizon", [1, 2, 11])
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


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("horizon", [2, 3, 11])  # the memo needs a backup step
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


@pytest.mark.parametrize("setup", SETUPS)
def test_models_copy_and_pickle_with_the_same_answers(setup):
    """Copies taken mid-trajectory (the horizon model's memo full) answer what the
    original answers along the rest of it; the memo is dropped, not the answers."""
    params = CartPoleParams()
    one_step = CartPoleModel(params, setup)
    horizon = CartPoleHorizonModel(params, setup, horizon=10, backup=BalanceController(0.4))
    env = CartPoleEnv(setup=setup)
    starts = {"low": [-0.5, -1.0, -0.3, -1.5], "high": [0.5, 1.0, 0.3, 1.5]}
    obs, _ = env.reset(seed=1, options=starts)
    rng = np.random.default_rng(18)
    trajectory = []
    for t in range(600):
        trajectory.append(obs)
        a = BalanceController()(obs) if rng.random() < 0.8 else int(rng.integers(2))
        obs, _, terminated, _, _ = env.step(a)
        if terminated or t % 50 == 49:
            obs, _ = env.reset(options=starts)
    for s in trajectory[:100]:
        horizon.unsafe_actions(s)
    assert horizon._memo
    models = (one_step, horizon)
    for make in (copy.deepcopy, lambda m: pickle.loads(pickle.dumps(m))):
        copies = [make(m) for m in models]
        assert copies[1]._memo == {} and copies[1].backup.gain == 0.4
        assert repr(copies[1]) == repr(horizon) and repr(copies[0]) == repr(one_step)
        for s in trajectory[100:]:
            for model, other in zip(models, copies, strict=True):
                assert np.array_equal(other.unsafe_actions(s), model.unsafe_actions(s))
    # deepcopy keeps a custom backup (a lambda does not pickle; that is the user's own)
    lazy = CartPoleHorizonModel(params, setup, horizon=30, backup=lambda state: 0)
    lazy_copy = copy.deepcopy(lazy)
    assert lazy_copy.backup is lazy.backup
    for s in trajectory[:50]:
        assert lazy_copy.is_unsafe(s, 0) == lazy.is_unsafe(s, 0)
