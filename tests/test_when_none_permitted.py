"""``Shield(..., when_none_permitted=...)``: what a shield executes when it permits no
action, the same in every path (decide live and precomputed, decide_scored,
decide_batch, the single and vector wrappers, the risk budget), counted, saved."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from shieldkit import Shield, load_shield
from shieldkit.errors import InvalidInputError, PersistenceError
from shieldkit.features import DiscreteIndex
from shieldkit.persistence import read_archive, write_archive
from shieldkit.predictors import EffectPredictor
from shieldkit.wrappers import ShieldWrapper, VectorShieldWrapper

#: Risk per (state, action): state 0 permits nothing (least risky: 1), state 1 permits
#: 0, 2 and 3, state 2 has every risk 1 (a learned table before an unseen object).
TABLE = np.array([[0.9, 0.8, 0.95, 0.99],
                  [0.1, 0.9, 0.2, 0.3],
                  [1.0, 1.0, 1.0, 1.0]])
NOTHING, SOME, ALL_ONE = 0, 1, 2
DECLARED = 3  # the riskiest action of state 0: only a declaration can make it executed


class TableRisk(EffectPredictor):
    """Risks looked up by state index (a test backend, saved as its parameters); NaN
    everywhere if ``broken``."""

    def __init__(self, table=None, broken=False):
        self.table = table
        self.broken = broken

    def _fit(self, states, actions, unsafe):
        pass

    def _get_arrays(self):
        return {}

    def _set_arrays(self, arrays, extra):
        pass

    def _predict_proba(self, states, actions):
        if self.broken:
            return np.full(len(states), np.nan)
        return np.asarray(self.table)[states[:, 0].astype(int), actions]


def predictor(broken=False):
    states = np.arange(3, dtype=np.float64).repeat(4)[:, None]
    return TableRisk(TABLE.tolist(), broken).fit(states, np.tile(np.arange(4), 3), np.zeros(12))


def shield(precompute=True, broken=False, **kwargs):
    return Shield(predictor(broken), features=DiscreteIndex(3), precompute=precompute,
                  **kwargs)


BOTH = pytest.mark.parametrize("precompute", [True, False], ids=["precomputed", "live"])


# --------------------------------------------------------------------------- the default
@BOTH
def test_least_risky_is_the_default_and_executes_a_tied_proposal(precompute):
    guard = shield(precompute)
    assert guard.is_precomputed == precompute and guard.when_none_permitted == "least-risky"
    decision = guard.decide(NOTHING, 2)
    assert (decision.action, decision.overridden, decision.no_safe_action) == (1, True, True)
    # Every risk 1: the least risky action is the proposal itself: nothing is protected.
    decision = guard.decide(ALL_ONE, 2)
    assert (decision.action, decision.overridden, decision.no_safe_action) == (2, False, True)
    assert guard.stats.as_dict() == {"decisions": 2, "overrides": 1, "no_safe_action": 2,
                                     "predictor_failures": 0, "fallback_rejections": 0}


# --------------------------------------------------------------------------- a declared action
@BOTH
def test_a_declared_action_is_executed_when_nothing_is_permitted(precompute):
    guard = shield(precompute, when_none_permitted=DECLARED)
    for state, proposal in [(NOTHING, 2), (ALL_ONE, 2), (NOTHING, DECLARED), (ALL_ONE, 0)]:
        decision = guard.decide(state, proposal)
        assert decision.action == DECLARED and decision.no_safe_action
        assert decision.overridden == (proposal != DECLARED)
        assert not decision.permitted.any()
    assert guard.stats.as_dict() == {"decisions": 4, "overrides": 3, "no_safe_action": 4,
                                     "predictor_failures": 0, "fallback_rejections": 0}
    plain = shield(precompute)
    for proposal in range(4):  # where something is permitted nothing changes
        assert guard.decide(SOME, proposal)[:2] == plain.decide(SOME, proposal)[:2]
        assert (guard.decide(SOME, proposal, preferences=np.arange(4.0))[:2]
                == plain.decide(SOME, proposal, preferences=np.arange(4.0))[:2])


@BOTH
def test_the_declared_action_in_every_path_of_a_shield(precompute):
    guard = shield(precompute, when_none_permitted=DECLARED)
    risk, permitted = guard.score(NOTHING)
    assert guard.decide(NOTHING, 1, scores=(risk, permitted)).action == DECLARED
    mask = np.array([True, True, False, True])
    assert guard.decide(ALL_ONE, 0, action_mask=mask).action == DECLARED
    assert guard.decide(ALL_ONE, 0, preferences=np.arange(4.0)).action == DECLARED
    batch = guard.decide_batch([NOTHING, SOME, ALL_ONE], [2, 1, 0])
    assert batch.action.tolist() == [DECLARED, 0, DECLARED]
    assert batch.no_safe_action.tolist() == [True, False, True]
    assert guard.stats.no_safe_action == 5 and guard.stats.fallback_rejections == 0


@BOTH
def test_a_declared_action_the_environment_masks_is_replaced_and_counted(precompute):
    guard = shield(precompute, when_none_permitted=DECLARED)
    mask = np.array([True, True, True, False])
    for _ in range(2):  # the precomputed entry counts its rejection at every use
        decision = guard.decide(NOTHING, 2, action_mask=mask)
        assert (decision.action, decision.no_safe_action) == (1, True)  # the least risky
        assert guard.decide(ALL_ONE, 2, action_mask=mask).action == 2  # the tied proposal
    assert guard.stats.fallback_rejections == 4 and guard.stats.no_safe_action == 4


def test_a_declared_action_is_executed_when_the_predictor_fails():
    """No risk known: the default asks the fallback among the available actions (never
    the proposal just because it was proposed); a declared action is executed."""
    declared = shield(broken=True, when_none_permitted=DECLARED)
    assert not declared.is_precomputed  # a failing predictor is scored live
    decision = declared.decide(SOME, 0)
    assert (decision.action, decision.no_safe_action) == (DECLARED, True)
    assert np.isnan(decision.risk).all() and declared.stats.predictor_failures == 1
    default = shield(broken=True, fallback="fixed:2")
    assert default.decide(SOME, 0).action == 2


# --------------------------------------------------------------------------- a callable
class Recorder:
    """A rule that records its calls and answers ``answer`` (or raises)."""

    def __init__(self, answer):
        self.answer = answer
        self.calls = []

    def __call__(self, state, proposed, risk):
        self.calls.append((state, proposed, risk.tolist()))
        risk[:] = 0.0  # a copy: the decision's risk must not change
        if isinstance(self.answer, Exception):
            raise self.answer
        return self.answer


@BOTH
def test_a_callable_chooses_and_is_asked_every_time(precompute):
    rule = Recorder(np.int64(DECLARED))
    guard = shield(precompute, when_none_permitted=rule)
    for _ in range(2):
        decision = guard.decide(NOTHING, 2)
        assert (decision.action, decision.no_safe_action) == (DECLARED, True)
        assert decision.risk.tolist() == TABLE[NOTHING].tolist()
    assert rule.calls == [(NOTHING, 2, TABLE[NOTHING].tolist())] * 2
    assert guard.decide(SOME, 1).action == 0 and len(rule.calls) == 2  # not asked
    batch = guard.decide_batch([ALL_ONE], [1])
    assert batch.action.tolist() == [DECLARED] and rule.calls[-1][:2] == (ALL_ONE, 1)
    assert guard.stats.fallback_rejections == 0 and guard.stats.no_safe_action == 3


@BOTH
@pytest.mark.parametrize("answer", [True, 1.0, 7, -1, "left", None, RuntimeError("boom"),
                                    "masked"],
                         ids=["bool", "float", "out-of-range", "negative", "string", "none",
                              "raises", "unavailable"])
def test_a_callables_answer_is_checked(precompute, answer):
    masked = answer == "masked"
    guard = shield(precompute, when_none_permitted=Recorder(DECLARED if masked else answer))
    mask = np.array([True, True, True, not masked])
    decision = guard.decide(NOTHING, 2, action_mask=mask)
    assert (decision.action, decision.no_safe_action) == (1, True)  # the least risky
    assert guard.decide(ALL_ONE, 2, action_mask=mask).action == 2  # the tied proposal
    assert guard.stats.fallback_rejections == 2


# --------------------------------------------------------------------------- masks
@BOTH
def test_masks_say_what_is_safe_and_what_would_be_executed(precompute):
    cases = {"least-risky": ([False, True, False, False], [True, True, True, True]),
             DECLARED: ([False, False, False, True],) * 2,
             Recorder(0): ([True, False, False, False],) * 2}
    for rule, (nothing, all_one) in cases.items():
        guard = shield(precompute, when_none_permitted=rule)
        for state, expected in ((NOTHING, nothing), (ALL_ONE, all_one)):
            assert not guard.action_mask(state).any()  # nothing is safe: all False, as before
            assert guard.safe_actions(state).tolist() == []
            risk, _ = guard.score(state)
            assert guard.none_permitted_mask(state, risk).tolist() == expected
    guard = shield(precompute, when_none_permitted=DECLARED)
    unavailable = np.array([True, True, True, False])
    assert guard.none_permitted_mask(NOTHING, TABLE[NOTHING], unavailable).tolist() == [
        False, True, False, False]  # the least risky available one
    with pytest.raises(InvalidInputError, match=r"risk has shape \(3,\), expected \(4,\)"):
        guard.none_permitted_mask(NOTHING, TABLE[NOTHING][:3])
    answers = shield(precompute, when_none_permitted=lambda s, p, r: p)  # echo the proposal
    assert answers.none_permitted_mask(ALL_ONE, TABLE[ALL_ONE], unavailable).tolist() == [
        True, True, True, False]


class ThreeStates(gym.Env):
    """Observations 0, 1, 2 in turn whatever the action; 4 actions."""

    observation_space = spaces.Discrete(3)
    action_space = spaces.Discrete(4)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = 0
        return self.state, {}

    def step(self, action):
        self.state = (self.state + 1) % 3
        return self.state, 0.0, False, False, {}


@BOTH
def test_wrappers_execute_and_mask_the_declared_action(precompute):
    for rule, executed in (("least-risky", [1, 0, 2]), (DECLARED, [DECLARED, 0, DECLARED])):
        env = ShieldWrapper(ThreeStates(), shield(precompute, when_none_permitted=rule))
        env.reset(seed=0)
        masks, steps = [], []
        for _ in range(3):
            masks.append(env.action_masks().tolist())
            _, _, _, _, info = env.step(2 if env.unwrapped.state != SOME else 1)
            steps.append((info["shield"]["executed"], info["shield"]["no_safe_action"]))
        assert [a for a, _ in steps] == executed
        assert [flag for _, flag in steps] == [True, False, True]
        if rule == DECLARED:
            assert masks[0] == masks[2] == [False, False, False, True]
        vector = VectorShieldWrapper(gym.vector.SyncVectorEnv([ThreeStates] * 2),
                                     shield(precompute, when_none_permitted=rule))
        vector.reset(seed=0)
        assert vector.action_masks().tolist() == [masks[0]] * 2
        _, _, _, _, info = vector.step(np.array([2, 0]))
        assert info["shield"]["executed"].tolist() == [executed[0]] * 2
        assert info["shield"]["no_safe_action"].tolist() == [True, True]


def test_the_risk_budget_uses_the_rule_when_a_mask_removes_every_fitting_action():
    from shieldkit.formal import FiniteMDP, RiskBudgetShield, analyse

    # One state; action 0 never fails, 1 and 2 fail half the time.
    mdp = FiniteMDP.from_outcomes(1, 3, [0, 1, 1, 2, 2], [0, 0, 1, 0, 1],
                                  [1.0, 0.5, 0.5, 0.5, 0.5])
    assert analyse(mdp).action_risk[0].tolist() == [0.0, 0.5, 0.5]
    for rule, executed in (("least-risky", 1), (2, 2)):
        budget = RiskBudgetShield(mdp, 0.0, when_none_permitted=rule)
        budget.start_episode(0)
        decision = budget.decide(0, 1, action_mask=np.array([False, True, True]))
        assert (decision.action, decision.no_safe_action) == (executed, True)


# --------------------------------------------------------------------------- the rest
@pytest.mark.parametrize("spec", [True, -1, 4, 1.0, "fixed:3", "nope", None, [3]],
                         ids=repr)
def test_invalid_rules_are_rejected_naming_the_argument(spec):
    with pytest.raises(InvalidInputError, match=r"when_none_permitted == .*must be "
                                                r"'least-risky', an action in \[0, 4\)"):
        shield(when_none_permitted=spec)


def test_repr_names_a_rule_other_than_the_default():
    assert "when_none_permitted" not in repr(shield())
    assert repr(shield(when_none_permitted=np.int64(3))).endswith(
        ", when_none_permitted=3)")
    assert shield(when_none_permitted=np.int64(3)).when_none_permitted == 3


def test_save_and_load_a_declared_action(tmp_path):
    guard = shield(when_none_permitted=DECLARED)
    loaded = load_shield(guard.save(tmp_path / "s.npz"))
    assert loaded.when_none_permitted == DECLARED
    assert loaded.decide(NOTHING, 2).action == DECLARED
    again = load_shield(tmp_path / "s.npz", when_none_permitted="least-risky")
    assert again.decide(NOTHING, 2).action == 1


def test_a_callable_rule_cannot_be_saved_but_can_be_given_when_loading(tmp_path):
    rule = Recorder(DECLARED)
    with pytest.raises(PersistenceError, match=r"when_none_permitted == .*Recorder.* cannot "
                                               r"be saved as data.*when_none_permitted=\.\.\."):
        shield(when_none_permitted=rule).save(tmp_path / "s.npz")
    assert not (tmp_path / "s.npz").exists()
    path = shield().save(tmp_path / "s.npz")
    assert load_shield(path, when_none_permitted=rule).decide(NOTHING, 2).action == DECLARED


def test_files_without_the_rule_load_with_the_default_and_a_bad_rule_is_named(tmp_path):
    path = shield(when_none_permitted=DECLARED).save(tmp_path / "s.npz")
    header, arrays = read_archive(path, kind="shield")
    header = {k: v for k, v in header.items() if k not in ("format", "format_version",
                                                           "arrays")}
    write_archive(path, {k: v for k, v in header.items() if k != "when_none_permitted"},
                  arrays)
    assert load_shield(path).when_none_permitted == "least-risky"  # a file of 0.2 and before
    for bad in (9, True, [3], "left"):
        write_archive(path, {**header, "when_none_permitted": bad}, arrays)
        with pytest.raises(PersistenceError, match="corrupted header: when_none_permitted"):
            load_shield(path)
