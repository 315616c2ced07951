"""The specification shield at run time: its memory is the product state, driven by the
wrappers through the stateful-shield contract, and its decisions are the product
shield's.

The map is generated from a seed not looked at before writing the test (2031), on the
slippery lake, with uniformly random proposals.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.toy_text.frozen_lake import generate_random_map

from shieldkit.envs.transition_table import frozen_lake_holes
from shieldkit.errors import InvalidInputError
from shieldkit.formal import FiniteMDP, delta_shield
from shieldkit.specs import absence_after, frozen_lake_labels, product, toy_text_mdp
from shieldkit.specs.shield import SpecificationShield
from shieldkit.wrappers import ShieldWrapper, VectorShieldWrapper

MAP = generate_random_map(size=6, p=0.85, seed=2031)
#: Once in the left half ("a", where every episode starts), never enter the right half.
REGIONS = {"a": [(r, c) for r in range(6) for c in range(3)],
           "b": [(r, c) for r in range(6) for c in range(3, 6)]}


def lake_env(slippery=True):
    return gym.make("FrozenLake-v1", desc=MAP, is_slippery=slippery, max_episode_steps=60)


def spec_of(env):
    mdp, terminal = toy_text_mdp(env, frozen_lake_holes(env))
    return product(mdp, absence_after("a", "b"), frozen_lake_labels(env, REGIONS),
                   terminal_states=terminal)


@pytest.fixture(scope="module")
def spec():
    return spec_of(lake_env())


def episodes(env, n, seed):
    """Run ``n`` episodes of random proposals; per episode the observations, and whether
    the shield ever had no safe action."""
    rng = np.random.default_rng(seed)
    out = []
    obs, _ = env.reset(seed=seed)
    for _ in range(n):
        seen, flagged, done = [obs], False, False
        while not done:
            obs, _, terminated, truncated, info = env.step(int(rng.integers(4)))
            seen.append(obs)
            flagged |= bool(info.get("shield", {}).get("no_safe_action", False))
            done = terminated or truncated
        out.append((seen, flagged))
        obs, _ = env.reset()
    return out


def violated(spec, observations):
    return bool(spec.automaton.bad[spec.monitor.run(observations)].any())


def test_its_decisions_are_the_product_shields(spec):
    runtime, on_product = SpecificationShield(spec, 0.1, 5), delta_shield(spec, 0.1, 5)
    rng = np.random.default_rng(7)
    env = lake_env()
    for _ in range(20):
        obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
        runtime.start_episode(obs)
        done = False
        while not done:
            proposal = int(rng.integers(4))
            q = runtime.automaton_state()
            if q is None:  # violated: nothing is permitted, the proposal goes through
                decision = runtime.decide(obs, proposal)
                assert decision.no_safe_action and decision.action == proposal
            else:
                index = spec.state_of(obs, q)
                np.testing.assert_array_equal(runtime.action_mask(obs),
                                              on_product.action_mask(index))
                decision = runtime.decide(obs, proposal)
                assert decision.action == on_product.decide(index, proposal).action
            nxt, _, terminated, truncated, _ = env.step(decision.action)
            runtime.observe(obs, decision.action, nxt)
            obs, done = nxt, terminated or truncated


def test_wrapped_episodes_never_violate(spec):
    """Without slipping, delta = 0 and unbounded is sure safety: random proposals never
    violate the specification nor fall in a hole, and the shield always had a safe
    action; under a shield that only keeps out of the holes (the MDP's unsafe set, the
    same exact analysis), they violate the specification."""
    env = lake_env(slippery=False)
    exact = spec_of(env)
    shielded = episodes(ShieldWrapper(env, SpecificationShield(exact)), 150, seed=3)
    assert not any(flagged for _, flagged in shielded)
    assert not any(violated(exact, obs) for obs, _ in shielded)
    holes_only = delta_shield(FiniteMDP.from_gymnasium(env, frozen_lake_holes(env)), 0.0)
    others = episodes(ShieldWrapper(lake_env(slippery=False), holes_only), 150, seed=3)
    assert sum(violated(exact, obs) for obs, _ in others) > 30


def test_the_vector_wrapper_runs_one_automaton_per_sub_environment(spec):
    vector = gym.make_vec("FrozenLake-v1", num_envs=3, vectorization_mode="sync",
                          desc=MAP, is_slippery=True, max_episode_steps=60)
    shield = SpecificationShield(spec)
    wrapped = VectorShieldWrapper(vector, shield)
    obs, _ = wrapped.reset(seed=5)
    runs = [[int(o)] for o in obs]
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(150):
        obs, _, terminated, truncated, info = wrapped.step(rng.integers(4, size=3))
        for i in range(3):
            if info["shield"]["autoreset"][i]:
                runs[i] = [int(obs[i])]  # NEXT_STEP: this step reset the sub-environment
                continue
            runs[i].append(int(obs[i]))
            if not (terminated[i] or truncated[i]):
                expected = int(spec.monitor.run(runs[i])[-1])
                assert shield.automaton_state(env=i) == expected, (i, runs[i])
                assert info["shield"]["automaton_state"][i] == expected
                checked += 1
    assert checked > 200
    wrapped.close()


def test_it_refuses_what_it_cannot_track(spec):
    shield = SpecificationShield(spec)
    with pytest.raises(InvalidInputError, match="must be a ProductMDP"):
        SpecificationShield(spec.base)
    with pytest.raises(InvalidInputError, match=r"delta == 2"):
        SpecificationShield(spec, 2)
    start = int(spec.start_states[0])
    shield.start_episode(start)
    other = next(s for s in range(36) if s != start)
    with pytest.raises(InvalidInputError, match="observe every executed step"):
        shield.action_mask(other)


def test_the_successor_table_and_the_monitor_agree(spec, monkeypatch):
    """observe through the precomputed successor table (state labels) and through the
    monitor (the generic path, forced by a table size limit of 0) give the same memory."""
    import shieldkit.specs.shield as runtime

    fast = SpecificationShield(spec, 0.1, 5)
    monkeypatch.setattr(runtime, "MAX_SUCCESSOR_TABLE", 0)
    generic = SpecificationShield(spec, 0.1, 5)
    env, rng = lake_env(), np.random.default_rng(17)
    for episode in range(30):
        obs, _ = env.reset(seed=episode)
        for shield in (fast, generic):
            shield.start_episode(obs)
        done = False
        while not done:
            action = int(rng.integers(4))
            nxt, _, terminated, truncated, _ = env.step(action)
            for shield in (fast, generic):
                shield.observe(obs, action, nxt)
            assert fast.memory() == generic.memory(), (episode, obs, action, nxt)
            obs, done = nxt, terminated or truncated


def test_compare_runs_a_specification_shield():
    """compare() drives the episode contract through its episode loop: under the exact
    shield of "the goal only after the checkpoint" (and the holes), no agent falls."""
    from shieldkit import compare
    from shieldkit.specs import compile_formula
    from shieldkit.wrappers import LabelUnsafe

    env = gym.make("FrozenLake-v1", is_slippery=False, max_episode_steps=30)
    mdp, terminal = toy_text_mdp(env, frozen_lake_holes(env))
    spec = product(mdp, compile_formula("G (goal -> O checkpoint)"),
                   frozen_lake_labels(env, {"checkpoint": [6]}), terminal_states=terminal)
    result = compare(LabelUnsafe(env, frozen_lake_holes(env)),
                     {"spec": SpecificationShield(spec)}, seeds=2, episodes=20,
                     progress=False)
    assert result.metric("spec", "unsafe").sum() == 0
    assert result.metric("none", "unsafe").sum() > 0
