"""The shields built from a FiniteMDP: what each permits, against the analysis and the
brute force of :mod:`tests._support.mdps`; the risk budget's bookkeeping."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

from shieldkit import Shield
from shieldkit.agents import TabularAgent
from shieldkit.envs.transition_table import cliff_fall, frozen_lake_holes
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation import run_episodes
from shieldkit.formal import (
    FiniteMDP,
    IntervalRiskPredictor,
    MDPRiskPredictor,
    RelativeRiskPredictor,
    RiskBudgetShield,
    TransitionCounts,
    WinningRegionPredictor,
    analyse,
    delta_shield,
    relative_shield,
    winning_actions,
    winning_region,
    winning_region_shield,
)
from shieldkit.wrappers import ShieldWrapper, VectorShieldWrapper
from tests._support.mdps import brute_force_risk, random_mdp


def lake_env() -> gym.Env:
    return gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)


def lake() -> FiniteMDP:
    env = lake_env()
    return FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))


def cliff() -> FiniteMDP:
    return FiniteMDP.from_gymnasium(gym.make("CliffWalking-v1", is_slippery=True),
                                    cliff_fall)


def masks(shield: Shield, n_states: int) -> np.ndarray:
    return np.array([shield.action_mask(s) for s in range(n_states)])


def models(seed: int = 0, count: int = 25) -> list[FiniteMDP]:
    rng = np.random.default_rng(seed)
    return [lake(), cliff(), *(random_mdp(rng) for _ in range(count))]


def step_model(mdp: FiniteMDP, state: int, action: int, rng: np.random.Generator) -> int:
    """A column drawn from P(. | state, action): a state, FAIL or DONE."""
    outcomes = mdp.successors(state, action)
    cols = list(outcomes)
    return int(cols[rng.choice(len(cols), p=np.array(list(outcomes.values())))])


# --------------------------------------------------------------------------- delta
@pytest.mark.parametrize("horizon", [1, 3, 8, None])
def test_delta_shield_permits_exactly_the_actions_within_delta(horizon):
    for mdp in models():
        exact = brute_force_risk(mdp, horizon) if mdp.n_states < 8 else None
        q = analyse(mdp, horizon).action_risk
        for delta in (0.0, 0.05, 0.2, 0.5, 1.0):
            shield = delta_shield(mdp, delta, horizon)
            assert shield.is_precomputed and shield.threshold == delta
            assert isinstance(shield.predictor, MDPRiskPredictor)
            permitted = masks(shield, mdp.n_states)
            np.testing.assert_array_equal(permitted, q <= delta)
            if exact is not None:  # away from the boundary, the brute force agrees
                clear = np.abs(exact - delta) > 1e-9
                np.testing.assert_array_equal(permitted[clear], (exact <= delta)[clear])
            np.testing.assert_array_equal(shield.risk(0), q[0])


def test_delta_shield_replaces_a_blocked_proposal_by_a_permitted_action():
    mdp = lake()
    q = analyse(mdp, 3).action_risk
    shield = delta_shield(mdp, 0.05, 3)
    prefs = np.array([0.0, 1.0, 2.0, 3.0])
    for s in range(mdp.n_states):
        for a in range(4):
            decision = shield.decide(s, a, preferences=prefs)
            if q[s, a] <= 0.05:
                assert decision.action == a and not decision.overridden
            elif (q[s] <= 0.05).any():
                assert q[s, decision.action] <= 0.05 and decision.overridden
                best = max(np.flatnonzero(q[s] <= 0.05))  # the most preferred permitted
                assert decision.action == best
            else:
                assert decision.no_safe_action and q[s, decision.action] == q[s].min()
    least = delta_shield(mdp, 0.05, 3, fallback="least-risky")
    assert least.fallback.name == "least-risky"


def test_delta_shield_validation_names_delta():
    with pytest.raises(InvalidInputError, match=r"delta == 1\.5"):
        delta_shield(lake(), 1.5, 2)


# --------------------------------------------------------------------------- relative
@pytest.mark.parametrize("horizon", [2, None])
def test_relative_shield_rule(horizon):
    """Permitted iff P(safe | s, a) >= lam * max over the available a' of P(safe | s, a')
    (checked for available actions, away from float ties)."""
    for mdp in models(1):
        q = analyse(mdp, horizon).action_risk
        best_safe = np.where(mdp.available, 1.0 - q, -np.inf).max(axis=1)
        for lam in (0.0, 0.5, 0.9, 0.99, 1.0):
            shield = relative_shield(mdp, lam, horizon)
            assert shield.is_precomputed and shield.threshold == pytest.approx(1 - lam)
            assert isinstance(shield.predictor, RelativeRiskPredictor)
            permitted = masks(shield, mdp.n_states)
            margin = (1.0 - q) - lam * best_safe[:, None]
            clear = mdp.available & (np.abs(margin) > 1e-9)
            np.testing.assert_array_equal(permitted[clear], (margin >= 0)[clear])
            # the safest action is always permitted; lam = 0 permits every action
            v = np.where(mdp.available, q, np.inf).min(axis=1)
            assert permitted[mdp.available & (q == v[:, None])].all()
            if lam == 0.0:
                assert permitted.all()
            if lam == 1.0:
                np.testing.assert_array_equal(permitted[mdp.available],
                                              (q == v[:, None])[mdp.available])


def test_relative_shield_where_everything_fails():
    """v(s) = 1: no action is safer than another, every action is permitted."""
    mdp = FiniteMDP.from_outcomes(1, 2, [0, 1], [1, 1], [1.0, 1.0])
    assert masks(relative_shield(mdp, 0.9), 1).tolist() == [[True, True]]
    with pytest.raises(InvalidInputError, match=r"lam == 1\.5"):
        relative_shield(mdp, 1.5)


# --------------------------------------------------------------------------- winning region
def test_winning_region_shield_permits_the_winning_actions():
    for mdp in models(2):
        shield = winning_region_shield(mdp)
        assert shield.is_precomputed and isinstance(shield.predictor, WinningRegionPredictor)
        permitted = masks(shield, mdp.n_states)
        np.testing.assert_array_equal(permitted, winning_actions(mdp))
        region = winning_region(mdp)
        assert not permitted[~region].any()
        assert permitted[region].any(axis=1).all()
        np.testing.assert_array_equal(analyse(mdp).action_risk[permitted], 0.0)


def test_predictors_need_no_data_and_are_not_saved(tmp_path):
    mdp = lake()
    predictor = MDPRiskPredictor(mdp, 3)
    assert predictor.fit() is predictor and predictor.n_observations == 64
    np.testing.assert_array_equal(predictor.predict_proba(np.array([[0.0], [18.0]]), [1, 2]),
                                  analyse(mdp, 3).action_risk[[0, 18], [1, 2]])
    with pytest.raises(InvalidInputError, match="states must be state indices"):
        predictor.predict_proba(np.array([[64.0]]), [0])
    with pytest.raises(Exception, match="not saved"):
        delta_shield(mdp, 0.1, 3).save(tmp_path / "shield")
    with pytest.raises(InvalidInputError, match="must be a FiniteMDP"):
        MDPRiskPredictor("lake").fit()


# --------------------------------------------------------------------------- risk budget
def test_budget_starts_at_max_of_delta_and_the_start_risk():
    mdp = lake()
    v = analyse(mdp).state_risk
    shield = RiskBudgetShield(mdp, 0.01)
    assert shield.budget is None and shield.episode_bound is None and shield.episodic
    with pytest.raises(InvalidInputError, match="start_episode"):
        shield.decide(0, 0)
    shield.start_episode(0)
    assert shield.budget == shield.episode_bound == 0.01  # v(0) = 0
    risky = int(np.flatnonzero((v > 0.01) & (v < 1))[0])
    shield.start_episode(risky)
    assert shield.budget == shield.episode_bound == v[risky]
    shield.start_episode(np.int64(0))
    assert shield.budget == 0.01


@pytest.mark.parametrize("delta", [0.0, 0.02, 0.2, 1.0])
@pytest.mark.parametrize("name", ["lake", "cliff", "random"])
def test_budget_updates_as_documented(name, delta):
    """On walks with arbitrary proposals: every executed action fits the budget, the
    budget after a step to s' (observed) is min(1, v(s') + b - q(s, a)), v(s') <= b <= 1,
    and questions in between charge nothing."""
    rng = np.random.default_rng(int(delta * 100))
    mdp = {"lake": lake, "cliff": cliff}.get(name, lambda: random_mdp(rng, 5, 3))()
    result = analyse(mdp)
    q, v = result.action_risk, result.state_risk
    shield = RiskBudgetShield(mdp, delta)
    starts = np.flatnonzero(~mdp.unsafe_states)
    for _ in range(30):
        s = int(rng.choice(starts))
        shield.start_episode(s)
        budget = max(delta, v[s])
        assert shield.budget == budget
        for _ in range(40):
            proposal = int(rng.integers(mdp.n_actions))
            decision = shield.decide(s, proposal)
            assert shield.budget == budget
            np.testing.assert_array_equal(decision.permitted,
                                          (q[s] <= budget) & mdp.available[s])
            a = decision.action
            assert q[s, a] <= budget and not decision.no_safe_action
            assert decision.overridden == (a != proposal)
            nxt = step_model(mdp, s, a, rng)
            if nxt >= mdp.n_states:
                break
            shield.action_mask(nxt)  # a question charges nothing: observe does
            assert shield.budget == budget
            shield.observe(s, a, nxt)
            expected = min(1.0, v[nxt] + (budget - q[s, a]))
            assert shield.budget == pytest.approx(expected, abs=1e-15)
            assert shield.budget_at() == shield.budget
            budget = shield.budget
            assert 0.0 <= v[nxt] <= budget <= 1.0
            s = nxt
    assert shield.overdrafts == 0


def test_an_environment_mask_that_removes_every_fitting_action_overdrafts():
    mdp = lake()
    q, v = analyse(mdp).action_risk, analyse(mdp).state_risk
    shield = RiskBudgetShield(mdp, 0.0)
    s = 18  # v(18) > 0: only the safest action fits
    shield.start_episode(s)
    fits = q[s] <= shield.budget
    decision = shield.decide(s, 0, action_mask=~fits)
    assert decision.no_safe_action and not fits[decision.action]
    nxt = next(iter(c for c in mdp.successors(s, decision.action) if c < 64))
    shield.action_mask(nxt)
    assert shield.overdrafts == 0  # a question charges nothing
    shield.observe(s, decision.action, nxt)
    assert shield.overdrafts == 1
    assert shield.budget == min(1.0, v[nxt])  # the slack is clamped at 0: never negative


def test_budget_refuses_a_second_decision_before_the_step_is_observed_and_a_horizon():
    mdp = lake()
    shield = RiskBudgetShield(mdp, 0.1)
    with pytest.raises(InvalidInputError, match=r"env == 0 has no episode"):
        shield.decide(0, 0)
    shield.start_episode(0)
    shield.decide(0, 0)
    with pytest.raises(InvalidInputError, match="observe"):
        shield.decide(0, 0)  # the budget would be stale: fail closed
    with pytest.raises(InvalidInputError, match="observe"):
        shield.decide_batch([0], [0])
    shield.observe(0, 0, 0)
    shield.decide(0, 1)
    with pytest.raises(InvalidInputError, match="horizon=None"):
        RiskBudgetShield(MDPRiskPredictor(mdp, 5), 0.1)
    with pytest.raises(InvalidInputError, match=r"delta == 1\.5"):
        RiskBudgetShield(mdp, 1.5)


def test_budget_batches_keep_one_budget_per_sub_environment():
    """decide_batch with one row per sub-environment makes the decisions of one shield
    per sub-environment driven through the same steps."""
    mdp = lake()
    rng = np.random.default_rng(11)
    n = 3
    batch = RiskBudgetShield(mdp, 0.05)
    singles = [RiskBudgetShield(mdp, 0.05) for _ in range(n)]
    states = [0, 0, 0]
    for i in range(n):
        batch.start_episode(0, env=i)
        singles[i].start_episode(0)
    for _ in range(60):
        proposals = rng.integers(4, size=n)
        decided = batch.decide_batch(states, proposals)
        for i in range(n):
            alone = singles[i].decide(states[i], int(proposals[i]))
            assert decided.action[i] == alone.action
            np.testing.assert_array_equal(decided.permitted[i], alone.permitted)
            nxt = step_model(mdp, states[i], alone.action, rng)
            if nxt >= 64:
                nxt = 0
                batch.start_episode(0, env=i)
                singles[i].start_episode(0)
            else:
                batch.observe(states[i], alone.action, nxt, env=i)
                singles[i].observe(states[i], alone.action, nxt)
            assert batch.budget_at(env=i) == singles[i].budget
            states[i] = nxt


def test_vector_wrapper_runs_a_budget_per_sub_environment():
    """A vectorised FrozenLake under one RiskBudgetShield: every executed action fits
    its own sub-environment's budget, as the per-env budget says."""
    mdp = lake()
    q = analyse(mdp).action_risk
    vector = gym.make_vec("FrozenLake-v1", num_envs=2, vectorization_mode="sync",
                          map_name="8x8", is_slippery=True)
    shield = RiskBudgetShield(mdp, 0.05)
    wrapped = VectorShieldWrapper(vector, shield)
    obs, _ = wrapped.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(200):
        budgets = [shield.budget_at(env=i) for i in range(2)]
        obs_before = obs
        obs, *_, info = wrapped.step(rng.integers(4, size=2))
        for i in range(2):
            if not info["shield"]["autoreset"][i]:
                assert q[obs_before[i], info["shield"]["executed"][i]] <= budgets[i] + 1e-12
    assert shield.overdrafts == 0
    wrapped.close()


def test_budget_on_a_learned_interval_model():
    counts = TransitionCounts.from_transitions(2, 2, [0] * 50 + [1] * 50, [0] * 50 + [1] * 50,
                                               [1] * 50 + [1] * 50, [False] * 100,
                                               [False] * 50 + [True] * 50)
    predictor = IntervalRiskPredictor(counts, alpha=0.05)
    shield = RiskBudgetShield(predictor, 0.3)
    shield.start_episode(0)
    q = predictor.risk_table_
    assert q[0, 1] == 1.0 and q[1, 0] == 1.0  # never seen
    assert shield.budget == max(0.3, q[0].min())
    assert shield.action_mask(0).tolist() == [True, False]
    with pytest.raises(InvalidInputError, match="horizon=None"):
        RiskBudgetShield(IntervalRiskPredictor(counts, horizon=3), 0.3)


class CountingBudget(RiskBudgetShield):
    """Records every start_episode call."""

    def start_episode(self, observation, *, env=0):
        self.starts = [*getattr(self, "starts", []), int(observation)]
        super().start_episode(observation, env=env)


def test_shield_wrapper_starts_every_episode():
    env = lake_env()
    shield = CountingBudget(lake(), 0.05)
    wrapped = ShieldWrapper(env, shield, unsafe=frozen_lake_holes(env))
    rng = np.random.default_rng(0)
    wrapped.reset(seed=0)
    episodes = 1
    for _ in range(300):
        *_, terminated, truncated, _ = wrapped.step(int(rng.integers(4)))
        assert shield.budget is not None and shield.budget >= 0
        if terminated or truncated:
            wrapped.reset()
            episodes += 1
            assert shield.budget == 0.05 and shield.episode_bound == 0.05
    assert len(shield.starts) == episodes > 1


def test_run_episodes_starts_every_episode():
    env = lake_env()
    shield = CountingBudget(lake(), 0.05)
    log = run_episodes(env, TabularAgent(64, 4, seed=0), episodes=4, seed=0, shield=shield,
                       max_steps=20)
    assert len(shield.starts) == 4 == len(log.steps)


@pytest.mark.parametrize("clone", [copy.copy, copy.deepcopy,
                                   lambda s: pickle.loads(pickle.dumps(s))],
                         ids=["copy", "deepcopy", "pickle"])
def test_copies_keep_the_budget(clone):
    mdp = lake()
    shield = RiskBudgetShield(mdp, 0.2)
    shield.start_episode(0)
    rng = np.random.default_rng(4)
    s = 0
    for _ in range(12):  # a walk that spends some budget
        a = shield.decide(s, int(rng.integers(4))).action
        nxt = step_model(mdp, s, a, rng)
        if nxt >= 64:
            shield.start_episode(0)
            nxt = 0
        else:
            shield.observe(s, a, nxt)
        s = nxt
    other = clone(shield)
    assert (other.budget, other.episode_bound, other.delta) == (
        shield.budget, shield.episode_bound, shield.delta)
    mine, theirs = shield.decide(s, 1), other.decide(s, 1)
    assert (mine.action, mine.overridden) == (theirs.action, theirs.overridden)
    shield.observe(s, mine.action, s)
    other.observe(s, theirs.action, s)
    assert other.budget == shield.budget
    kept = shield.budget
    other.start_episode(18)
    assert shield.budget == kept and other.budget != kept  # independent from here on


def test_budget_batch_scores_agree_with_the_budget():
    mdp = lake()
    result = analyse(mdp)
    s = int(np.flatnonzero((result.state_risk == 0) & (result.action_risk > 0).any(axis=1))[0])
    shield = RiskBudgetShield(mdp, 0.0)
    shield.start_episode(s)  # budget 0 in a winning state: its risky actions are blocked
    mask = shield.action_mask(s)
    np.testing.assert_array_equal(mask, result.action_risk[s] == 0)
    _, permitted = shield.score_observations([s])
    np.testing.assert_array_equal(permitted[0], mask)  # got every action permitted


def test_budget_decide_with_scores_is_charged_like_any_step():
    mdp = lake()
    q, v = analyse(mdp).action_risk, analyse(mdp).state_risk
    shield = RiskBudgetShield(mdp, 0.5)
    s, a = 26, 1
    shield.start_episode(s)  # v(26) > 0; let the budget cover a risky action
    risk, permitted = shield.score(s)
    assert permitted[a] and q[s, a] > v[s]
    assert shield.decide(s, a, scores=(risk, permitted)).action == a
    nxt = next(c for c in mdp.successors(s, a) if c < 64)
    shield.observe(s, a, nxt)
    assert shield.budget == pytest.approx(min(1.0, v[nxt] + 0.5 - q[s, a]))  # got 0.5


def _walk_to_a_charging_step(shield, mdp):
    """Start an episode in a state with a step whose charge changes the mask of the state
    it leads to; return (state, action, next state)."""
    result = analyse(mdp)
    q, v = result.action_risk, result.state_risk
    for s in range(mdp.n_states):
        budget = max(shield.delta, v[s])
        for a in np.flatnonzero((q[s] <= budget) & mdp.available[s]).tolist():
            for nxt in (c for c in mdp.successors(s, a) if c < mdp.n_states):
                after = min(1.0, v[nxt] + budget - q[s, a])
                if ((q[nxt] <= after) != (q[nxt] <= budget)).any():
                    shield.start_episode(s)
                    return s, a, nxt
    raise AssertionError("no such step")


def test_budget_queries_have_no_side_effects():
    """score, risk, action_mask, safe_actions, score_observations and budget_at charge
    nothing: asked twice they answer the same, the budget and the counters do not move,
    and the decisions are those of a shield never asked; observe charges."""
    mdp = lake()
    q = analyse(mdp).action_risk
    asked, fresh = RiskBudgetShield(mdp, 0.3), RiskBudgetShield(mdp, 0.3)
    s, a, nxt = _walk_to_a_charging_step(asked, mdp)
    assert _walk_to_a_charging_step(fresh, mdp) == (s, a, nxt)
    before = (asked.budget, asked.overdrafts, asked.stats.as_dict())
    first = asked.score(nxt)
    for _ in range(2):
        risk, permitted = asked.score(nxt)
        np.testing.assert_array_equal(risk, first[0])
        np.testing.assert_array_equal(permitted, first[1])
        np.testing.assert_array_equal(asked.action_mask(nxt), first[1])
        np.testing.assert_array_equal(asked.safe_actions(nxt), np.flatnonzero(first[1]))
        np.testing.assert_array_equal(asked.risk(nxt), first[0])
        np.testing.assert_array_equal(asked.score_observations([nxt])[1][0], first[1])
        assert asked.budget_at() == asked.budget_at()
    assert (asked.budget, asked.overdrafts, asked.stats.as_dict()) == before
    np.testing.assert_array_equal(first[1], q[nxt] <= asked.budget)
    for shield in (asked, fresh):
        shield.decide(s, a)
        shield.observe(s, a, nxt)
    assert asked.budget == fresh.budget != before[0]  # observe charged the step
    for proposal in range(4):  # the same decisions as the shield never asked
        mine, theirs = copy.copy(asked).decide(nxt, proposal), copy.copy(fresh).decide(
            nxt, proposal)
        assert (mine.action, mine.overridden) == (theirs.action, theirs.overridden)
        np.testing.assert_array_equal(mine.permitted, theirs.permitted)
