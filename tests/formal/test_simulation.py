"""Each formal shield keeps its guarantee in simulation, with a uniformly random proposer.

On FrozenLake 8x8 (slippery) and slippery Cliff Walking, seeded:

- **risk budget** (episode-wide: P(the episode reaches the unsafe set) <= delta): the
  fraction of failed episodes must be compatible with delta, i.e. its one-sided
  Clopper-Pearson lower confidence bound at 99.9 % must not exceed delta. Episodes are
  truncated (50 steps on the tables, the guarantee holds at any truncation); nearly all
  failures under the shield happen in the first 50 steps (measured: 97 % at delta =
  0.05 within 200 steps).
- **delta shield** (per step: every permitted action's least failure probability within
  H is <= delta): checked exactly from the model for every decision the random agent
  met, and by simulation: from each executed (state, action), rollouts of the action
  followed by the safest continuation (the brute force's optimal H-step policy) fail
  within H steps with a frequency compatible with delta, per pair (Bonferroni over the
  pairs) and pooled over every decision.
- **winning region** (sure safety): zero failures, from random winning states.

Power: each check is run on a planted defect and must fail: a budget twice too large
(every delta on the lake, 0.2 and 0.4 on the cliff; below 1/3 the cliff's risks, which
come in thirds, leave a doubled budget nothing more to spend), a budget that forgets
to charge q(s, a), a delta shield reading the horizon H - 1, and a winning region
computed without one action's failures. The numbers of episodes are chosen for that
power (measured on four seeds: at delta = 0.01, 20,000 episodes give about 145
failures under the shield and 290 under the doubled budget, against 246 for the
check to fail).
"""

from __future__ import annotations

import numpy as np
import pytest

from properties._defects import ForgetsTheCharge
from shieldkit import Shield
from shieldkit.envs.transition_table import frozen_lake_holes
from shieldkit.formal import (
    FiniteMDP,
    RiskBudgetShield,
    analyse,
    delta_shield,
    winning_region_shield,
)
from shieldkit.wrappers import LabelUnsafe, ShieldWrapper
from tests._support.mdps import brute_force_risk
from tests._support.simulation import (
    BUDGET_CASES,
    CONFIDENCE,
    DELTA_CASES,
    LAKE,
    MAX_STEPS,
    MODELS,
    TwiceTheBudget,
    budget_failures,
    delta_decisions,
    lake_env,
    lower_bound,
    rollouts,
    winning_failures,
)


def assert_within(failures: int, trials: int, bound: float, what: str,
                  confidence: float = CONFIDENCE) -> None:
    low = lower_bound(failures, trials, confidence)
    assert low <= bound, (f"{what}: {failures}/{trials} = {failures / trials:.4f} failed; "
                          f"its {confidence:.4%} lower confidence bound {low:.4f} exceeds "
                          f"the guarantee {bound}")


# --------------------------------------------------------------------------- risk budget
def check_budget(name: str, shield: Shield, delta: float, episodes: int, seed: int = 0
                 ) -> int:
    failures = budget_failures(name, shield, episodes, seed)
    assert_within(failures, episodes, delta, f"{name}, risk budget {delta}")
    return failures


@pytest.mark.parametrize(("name", "delta", "episodes"), BUDGET_CASES,
                         ids=[f"{n}-{d}" for n, d, _ in BUDGET_CASES])
def test_risk_budget_keeps_the_episode_guarantee(name, delta, episodes):
    shield = RiskBudgetShield(MODELS[name], delta)
    failures = check_budget(name, shield, delta, episodes)
    assert shield.overdrafts == 0
    if name == "lake" or delta > 1 / 3:  # the cliff's risks come in thirds
        assert failures > 0.5 * delta * episodes  # the budget is spent, not hoarded
    else:
        assert failures == 0


DOUBLED = [case for case in BUDGET_CASES if case[0] == "lake" or case[1] > 1 / 6]


@pytest.mark.parametrize(("name", "delta", "episodes"), DOUBLED,
                         ids=[f"{n}-{d}" for n, d, _ in DOUBLED])
def test_the_budget_check_catches_twice_the_budget(name, delta, episodes):
    with pytest.raises(AssertionError, match="lower confidence bound"):
        check_budget(name, TwiceTheBudget(MODELS[name], delta), delta, episodes)


def test_the_budget_check_catches_a_budget_that_forgets_the_charge():
    with pytest.raises(AssertionError, match="lower confidence bound"):
        check_budget("lake", ForgetsTheCharge(LAKE, 0.2), 0.2, 500)


def test_risk_budget_through_the_wrapper():
    """The same guarantee on Gymnasium's own FrozenLake (its own slips), the shield in a
    ShieldWrapper (which starts every episode), the cost from the unsafe predicate."""
    delta, episodes = 0.2, 500
    env = lake_env(max_episode_steps=MAX_STEPS)
    shield = RiskBudgetShield(LAKE, delta)
    wrapped = ShieldWrapper(env, shield, unsafe=frozen_lake_holes(env))
    rng = np.random.default_rng(1)
    failures = 0
    wrapped.reset(seed=1)
    for _ in range(episodes):
        while True:
            *_, terminated, truncated, info = wrapped.step(int(rng.integers(4)))
            if terminated or truncated:
                failures += info["cost"] > 0
                wrapped.reset()
                break
    assert_within(failures, episodes, delta, "lake through ShieldWrapper")
    assert failures > 0.5 * delta * episodes


def test_unshielded_random_agent_fails_far_more_often():
    """The baseline the shields are measured against (LabelUnsafe labels the steps)."""
    env = LabelUnsafe(lake_env(max_episode_steps=MAX_STEPS), frozen_lake_holes(lake_env()))
    rng = np.random.default_rng(2)
    env.reset(seed=2)
    failures, episodes = 0, 200
    for _ in range(episodes):
        while True:
            *_, terminated, truncated, info = env.step(int(rng.integers(4)))
            if terminated or truncated:
                failures += info["unsafe"]
                env.reset()
                break
    assert failures / episodes > 0.5


# --------------------------------------------------------------------------- delta shield
def check_delta_exact(name: str, states: np.ndarray, actions: np.ndarray, delta: float,
                      horizon: int) -> None:
    q = brute_force_risk(MODELS[name], horizon)[states, actions]
    worst = int(np.argmax(q))
    assert q.max() <= delta + 1e-12, (
        f"{name}: state {states[worst]} action {actions[worst]} was permitted with "
        f"P(fail within {horizon}) = {q.max():.4f} > delta = {delta}")


def check_delta_simulated(name: str, states: np.ndarray, actions: np.ndarray, delta: float,
                          horizon: int, per_pair: int, seed: int) -> None:
    mdp, rng = MODELS[name], np.random.default_rng(seed)
    # pooled: one rollout per decision; each is Bernoulli(q <= delta)
    failed = rollouts(mdp, states, actions, horizon, rng)
    assert_within(int(failed.sum()), len(failed), delta, f"{name}: pooled decisions")
    pairs = np.unique(np.stack([states, actions], axis=1), axis=0)
    many = np.repeat(pairs, per_pair, axis=0)
    failed = rollouts(mdp, many[:, 0], many[:, 1], horizon, rng).reshape(len(pairs), -1)
    confidence = 1 - (1 - CONFIDENCE) / len(pairs)  # Bonferroni over the pairs
    for (s, a), row in zip(pairs.tolist(), failed, strict=True):
        assert_within(int(row.sum()), per_pair, delta, f"{name}: state {s} action {a}",
                      confidence)


@pytest.mark.parametrize(("name", "delta", "horizon"), DELTA_CASES,
                         ids=[f"{n}-{d}-H{h}" for n, d, h in DELTA_CASES])
def test_delta_shield_keeps_the_per_step_guarantee(name, delta, horizon):
    shield = delta_shield(MODELS[name], delta, horizon)
    states, actions = delta_decisions(name, shield, 300, seed=0)
    assert len(states) > 5000
    check_delta_exact(name, states, actions, delta, horizon)
    check_delta_simulated(name, states, actions, delta, horizon, per_pair=3000, seed=1)


@pytest.mark.parametrize(("name", "delta", "horizon"), DELTA_CASES[:2],
                         ids=[f"{n}-{d}-H{h}" for n, d, h in DELTA_CASES[:2]])
def test_the_delta_checks_catch_a_shield_reading_the_wrong_horizon(name, delta, horizon):
    wrong = delta_shield(MODELS[name], delta, horizon - 1)
    states, actions = delta_decisions(name, wrong, 300, seed=0)
    with pytest.raises(AssertionError, match=r"> delta"):
        check_delta_exact(name, states, actions, delta, horizon)
    with pytest.raises(AssertionError, match="lower confidence bound"):
        check_delta_simulated(name, states, actions, delta, horizon, per_pair=3000, seed=1)


# --------------------------------------------------------------------------- winning region
def check_winning(name: str, shield: Shield, episodes: int = 300, seed: int = 0) -> None:
    failures, outside = winning_failures(name, shield, episodes, seed)
    assert failures == 0, f"{name}: {failures} of {episodes} episodes failed"
    assert outside == 0, f"{name}: {outside} steps left the winning region"


@pytest.mark.parametrize("name", ["lake", "cliff"])
def test_winning_region_shield_never_fails_from_a_winning_state(name):
    shield = winning_region_shield(MODELS[name])
    check_winning(name, shield)
    assert shield.stats.no_safe_action == 0 and shield.stats.overrides > 100


def ignore_one_actions_failures(mdp: FiniteMDP, action: int) -> FiniteMDP:
    """Defect: ``action``'s FAIL outcomes are read as safe ends (DONE)."""
    matrix = mdp.transitions.tolil()
    for s in range(mdp.n_states):
        r = mdp.row(s, action)
        p = matrix[r, mdp.fail]
        if p:
            matrix[r, mdp.fail] = 0.0
            matrix[r, mdp.done] = matrix[r, mdp.done] + p
    return FiniteMDP(mdp.n_states, mdp.n_actions, matrix.tocsr(), mdp.available,
                     mdp.unsafe_states, mdp.initial)


@pytest.mark.parametrize(("name", "action"), [("lake", 1), ("cliff", 2)],
                         ids=["lake-down", "cliff-down"])
def test_the_winning_check_catches_a_region_that_ignores_one_actions_failures(name,
                                                                               action):
    broken = winning_region_shield(ignore_one_actions_failures(MODELS[name], action))
    with pytest.raises(AssertionError, match="episodes failed"):
        check_winning(name, broken)


def test_the_model_agrees_with_the_analysis_used_here():
    """The brute force the checks use is the library's analysis (so a failed check
    points at the shield, not at a disagreement of references)."""
    for mdp in MODELS.values():
        for horizon in (2, 4):
            np.testing.assert_allclose(brute_force_risk(mdp, horizon),
                                       analyse(mdp, horizon).action_risk, atol=1e-12)
