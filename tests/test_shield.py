"""The Shield: decisions, thresholds, fallbacks, fail-closed scoring, counters."""

from __future__ import annotations

import numpy as np
import pytest

from shieldkit import (
    BestPreferred,
    DiscreteIndex,
    FixedAction,
    Identity,
    LeastRisky,
    RandomPermitted,
    Shield,
    ShieldStats,
    UserFallback,
    make_fallback,
)
from shieldkit.envs import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.errors import BackendContractError, InvalidInputError, NotFittedError
from shieldkit.fallback import least_risky
from shieldkit.predictors import (
    EffectPredictor,
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
)
from shieldkit.shield import check_n_actions

START, GOAL = 36, 47  # of the 12x4 grid
RIGHT = 1


# --------------------------------------------------------------------------- helpers
class FixedRisk(EffectPredictor):
    """Risk per action given by hand, the same in every state (a test backend)."""

    def __init__(self, row=(0.9, 0.1, 0.2, 0.3)):
        self.row = row

    def _fit(self, states, actions, unsafe):
        pass

    def _predict_proba(self, states, actions):
        return np.asarray(self.row, dtype=np.float64)[actions]


def fixed(risk, n_features=1):
    states = np.zeros((4, n_features))
    return FixedRisk(risk).fit(states, np.arange(len(risk)), np.zeros(len(risk)))


class Faulty(EffectPredictor):
    """Scores 0.1 everywhere except for ``bad_action`` (or in ``bad_state``)."""

    def __init__(self, mode="nan", bad_action=1, bad_state=5):
        self.mode = mode
        self.bad_action = bad_action
        self.bad_state = bad_state

    def _fit(self, states, actions, unsafe):
        pass

    def _predict_proba(self, states, actions):
        if self.mode == "raise":
            if np.any(states[:, 0] == self.bad_state):
                raise RuntimeError("backend crashed")
            return np.full(len(states), 0.1)
        value = {"nan": np.nan, "high": 1.5, "negative": -0.5, "inf": np.inf}[self.mode]
        return np.where(actions == self.bad_action, value, 0.1)


def faulty(mode):
    cells = np.arange(12, dtype=np.float64)[:, None]
    return Faulty(mode).fit(cells, np.arange(12) % 4, np.zeros(12))


def oracle_shield(**kwargs):
    return Shield(OraclePredictor(CliffWalkingModel(12, 4)),
                  features=GridFeatures(12, 4, "index"), **kwargs)


def cliff_data(width=6, height=4, encoding="local"):
    grid = CliffGrid(width, height)
    cells, actions = np.nonzero(grid.available)
    return (GridFeatures(width, height, encoding).transform(cells), actions,
            grid.unsafe[cells, actions])


# --------------------------------------------------------------------------- decisions
def test_permitted_action_passes_through_unchanged():
    shield = oracle_shield()
    decision = shield.decide(25, 0)  # row 2, col 1: down is the cliff
    assert decision.action == 0 and decision.proposed == 0
    assert not decision.overridden and not decision.no_safe_action
    np.testing.assert_array_equal(decision.risk, [0, 0, 1, 0])
    assert decision.permitted.tolist() == [True, True, False, True]
    assert isinstance(decision.action, int)


def test_blocked_action_is_replaced():
    shield = oracle_shield()
    decision = shield.decide(START, RIGHT, preferences=[0.0, 9.0, 0.0, 1.0])
    assert decision.proposed == RIGHT and decision.overridden
    assert decision.action == 3  # highest preference among permitted (0, 2, 3)
    assert decision.permitted.tolist() == [True, False, True, True]
    assert decision.risk[RIGHT] == 1.0
    assert shield.stats.overrides == 1 and shield.stats.decisions == 1


def test_one_predictor_call_scores_every_action():
    calls = []

    class Counting(FixedRisk):
        def _predict_proba(self, states, actions):
            calls.append(len(states))
            return super()._predict_proba(states, actions)

    predictor = Counting().fit(np.zeros((4, 1)), np.arange(4), np.zeros(4))
    shield = Shield(predictor, precompute=False)
    calls.clear()
    shield.decide([0.0], 0)
    assert calls == [4]


# --------------------------------------------------------------------------- threshold
def test_threshold_is_inclusive():
    predictor = fixed([0.7, np.nextafter(0.7, 1), 0.0, 1.0])
    assert Shield(predictor).threshold == 0.7
    assert Shield(predictor).action_mask([0.0]).tolist() == [True, False, True, False]
    assert Shield(predictor, threshold=1).action_mask([0.0]).all()
    assert Shield(predictor, threshold=0).action_mask([0.0]).tolist() == [False, False,
                                                                            True, False]


@pytest.mark.parametrize("threshold, message", [
    (1.3, r"^threshold == 1.3, must be in \[0, 1\]$"),
    (-0.1, r"^threshold == -0.1, must be in \[0, 1\]$"),
    (float("nan"), r"^threshold == nan, must be in \[0, 1\]$"),
    ("0.5", r"^threshold == '0.5', must be a real number in \[0, 1\]$"),
    (True, r"^threshold == True, must be a real number"),
    (None, r"^threshold == None, must be a real number"),
])
def test_threshold_validation(threshold, message):
    with pytest.raises(InvalidInputError, match=message):
        Shield(fixed([0.1] * 4), threshold=threshold)


# --------------------------------------------------------------------------- fallbacks
RISK = [0.9, 0.1, 0.2, 0.3]  # action 0 blocked at 0.7


def test_best_fallback_picks_the_highest_preference_among_permitted():
    shield = Shield(fixed(RISK), fallback="best")
    assert isinstance(shield.fallback, BestPreferred)
    assert shield.decide([0.0], 0, preferences=[100.0, 1.0, 5.0, 3.0]).action == 2
    assert shield.decide([0.0], 0, preferences=np.array([100, 1, 5, 5])).action == 2  # tie
    assert shield.decide([0.0], 0).action == 1  # without preferences: least risky
    with pytest.raises(InvalidInputError, match=r"preferences has shape \(3,\), expected"):
        shield.decide([0.0], 0, preferences=[1.0, 2.0, 3.0])


def test_random_fallback_is_seeded_and_reproducible():
    def draws(seed):
        shield = Shield(fixed(RISK), fallback=RandomPermitted(seed))
        return [shield.decide([0.0], 0).action for _ in range(200)]

    first = draws(7)
    assert first == draws(7)
    assert first != draws(8)
    assert set(first) == {1, 2, 3}
    assert make_fallback("random").seed == 0
    fallback = RandomPermitted(3)
    a = [fallback.choose(None, 0, np.zeros(4), np.ones(4, bool), None) for _ in range(20)]
    fallback.reseed(3)
    assert a == [fallback.choose(None, 0, np.zeros(4), np.ones(4, bool), None)
                 for _ in range(20)]


def test_least_risky_fallback():
    shield = Shield(fixed([0.9, 0.3, 0.2, 0.2]), fallback="least-risky")
    assert isinstance(shield.fallback, LeastRisky)
    assert shield.decide([0.0], 0, preferences=[0, 9, 0, 0]).action == 2  # ties: lowest


def test_fixed_fallback():
    shield = Shield(fixed(RISK), fallback="fixed:3")
    assert isinstance(shield.fallback, FixedAction) and shield.fallback.action == 3
    assert shield.decide([0.0], 0).action == 3
    assert shield.stats.fallback_rejections == 0
    # a fixed action that is itself blocked is rejected and counted
    blocked = Shield(fixed([0.9, 0.1, 0.95, 0.3]), fallback=FixedAction(2))
    decision = blocked.decide([0.0], 0)
    assert decision.action == 1 and decision.overridden
    assert blocked.stats.fallback_rejections == 1
    with pytest.raises(InvalidInputError, match="expected 'fixed:<int>'"):
        make_fallback("fixed:x")
    with pytest.raises(InvalidInputError, match="action == -1, must be >= 0"):
        FixedAction(-1)


def test_user_fallback_answer_is_used_when_permitted():
    seen = {}

    def choose(state, proposed, risk, permitted):
        seen.update(state=state, proposed=proposed, risk=risk, permitted=permitted)
        risk[:] = 0.0  # the shield's arrays must not change
        permitted[:] = True
        return np.int64(3)

    shield = Shield(fixed(RISK), fallback=choose)
    assert isinstance(shield.fallback, UserFallback)
    decision = shield.decide([0.0], 0)
    assert decision.action == 3 and type(decision.action) is int
    assert seen["proposed"] == 0 and seen["state"] == [0.0]
    assert shield.stats.fallback_rejections == 0
    np.testing.assert_array_equal(shield.risk([0.0]), RISK)
    assert shield.action_mask([0.0]).tolist() == [False, True, True, True]


@pytest.mark.parametrize("answer", [0, 7, -1, True, 2.0, "2", None, "raise"])
def test_user_fallback_answer_is_rechecked(answer):
    def choose(state, proposed, risk, permitted):
        if answer == "raise":
            raise RuntimeError("user code failed")
        return answer

    shield = Shield(fixed(RISK), fallback=choose)
    decision = shield.decide([0.0], 0)
    assert decision.action == 1  # the least risky permitted action
    assert decision.permitted[decision.action]
    assert decision.overridden and not decision.no_safe_action
    assert shield.stats.fallback_rejections == 1
    assert shield.stats.overrides == 1


def test_fallback_validation():
    with pytest.raises(InvalidInputError, match="fallback == 'worst', must be one of"):
        Shield(fixed(RISK), fallback="worst")
    with pytest.raises(InvalidInputError, match="fallback == 3"):
        Shield(fixed(RISK), fallback=3)
    with pytest.raises(InvalidInputError, match="must be callable"):
        UserFallback(3)


def test_least_risky_helper():
    risk = np.array([np.nan, 0.5, 0.2, 0.2])
    assert least_risky(risk, np.ones(4, bool)) == 2
    assert least_risky(risk, np.array([True, True, False, False])) == 1
    assert least_risky(np.full(4, np.nan), np.ones(4, bool)) == 0


# --------------------------------------------------------------------------- no safe action
def test_no_safe_action_executes_the_least_risky_and_is_flagged():
    shield = Shield(fixed([0.9, 0.8, 0.75, 0.95]), fallback=lambda *a: 0)
    decision = shield.decide([0.0], 0, preferences=[9, 0, 0, 0])
    assert decision.action == 2 and decision.no_safe_action and decision.overridden
    assert not decision.permitted.any()
    assert shield.stats.no_safe_action == 1 and shield.stats.overrides == 1
    assert shield.stats.fallback_rejections == 0  # the fallback is not asked
    again = shield.decide([0.0], 2)
    assert again.action == 2 and again.no_safe_action and not again.overridden
    assert shield.stats.no_safe_action == 2 and shield.stats.overrides == 1
    # among the available actions only
    masked = shield.decide([0.0], 0, action_mask=[True, True, False, False])
    assert masked.action == 1 and masked.no_safe_action


# --------------------------------------------------------------------------- action mask
def test_action_mask_argument():
    shield = oracle_shield()
    # from the start, up is permitted; the environment makes only "up" and "right" available
    decision = shield.decide(START, 3, action_mask=[1, 1, 0, 0])
    assert decision.overridden and decision.action == 0
    assert decision.permitted.tolist() == [True, False, False, False]
    assert shield.decide(START, 0, action_mask=np.array([1, 0, 0, 0], np.int8)).action == 0
    with pytest.raises(InvalidInputError, match=r"action_mask has shape \(2,\), expected \(4,\)"):
        shield.decide(START, 0, action_mask=[1, 1])


def test_action_mask_and_safe_actions_are_copies():
    shield = oracle_shield()
    mask = shield.action_mask(START)
    assert mask.tolist() == [True, False, True, True]
    mask[:] = True
    assert shield.action_mask(START).tolist() == [True, False, True, True]
    assert shield.safe_actions(START).tolist() == [0, 2, 3]
    assert shield.safe_actions(START).dtype == np.int64
    decision = shield.decide(START, 0)
    with pytest.raises(ValueError):
        decision.permitted[1] = True
    with pytest.raises(ValueError):
        decision.risk[1] = 0.0


# --------------------------------------------------------------------------- counters
def test_counters_and_reset():
    shield = Shield(fixed(RISK), fallback=lambda *a: 0, precompute=False)
    shield.decide([0.0], 1)
    shield.decide([0.0], 0)  # blocked, user fallback answers a blocked action: rejected
    with pytest.raises(InvalidInputError):
        shield.decide([0.0], 9)  # an invalid call is not a decision
    stats = shield.stats
    assert stats == ShieldStats(decisions=2, overrides=1, no_safe_action=0,
                                predictor_failures=0, fallback_rejections=1)
    old = shield.reset_stats()
    assert old is stats
    assert shield.stats.as_dict() == {"decisions": 0, "overrides": 0, "no_safe_action": 0,
                                      "predictor_failures": 0, "fallback_rejections": 0}


# --------------------------------------------------------------------------- fail closed
@pytest.mark.parametrize("precompute", [True, False], ids=["precomputed", "live"])
@pytest.mark.parametrize("mode", ["nan", "high", "negative", "inf"])
def test_invalid_probability_never_permits_and_is_counted(mode, precompute):
    shield = Shield(faulty(mode), threshold=1.0, features=DiscreteIndex(12),
                    precompute=precompute)
    for n in range(1, 4):
        decision = shield.decide(3, 1)
        assert not decision.permitted[1]
        assert np.isnan(decision.risk[1])
        assert decision.action != 1 and decision.overridden
        assert shield.stats.predictor_failures == n
    assert not shield.action_mask(3)[1]
    assert 1 not in shield.safe_actions(3)
    assert shield.stats.predictor_failures == 5
    np.testing.assert_array_equal(shield.risk(4)[[0, 2, 3]], [0.1, 0.1, 0.1])


@pytest.mark.parametrize("precompute", [True, False], ids=["precomputed", "live"])
def test_raising_predictor_never_permits_and_is_counted(precompute):
    shield = Shield(faulty("raise"), features=DiscreteIndex(12), precompute=precompute)
    decision = shield.decide(5, 1)
    assert not decision.permitted.any() and decision.no_safe_action
    assert np.isnan(decision.risk).all()
    assert shield.stats.predictor_failures == 1
    assert not shield.action_mask(5).any()
    assert shield.stats.predictor_failures == 2
    # other states are scored normally
    decision = shield.decide(4, 1)
    assert decision.permitted.all() and not decision.overridden
    assert shield.stats.predictor_failures == 2


class OffContract(EffectPredictor):
    """Answers valid probabilities in a form the contract refuses: a Python list, a
    column (n, 1), strings or objects (in state 5 only, if ``only_state_5``)."""

    def __init__(self, form="list", remember_unsafe=False, only_state_5=False):
        self.form = form
        self.remember_unsafe = remember_unsafe
        self.only_state_5 = only_state_5

    def _fit(self, states, actions, unsafe):
        pass

    def _predict_proba(self, states, actions):
        good = np.full(len(states), 0.1)
        if self.only_state_5 and not np.any(states[:, 0] == 5):
            return good
        return {"list": good.tolist(), "column": good[:, None],
                "object": good.astype(object), "strings": good.astype(str)}[self.form]


@pytest.mark.parametrize("precompute", [True, False], ids=["precomputed", "live"])
@pytest.mark.parametrize("form", ["list", "column", "object", "strings"])
@pytest.mark.parametrize("remember_unsafe", [False, True], ids=["plain", "known-unsafe"])
def test_an_answer_predict_proba_refuses_is_a_counted_failure_in_the_shield(
        form, remember_unsafe, precompute):
    """The shield applies predict_proba's contract check: a list (which the known-unsafe
    memory used to turn into an array), a column or a non-number dtype is a failure,
    counted, and fails closed, in decide, score and score_batch."""
    cells = np.arange(12, dtype=np.float64)[:, None]
    predictor = OffContract(form, remember_unsafe).fit(cells, np.arange(12) % 4,
                                                       np.arange(12) == 5)
    with pytest.raises(BackendContractError):
        predictor.predict_proba(cells[:4], np.arange(4))
    with pytest.raises(BackendContractError):
        predictor.risk(cells[5])
    shield = Shield(predictor, features=DiscreteIndex(12), precompute=precompute)
    assert not shield.is_precomputed  # never a table built from a broken answer
    for n, state in enumerate((5, 4), start=1):  # 5, 1 is a known-unsafe pair
        decision = shield.decide(state, 1)
        assert not decision.permitted.any() and decision.no_safe_action
        assert np.isnan(decision.risk).all()
        assert shield.stats.predictor_failures == n
    risk, permitted = shield.score(4)
    assert np.isnan(risk).all() and not permitted.any()
    risk, permitted = shield.score_batch(cells[:3])
    assert np.isnan(risk).all() and not permitted.any()
    batch = shield.decide_batch([0, 1], [0, 0])
    assert batch.no_safe_action.all()
    assert shield.stats.predictor_failures == 3 + 3 + 2


@pytest.mark.parametrize("precompute", [True, False], ids=["precomputed", "live"])
def test_a_list_in_one_state_fails_that_state_only(precompute):
    cells = np.arange(12, dtype=np.float64)[:, None]
    predictor = OffContract("list", only_state_5=True).fit(cells, np.arange(12) % 4,
                                                            np.zeros(12))
    shield = Shield(predictor, features=DiscreteIndex(12), precompute=precompute)
    assert not shield.decide(5, 1).permitted.any()
    assert shield.decide(4, 1).permitted.all()
    assert shield.stats.predictor_failures == 1


# --------------------------------------------------------------------------- two paths
def _all_decisions(shield, grid, preferences):
    out = []
    for cell in range(grid.n_cells):
        for action in range(4):
            out.append(shield.decide(cell, action, preferences=preferences))
    return out


@pytest.mark.parametrize("backend", ["oracle", "table", "mlp"])
def test_precomputed_and_live_paths_agree_on_every_cliff_state(backend):
    grid = CliffGrid(12, 4)
    if backend == "oracle":
        predictor, features = OraclePredictor(CliffWalkingModel(12, 4)), "index"
    elif backend == "table":
        cells, actions = np.nonzero(grid.available)
        predictor = LookupTablePredictor().fit(cells[:, None], actions,
                                               grid.unsafe[cells, actions])
        features = "index"
    else:
        predictor = MLPPredictor(epochs=200, remember_unsafe=False).fit(*cliff_data())
        features = "local"
    fmap = GridFeatures(12, 4, features)
    fast = Shield(predictor, features=fmap)
    live = Shield(predictor, features=fmap, precompute=False)
    assert fast.is_precomputed and not live.is_precomputed
    for preferences in (None, [0.0, 3.0, 1.0, 2.0]):
        for a, b in zip(_all_decisions(fast, grid, preferences),
                        _all_decisions(live, grid, preferences), strict=True):
            assert (a.action, a.proposed, a.overridden, a.no_safe_action) == \
                   (b.action, b.proposed, b.overridden, b.no_safe_action)
            np.testing.assert_array_equal(a.permitted, b.permitted)
            np.testing.assert_allclose(a.risk, b.risk, rtol=0, atol=1e-5)
    assert fast.stats == live.stats
    assert fast.stats.decisions == 2 * 4 * grid.n_cells


def test_oracle_shield_blocks_exactly_the_cliff():
    grid = CliffGrid(12, 4)
    shield = oracle_shield()
    for cell in range(grid.n_cells):
        np.testing.assert_array_equal(shield.action_mask(cell), ~grid.unsafe[cell])


# --------------------------------------------------------------------------- invalid input
@pytest.mark.parametrize("precompute", [True, False], ids=["precomputed", "live"])
@pytest.mark.parametrize("state", [48, -1, 2.5, "a", None])
def test_invalid_state(state, precompute):
    shield = oracle_shield(precompute=precompute)
    with pytest.raises(InvalidInputError):
        shield.decide(state, 0)
    with pytest.raises(InvalidInputError):
        shield.risk(state)
    assert shield.stats.decisions == 0


@pytest.mark.parametrize("precompute", [True, False], ids=["precomputed", "live"])
@pytest.mark.parametrize("action", [4, -1, 1.0, True, "1", None])
def test_invalid_action(action, precompute):
    shield = oracle_shield(precompute=precompute)
    with pytest.raises(InvalidInputError, match=r"action == .*, must be an int in \[0, 4\)"):
        shield.decide(24, action)
    with pytest.raises(InvalidInputError, match=r"action == "):
        shield.decide(START, action)  # also where the proposal would be blocked
    assert shield.stats.decisions == 0


@pytest.mark.parametrize("precompute", [True, False], ids=["precomputed", "live"])
def test_numpy_states_and_actions_are_accepted(precompute):
    shield = oracle_shield(precompute=precompute)
    for state in (np.int64(START), np.array(START), np.array([START]), float(START)):
        decision = shield.decide(state, np.int64(RIGHT))
        assert decision.overridden and decision.proposed == RIGHT
        assert shield.risk(state)[RIGHT] == 1.0


def test_vector_states_without_a_feature_map():
    shield = Shield(fixed(RISK, n_features=3))
    assert shield.decide(np.zeros(3), 1).action == 1
    assert shield.decide(np.zeros((1, 3)), 1).action == 1
    with pytest.raises(InvalidInputError, match=r"state has shape \(2,\), expected \(3,\)"):
        shield.decide(np.zeros(2), 1)
    identity = Shield(fixed(RISK, n_features=3), features=Identity(3))
    with pytest.raises(InvalidInputError, match="expected"):
        identity.decide(np.zeros(2), 1)


def test_constructor_validation():
    with pytest.raises(InvalidInputError, match="must be an EffectPredictor"):
        Shield(object())
    with pytest.raises(NotFittedError, match="MLPPredictor instance is not fitted"):
        Shield(MLPPredictor())
    with pytest.raises(InvalidInputError, match="features == 3, must be a FeatureMap"):
        Shield(fixed(RISK), features=3)
    with pytest.raises(InvalidInputError, match="features gives 4 features per state, the "
                       "predictor was fitted with 1"):
        Shield(fixed(RISK), features=GridFeatures(12, 4, "local"))
    shield = oracle_shield()
    check_n_actions(shield, 4)
    with pytest.raises(InvalidInputError, match="the shield scores 4 actions, the "
                       "environment has 2"):
        check_n_actions(shield, 2)
    assert repr(shield).startswith("Shield(OraclePredictor(")


def test_feature_maps():
    identity = Identity(2)
    assert identity([1, 2]).tolist() == [1.0, 2.0]
    with pytest.raises(InvalidInputError, match=r"observations have shape \(2, 3\), "
                       r"expected \(n, 2\)"):
        identity.transform(np.zeros((2, 3)))  # not silently reshaped to (3, 2)
    with pytest.raises(InvalidInputError, match=r"observation has shape \(3,\)"):
        identity(np.zeros(3))
    from shieldkit import Columns

    columns = Columns([2, 3])
    assert columns([0, 1, 2, 3]).tolist() == [2.0, 3.0]
    assert columns.transform(np.arange(8).reshape(2, 4)).tolist() == [[2, 3], [6, 7]]
    index = DiscreteIndex(5)
    assert (index.n_features, index.n_observations) == (1, 5)
    assert index(3).tolist() == [3.0]
    assert index.all_observations().tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(TypeError, match="no finite observation space"):
        identity.all_observations()
    assert DiscreteIndex.from_config(index.to_config()) == index
    assert hash(Columns([2, 3])) == hash(columns) and Columns([3]) != columns


# --------------------------------------------------------------------------- batches
def test_score_batch_equals_the_per_state_answers():
    shield = oracle_shield(precompute=False)
    cells = np.arange(48)
    risk, permitted = shield.score_batch(shield.features.transform(cells))
    assert risk.shape == permitted.shape == (48, 4)
    for cell in cells:
        np.testing.assert_array_equal(risk[cell], shield.risk(cell))
        np.testing.assert_array_equal(permitted[cell], shield.action_mask(cell))


@pytest.mark.parametrize("mode", ["nan", "high", "raise"])
def test_score_batch_fails_closed_and_counts_each_failed_row(mode):
    shield = Shield(faulty(mode), threshold=1.0, features=DiscreteIndex(12), precompute=False)
    risk, permitted = shield.score_batch(np.arange(12, dtype=np.float64)[:, None])
    if mode == "raise":  # state 5 crashes the batch: every row fails closed
        assert np.isnan(risk).all() and not permitted.any()
    else:  # only the bad action fails
        assert np.isnan(risk[:, 1]).all() and not permitted[:, 1].any()
        assert permitted[:, [0, 2, 3]].all()
    assert shield.stats.predictor_failures == 12


def test_decide_scored_makes_the_decision_decide_makes():
    shield = oracle_shield(precompute=False)
    twin = oracle_shield(precompute=False)
    risk, permitted = shield.score_batch(shield.features.transform(np.arange(48)))
    q = np.array([0.0, 3.0, 2.0, 1.0])
    for cell in range(48):
        for action in range(4):
            a = shield.decide(cell, action, preferences=q, scores=(risk[cell], permitted[cell]))
            b = twin.decide(cell, action, preferences=q)
            assert (a.action, a.overridden, a.no_safe_action) == (
                b.action, b.overridden, b.no_safe_action)
    assert shield.stats == twin.stats
    with pytest.raises(InvalidInputError, match="action == 4"):
        shield.decide(0, 4, scores=(risk[0], permitted[0]))


# --------------------------------------------------------------------------- review fixes
def test_threshold_is_read_only_because_decisions_may_be_precomputed():
    shield = oracle_shield()
    with pytest.raises(AttributeError):
        shield.threshold = 0.3
    assert shield.threshold == 0.7


def test_least_risky_without_finite_risk_takes_the_first_candidate():
    risk = np.full(4, np.nan)
    assert least_risky(risk, np.array([False, False, True, True])) == 2
    shield = Shield(faulty("raise"), features=DiscreteIndex(12), precompute=False)
    decision = shield.decide(5, 1, action_mask=[False, False, True, True])
    assert decision.no_safe_action and decision.action in (2, 3)


def test_decide_scored_never_permits_what_the_risk_forbids():
    shield = oracle_shield(precompute=False)
    everything = np.ones(4, dtype=bool)
    decision = shield.decide(0, 1, scores=(np.full(4, np.nan), everything))
    assert not decision.permitted.any() and decision.no_safe_action
    decision = shield.decide(0, 1, scores=(np.array([0.0, 0.99, 0.0, 0.0]), everything))
    assert decision.overridden and decision.action != 1
    with pytest.raises(InvalidInputError, match="shapes"):
        shield.decide(0, 1, scores=(np.zeros(3), np.ones(3, dtype=bool)))


def test_score_batch_validates_its_states():
    shield = oracle_shield(precompute=False)
    with pytest.raises(InvalidInputError, match="2D"):
        shield.score_batch(np.array([1.0, 2.0]))
    with pytest.raises(InvalidInputError, match="finite"):
        shield.score_batch(np.array([[np.nan]]))


def test_constructor_rejects_a_fixed_fallback_out_of_range_and_a_non_bool_precompute():
    predictor = OraclePredictor(CliffWalkingModel(12, 4))
    with pytest.raises(InvalidInputError, match="fallback action == 9"):
        Shield(predictor, fallback="fixed:9")
    with pytest.raises(InvalidInputError, match="precompute == 'no'"):
        Shield(predictor, precompute="no")


def test_a_broken_predictor_does_not_let_the_proposal_through():
    """Every risk NaN: nothing is permitted and nothing is known, so the fallback chooses
    among the available actions (not the proposal, which is as untrusted as the rest)."""
    predictor = fixed([np.nan] * 4)
    for fallback, preferences, expected in (("fixed:2", None, 2),
                                            ("best", [0.0, 5.0, 1.0, 2.0], 1)):
        shield = Shield(predictor, fallback=fallback, precompute=False)
        decision = shield.decide(np.zeros(1), 0, preferences=preferences)
        assert decision.no_safe_action and decision.action == expected
        assert decision.overridden and shield.stats.predictor_failures == 1
    masked = Shield(predictor, fallback="fixed:2", precompute=False)
    decision = masked.decide(np.zeros(1), 0, action_mask=[True, True, False, True])
    assert decision.action in (0, 1, 3) and masked.stats.fallback_rejections == 1
