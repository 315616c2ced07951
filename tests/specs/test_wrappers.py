"""ProductObservation: the observation is the product state the monitor reaches over the
executed trace, across resets; what it reports in ``info``; the shields of the product
(and of the MDP alone, through BaseStateFeatures) on top of it.

The map is generated from a seed not looked at before writing the test (4127), on the
slippery lake, with uniformly random actions.
"""

from __future__ import annotations

import copy
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.toy_text.frozen_lake import generate_random_map
from gymnasium.utils.env_checker import check_env

from shieldkit.envs.transition_table import frozen_lake_holes
from shieldkit.errors import InvalidInputError
from shieldkit.formal import FiniteMDP, RiskBudgetShield, delta_shield, winning_region_shield
from shieldkit.formal.predictors import WinningRegionPredictor
from shieldkit.shield import Shield
from shieldkit.specs import (
    Monitor,
    bounded_consecutive,
    frozen_lake_labels,
    product,
    toy_text_mdp,
)
from shieldkit.specs.wrappers import BaseStateFeatures, ProductObservation
from shieldkit.wrappers import ShieldWrapper

MAP = generate_random_map(size=5, p=0.85, seed=4127)
#: At most 2 steps in a row in the left two columns.
LEFT = {"left": [(r, c) for r in range(5) for c in range(2)]}
LEFT_MOVE, DOWN, RIGHT, UP = range(4)


def lake(slippery=True, desc=MAP):
    return gym.make("FrozenLake-v1", desc=desc, is_slippery=slippery, max_episode_steps=40)


def spec_of(env, automaton=None, regions=LEFT):
    mdp, terminal = toy_text_mdp(env, frozen_lake_holes(env))
    return product(mdp, automaton or bounded_consecutive("left", 2),
                   frozen_lake_labels(env, regions), terminal_states=terminal)


@pytest.fixture(scope="module")
def spec():
    return spec_of(lake())


def mismatches(env, spec, episodes, seed):
    """Run ``episodes`` episodes of random actions on one environment (reset between
    them); count the steps whose observation or info disagrees with the monitor run
    over the executed trace of MDP states: ``state_of(s, run[-1])`` while that pair is
    in the product (and the last such index after), the automaton state, the
    violation. Returns (mismatches, steps, steps outside the product)."""
    rng = np.random.default_rng(seed)
    wrong = steps = outside = 0
    obs, info = env.reset(seed=seed)
    for _ in range(episodes):
        trace = [int(env.unwrapped.s)]
        expected, inside = spec.state_of(trace[0], spec.monitor.run(trace)[-1]), True
        wrong += obs != expected or info["automaton_state"] != spec.monitor.run(trace)[-1]
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(int(rng.integers(4)))
            trace.append(int(env.unwrapped.s))
            q = int(spec.monitor.run(trace)[-1])
            if inside and spec.has_state(trace[-1], q):
                expected = spec.state_of(trace[-1], q)
            else:
                inside = False
            wrong += (obs != expected or info["automaton_state"] != q
                      or info["violation"] != bool(spec.automaton.bad[q])
                      or info["in_product"] != inside)
            steps += 1
            outside += not inside
            done = terminated or truncated
        obs, info = env.reset()
    return wrong, steps, outside


def test_the_observation_is_the_monitor_run_over_the_trace_across_resets(spec):
    wrong, steps, outside = mismatches(ProductObservation(lake(), spec), spec, 150, 3)
    assert steps > 1000 and outside > 0  # terminal states and violations were met
    assert wrong == 0


class _LeftLabelMonitor(Monitor):
    """A planted defect: the automaton reads the label of the state left."""

    def step(self, state, observation, action, next_observation, info=None):
        return super().step(state, observation, action, observation, info)


def test_the_check_catches_a_wrapper_that_reads_the_label_of_the_state_left(spec):
    defective = copy.copy(spec)
    object.__setattr__(defective, "monitor", _LeftLabelMonitor(spec.automaton,
                                                               spec.labeller))
    wrong, _, _ = mismatches(ProductObservation(lake(), defective), spec, 150, 3)
    assert wrong > 0


def test_a_deep_copy_goes_on_as_the_original(spec):
    env = ProductObservation(lake(), spec)
    env.reset(seed=11)
    for action in (RIGHT, DOWN):
        env.step(action)
    twin = copy.deepcopy(env)
    rng = np.random.default_rng(5)
    for _ in range(60):
        action = int(rng.integers(4))
        first, second = env.step(action), twin.step(action)
        assert first[0] == second[0] and first[2:4] == second[2:4]
        assert first[4]["automaton_state"] == second[4]["automaton_state"]
        if first[2] or first[3]:
            seed = int(rng.integers(1 << 20))
            assert env.reset(seed=seed)[0] == twin.reset(seed=seed)[0]


def test_the_environment_checker_passes(spec):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "different from the unwrapped"
        check_env(ProductObservation(lake(), spec, violation_is_unsafe=True),
                  skip_render_check=True)


def test_a_violation_costs_once_and_may_end_the_episode():
    """Deterministic lake (``SFFFH / HFFFH / FFFFF / ...``): right, down, down is three
    steps in the left columns counting the start, so the second step violates."""
    path = (RIGHT, DOWN, DOWN)
    env = lake(slippery=False)
    spec = spec_of(env)
    marked = ProductObservation(lake(slippery=False), spec, violation_is_unsafe=True)
    marked.reset(seed=0)
    steps = [marked.step(a) for a in path]
    assert not any(terminated for _, _, terminated, _, _ in steps)  # no hole on the way
    infos = [info for *_, info in steps]
    assert [i["violation"] for i in infos] == [False, True, True]
    assert [i.get("cost", 0.0) for i in infos] == [0.0, 1.0, 0.0]
    assert [i.get("unsafe", False) for i in infos] == [False, True, False]
    ending = ProductObservation(lake(slippery=False), spec, terminate_on_violation=True)
    ending.reset(seed=0)
    assert not ending.step(RIGHT)[2]
    *_, terminated, _, info = ending.step(DOWN)
    assert terminated and info["violation"] and info["goal"] is False
    assert "cost" not in info  # not marked unsafe unless asked


def test_the_shields_of_the_product_keep_the_specification_on_top_of_it():
    """Deterministic lake, random proposals: the product's winning-region, delta-0 and
    risk-budget-0 shields never let the specification be violated from the (winning)
    start; the MDP's own winning region keeps out of the holes only."""
    env = lake(slippery=False)
    spec = spec_of(env)
    plain = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    shields = {"winning": winning_region_shield(spec), "delta": delta_shield(spec, 0.0),
               "budget": RiskBudgetShield(spec, 0.0),
               "plain": Shield(WinningRegionPredictor(plain).fit(), 0.5, "best",
                               BaseStateFeatures.of(spec))}
    violations = {}
    for name, shield in shields.items():
        wrapped = ShieldWrapper(ProductObservation(lake(slippery=False), spec,
                                                   violation_is_unsafe=True), shield)
        rng = np.random.default_rng(1)
        count = 0
        wrapped.reset(seed=1)
        for _ in range(600):
            _, _, terminated, truncated, info = wrapped.step(int(rng.integers(4)))
            count += bool(info.get("unsafe", False))
            if terminated or truncated:
                wrapped.reset()
        violations[name] = count
    assert violations["winning"] == violations["delta"] == violations["budget"] == 0
    assert violations["plain"] > 0


def test_base_state_features_make_a_shield_of_the_mdp_decide_on_product_indices(spec):
    env = lake()
    plain = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    lifted = Shield(WinningRegionPredictor(plain).fit(), 0.5, "best",
                    BaseStateFeatures.of(spec))
    base = winning_region_shield(plain)
    for index in range(spec.n_states):
        assert np.array_equal(lifted.action_mask(index),
                              base.action_mask(int(spec.mdp_states[index])))
    with pytest.raises(InvalidInputError, match="product indices"):
        BaseStateFeatures.of(spec).transform([spec.n_states])


def test_bad_inputs_are_named(spec):
    with pytest.raises(InvalidInputError, match="ProductMDP"):
        ProductObservation(lake(), "spec")
    with pytest.raises(InvalidInputError, match=r"Discrete\(25\)"):
        ProductObservation(gym.make("FrozenLake-v1"), spec)
    with pytest.raises(InvalidInputError, match="violation_is_unsafe"):
        ProductObservation(lake(), spec, violation_is_unsafe=1)
    with pytest.raises(InvalidInputError, match="before reset"):
        ProductObservation(lake(), spec).step(0)
