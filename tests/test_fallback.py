"""The fallbacks of :mod:`shieldkit.fallback` on their own, without a shield: the
least-risky rule, the checked answer, every named fallback and its fast path, the
factory, and the rule for states where nothing is permitted (``WhenNonePermitted``).

The shield's use of them (counting, re-checking, the precomputed table) is tested in
``tests/test_shield.py`` and ``tests/test_when_none_permitted.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shieldkit.errors import InvalidInputError, PersistenceError
from shieldkit.fallback import (
    BestPreferred,
    Fallback,
    FixedAction,
    LeastRisky,
    RandomPermitted,
    UserFallback,
    WhenNonePermitted,
    checked_answer,
    least_risky,
    least_risky_of,
    make_fallback,
    no_safe_replacement,
)

NAN = math.nan
#: Few examples (each a few microseconds: the point is the variety of ties and masks),
#: derandomized as in properties/conftest.py's "ci" profile: a failure reproduces exactly.
QUICK = settings(max_examples=60, deadline=None, derandomize=True, database=None)

#: Risks with frequent ties and the boundaries, as the shield's tables produce them.
risk_values = st.sampled_from([0.0, 0.1, 0.5, 1.0]) | st.floats(0.0, 1.0)


@st.composite
def blocked_states(draw, *, preferences: bool = True):
    """(proposed, risk, permitted, preferences) of a state where the shield asks its
    fallback: at least one action is permitted, permitted risks are numbers."""
    n = draw(st.integers(1, 8))
    permitted = draw(arrays(np.bool_, n))
    permitted[draw(st.integers(0, n - 1))] = True
    risk = draw(arrays(np.float64, n, elements=risk_values))
    prefs = None
    if preferences:
        # Ties, NaN and -inf included: a NaN counts as -inf on both paths.
        prefs = draw(st.none() | arrays(np.float64, n, elements=st.sampled_from(
            [0.0, 1.0, NAN, -math.inf]) | st.floats(-1e6, 1e6)))  # ties: the lowest index must win
    return draw(st.integers(0, n - 1)), risk, permitted, prefs


def fast_answer(fallback: Fallback, proposed, risk, permitted, preferences):
    """``choose_fast`` called as the shield calls it: plain Python values, preferences
    only for a fallback that reads them."""
    candidates = tuple(np.flatnonzero(permitted).tolist())
    prefs = preferences.tolist() if (preferences is not None
                                     and fallback.uses_preferences) else None
    return fallback.choose_fast(proposed, candidates, risk.tolist(), prefs)


def full_answer(fallback: Fallback, proposed, risk, permitted, preferences):
    prefs = preferences if fallback.uses_preferences else None
    return fallback.choose(None, proposed, risk, permitted, prefs)


# --------------------------------------------------------------------------- least risky
def test_least_risky_of_takes_the_first_smallest_in_candidate_order():
    risk = [0.5, 0.2, 0.9, 0.2]
    assert least_risky_of([0, 1, 2, 3], risk) == 1
    assert least_risky_of([3, 2, 1], risk) == 3  # a tie: the first candidate listed
    assert least_risky_of([2, 0], risk) == 0
    assert least_risky_of((2,), risk) == 2


def test_least_risky_of_reads_nan_as_infinite_risk():
    assert least_risky_of([0, 1, 2], [NAN, 0.7, NAN]) == 1
    assert least_risky_of([0, 1, 2], [NAN, NAN, NAN]) == 0  # nothing known: the first
    assert least_risky_of([2, 1], [NAN, NAN, NAN]) == 2
    assert least_risky_of([1, 0], [math.inf, math.inf]) == 1


@QUICK
@given(data=st.data())
def test_least_risky_of_is_the_first_minimum_with_nan_as_infinity(data):
    n = data.draw(st.integers(1, 8))
    risk = data.draw(arrays(np.float64, n, elements=risk_values | st.just(NAN)))
    candidates = data.draw(st.permutations(range(n)))[:data.draw(st.integers(1, n))]
    key = [math.inf if math.isnan(r) else r for r in risk.tolist()]
    expected = min(candidates, key=key.__getitem__)  # min keeps the first of equal keys
    assert least_risky_of(candidates, risk.tolist()) == expected
    assert least_risky_of(candidates, risk) == expected  # an array reads the same


def test_least_risky_on_a_mask():
    risk = np.array([0.1, 0.4, NAN, 0.4])
    assert least_risky(risk, np.array([False, True, True, True])) == 1
    assert least_risky(risk, np.array([True, True, True, True])) == 0
    assert least_risky(risk, np.array([False, False, True, False])) == 2  # only NaN
    assert least_risky(risk, np.zeros(4, dtype=bool)) == 0  # no candidate at all


# --------------------------------------------------------------------------- checked answer
@pytest.mark.parametrize(("answer", "expected"), [
    (2, 2), (np.int64(2), 2), (np.uint8(0), 0), (3, None), (-1, None),
    (True, None), (np.bool_(True), None), (2.0, None), (np.float64(2.0), None),
    ("2", None), (None, None), ([2], None),
], ids=repr)
def test_checked_answer_accepts_only_an_int_among_the_candidates(answer, expected):
    result = checked_answer(answer, (0, 2))
    assert result == expected
    assert result is None or type(result) is int


def test_no_safe_replacement_keeps_a_tied_proposal_and_else_the_least_risky():
    risk = [0.9, 0.6, 0.6, 0.95]
    assert no_safe_replacement(2, [0, 1, 2, 3], risk) == 2  # as little risky: kept
    assert no_safe_replacement(3, [0, 1, 2, 3], risk) == 1  # the first least risky
    assert no_safe_replacement(1, [0, 3], risk) == 0  # the proposal is not available
    assert no_safe_replacement(0, [0, 3], [NAN, 0.9, 0.9, 0.95]) == 3  # NaN: never best


def test_no_safe_replacement_without_known_risk_or_without_actions():
    assert no_safe_replacement(1, [0, 1], [NAN, NAN, 0.1]) is None  # the fallback's turn
    assert no_safe_replacement(1, [], [0.5, 0.5]) == 1  # nothing available: keep it


# --------------------------------------------------------------------------- named fallbacks
RISK = np.array([0.9, 0.3, 0.2, 0.2])
PERMITTED = np.array([False, True, True, True])


def test_best_preferred_takes_the_highest_preference_among_the_permitted():
    best = BestPreferred()
    preferences = np.array([10.0, 1.0, 5.0, 5.0])  # 0 is preferred but blocked; 2, 3 tie
    assert best.choose(None, 0, RISK, PERMITTED, preferences) == 2
    assert best.choose_fast(0, (1, 2, 3), RISK.tolist(), preferences.tolist()) == 2
    assert best.choose(None, 0, RISK, PERMITTED, None) == 2  # least risky, lowest index
    assert best.choose_fast(0, (1, 2, 3), RISK.tolist(), None) == 2


def test_least_risky_fallback_ignores_the_proposal_and_preferences():
    fallback = LeastRisky()
    for proposed in range(4):
        assert fallback.choose(None, proposed, RISK, PERMITTED, None) == 2
        assert fallback.choose_fast(proposed, (1, 2, 3), RISK.tolist(), None) == 2


def test_fixed_action_answers_its_action_even_if_blocked():
    assert FixedAction(2).choose(None, 0, RISK, PERMITTED, None) == 2
    # Blocked itself: the shield, not the fallback, re-checks it and counts a rejection.
    assert FixedAction(0).choose_fast(1, (1, 2, 3), RISK.tolist(), None) == 0


@pytest.mark.parametrize(("action", "message"), [
    (-1, "action == -1, must be >= 0"), (True, "action == True, must be an int"),
    (1.0, "action == 1.0, must be an int"), ("2", "action == '2', must be an int"),
])
def test_fixed_action_names_a_bad_action(action, message):
    with pytest.raises(InvalidInputError, match=message):
        FixedAction(action)


def test_random_permitted_draws_floor_u_times_n_from_its_seed():
    """Same seed, same numbers: the i-th choice is ``candidates[floor(u_i * n)]`` with
    ``u_i`` the i-th ``Generator.random()`` of ``default_rng(seed)``."""
    draws = np.random.default_rng(7).random(50)
    candidates = (1, 2, 3)
    fallback = RandomPermitted(7)
    got = [fallback.choose_fast(0, candidates, RISK.tolist(), None) for _ in range(50)]
    assert got == [candidates[int(u * 3)] for u in draws]
    assert set(got) == {1, 2, 3}
    fallback.reseed(7)
    again = [fallback.choose(None, 0, RISK, PERMITTED, None) for _ in range(50)]
    assert again == got  # the full path draws the same numbers
    fallback.reseed(8)
    assert [fallback.choose_fast(0, candidates, RISK.tolist(), None)
            for _ in range(50)] != got


def test_random_permitted_validates_its_seed():
    assert RandomPermitted().seed == 0  # reproducible by default
    with pytest.raises(InvalidInputError, match="seed == 'x', must be None, an int >= 0"):
        RandomPermitted("x")
    with pytest.raises(InvalidInputError, match="seed == -1"):
        RandomPermitted(-1)


def test_user_fallback_gets_copies_and_its_answer_unchanged():
    seen = []

    def choose(state, proposed, risk, permitted):
        seen.append((state, proposed, risk.tolist(), permitted.tolist()))
        risk[:] = 0.0
        permitted[:] = True
        return 7  # out of range: the shield's check, not the fallback's, rejects it

    risk, permitted = RISK.copy(), PERMITTED.copy()
    fallback = UserFallback(choose)
    assert fallback.choose("s", 0, risk, permitted, np.ones(4)) == 7
    assert seen == [("s", 0, RISK.tolist(), PERMITTED.tolist())]
    assert risk.tolist() == RISK.tolist() and permitted.tolist() == PERMITTED.tolist()
    assert fallback.choose_fast(0, (1, 2, 3), RISK.tolist(), None) is None  # no fast path


def test_user_fallback_requires_a_callable_and_cannot_be_saved():
    with pytest.raises(InvalidInputError, match="function == 3, must be callable"):
        UserFallback(3)
    fallback = UserFallback(len)
    assert repr(fallback) == f"UserFallback({len!r})"
    with pytest.raises(PersistenceError, match=r"cannot be saved as data.*fallback=\.\.\."):
        fallback.to_config()


@pytest.mark.parametrize("fallback", [BestPreferred(), LeastRisky(), RandomPermitted(5),
                                      RandomPermitted(None), FixedAction(2)], ids=repr)
def test_named_fallbacks_rebuild_from_their_config(fallback):
    rebuilt = type(fallback).from_config(fallback.to_config())
    assert type(rebuilt) is type(fallback) and rebuilt.to_config() == fallback.to_config()
    assert repr(rebuilt) == repr(fallback)


def test_the_flags_say_what_a_shield_may_precompute():
    flags = {cls.name: (cls.precomputable, cls.uses_preferences)
             for cls in (BestPreferred, LeastRisky, RandomPermitted, FixedAction, UserFallback)}
    assert flags == {"best": (True, True), "least-risky": (True, False),
                     "random": (False, False), "fixed": (True, False),
                     "user": (False, False)}


def test_a_subclass_that_redefines_choose_does_not_inherit_a_fast_path():
    class Highest(LeastRisky):
        def choose(self, state, proposed, risk, permitted, preferences):
            return int(np.flatnonzero(permitted)[-1])

    class HighestFast(Highest):
        def choose_fast(self, proposed, candidates, risk, preferences):
            return candidates[-1]

    assert Highest().choose(None, 0, RISK, PERMITTED, None) == 3
    assert Highest().choose_fast(0, (1, 2, 3), RISK.tolist(), None) is None  # not 2
    assert HighestFast().choose_fast(0, (1, 2, 3), RISK.tolist(), None) == 3
    assert LeastRisky().choose_fast(0, (1, 2, 3), RISK.tolist(), None) == 2  # untouched


# --------------------------------------------------------------------------- fast == full
@QUICK
@given(state=blocked_states(), fallback=st.sampled_from(
    [BestPreferred(), LeastRisky(), FixedAction(0), FixedAction(3)]))
def test_choose_fast_agrees_with_choose(state, fallback):
    proposed, risk, permitted, preferences = state
    full = full_answer(fallback, proposed, risk, permitted, preferences)
    assert fast_answer(fallback, proposed, risk, permitted, preferences) == full
    if not isinstance(fallback, FixedAction):
        assert permitted[full]


@QUICK
@given(states=st.lists(blocked_states(preferences=False), min_size=1, max_size=10),
       seed=st.integers(0, 2**32 - 1))
def test_random_permitted_fast_and_full_paths_draw_the_same_choices(states, seed):
    fast, full = RandomPermitted(seed), RandomPermitted(seed)
    for proposed, risk, permitted, _ in states:
        answer = full_answer(full, proposed, risk, permitted, None)
        assert fast_answer(fast, proposed, risk, permitted, None) == answer
        assert permitted[answer]


def test_best_preferred_paths_agree_on_nan_preferences():
    preferences = np.array([0.0, 1.0, NAN])
    permitted = np.array([False, True, True])
    best = BestPreferred()
    assert best.choose(None, 0, RISK[:3], permitted, preferences) == best.choose_fast(
        0, (1, 2), RISK[:3].tolist(), preferences.tolist())


def test_best_preferred_answers_a_permitted_action_when_every_preference_is_minus_inf():
    preferences = np.array([5.0, -math.inf, -math.inf])
    permitted = np.array([False, True, True])
    assert permitted[BestPreferred().choose(None, 0, RISK[:3], permitted, preferences)]


# --------------------------------------------------------------------------- make_fallback
def test_make_fallback_builds_each_name_and_passes_a_fallback_through():
    assert isinstance(make_fallback("best"), BestPreferred)
    assert isinstance(make_fallback("least-risky"), LeastRisky)
    assert make_fallback("random").to_config() == {"seed": 0}
    assert make_fallback("fixed:2").to_config() == {"action": 2}
    mine = RandomPermitted(9)
    assert make_fallback(mine) is mine
    assert isinstance(make_fallback(lambda s, p, r, m: 0), UserFallback)


@pytest.mark.parametrize(("spec", "message"), [
    ("worst", r"fallback == 'worst', must be one of \['best', 'random', 'least-risky', "
              r"'fixed:<action>'\], a Fallback or a callable"),
    ("fixed:x", r"fallback == 'fixed:x', expected 'fixed:<int>'"),
    ("fixed:", r"fallback == 'fixed:', expected 'fixed:<int>'"),
    ("fixed:1.5", r"fallback == 'fixed:1.5', expected 'fixed:<int>'"),
    ("fixed:-1", r"fallback == 'fixed:-1'"),
    ("Best", r"fallback == 'Best', must be one of"),
    (3, r"fallback == 3, must be a name, a Fallback or a callable"),
    (None, r"fallback == None, must be a name"),
], ids=repr)
def test_make_fallback_names_a_bad_spec(spec, message):
    with pytest.raises(InvalidInputError, match=message):
        make_fallback(spec)


# --------------------------------------------------------------------------- WhenNonePermitted
def test_when_none_permitted_specs():
    default = WhenNonePermitted()
    assert (default.spec, default.action, default.function) == ("least-risky", None, None)
    declared = WhenNonePermitted(np.int64(2), n_actions=4)
    assert declared.spec == 2 and type(declared.spec) is int and declared.action == 2
    assert WhenNonePermitted(7).action == 7  # without n_actions any index >= 0
    rule = WhenNonePermitted(max, n_actions=4)
    assert rule.spec is max and rule.function is max
    assert default.precomputable and declared.precomputable and not rule.precomputable
    assert [repr(r) for r in (default, declared)] == ["WhenNonePermitted('least-risky')",
                                                      "WhenNonePermitted(2)"]


@pytest.mark.parametrize("spec", [True, np.bool_(False), -1, 4, 1.0, "left", "fixed:3",
                                  None, [3], int], ids=repr)
def test_when_none_permitted_names_a_bad_spec(spec):
    with pytest.raises(InvalidInputError, match=r"when_none_permitted == .*, must be "
                                                r"'least-risky', an action in \[0, 4\) the "
                                                r"user declares safe, or a callable"):
        WhenNonePermitted(spec, n_actions=4)
    if spec != 4:
        with pytest.raises(InvalidInputError, match=r"must be 'least-risky', an action "
                                                    r"index the user declares safe"):
            WhenNonePermitted(spec)


NONE_RISK = np.array([0.9, 0.6, 0.6, 0.95])
VALUES = NONE_RISK.tolist()


def test_least_risky_rule_chooses_like_no_safe_replacement():
    rule = WhenNonePermitted()
    assert rule.choose(None, 2, NONE_RISK, VALUES, (0, 1, 2, 3)) == (2, False)
    assert rule.choose(None, 3, NONE_RISK, VALUES, (0, 1, 2, 3)) == (1, False)
    assert rule.choose(None, 3, NONE_RISK, VALUES, ()) == (3, False)
    unknown = np.full(4, NAN)
    assert rule.choose(None, 3, unknown, unknown.tolist(), (0, 3)) == (None, False)


def test_a_declared_action_is_chosen_and_replaced_only_when_unavailable():
    rule = WhenNonePermitted(3, n_actions=4)
    assert rule.choose(None, 0, NONE_RISK, VALUES, (0, 1, 2, 3)) == (3, False)
    assert rule.choose(None, 0, NONE_RISK, VALUES, (0, 1, 2)) == (1, True)  # rejected
    unknown = np.full(4, NAN)
    assert rule.choose(None, 0, unknown, unknown.tolist(), (0, 3)) == (3, False)


def test_a_callable_rule_is_asked_with_a_copy_and_its_answer_is_checked():
    calls = []

    def rule(state, proposed, risk):
        calls.append((state, proposed, risk.tolist()))
        risk[:] = 0.0
        return answers.pop(0)

    answers = [np.int64(0), 5, True, 3]
    when = WhenNonePermitted(rule, n_actions=4)
    risk = NONE_RISK.copy()
    assert when.choose("s", 2, risk, VALUES, (0, 1, 2)) == (0, False)
    assert when.choose("s", 2, risk, VALUES, (0, 1, 2)) == (2, True)  # out of range
    assert when.choose("s", 3, risk, VALUES, (0, 1, 2, 3)) == (1, True)  # a bool
    assert when.choose("s", 2, risk, VALUES, (0, 1, 2)) == (2, True)  # unavailable
    assert calls == [("s", 2, VALUES), ("s", 2, VALUES), ("s", 3, VALUES), ("s", 2, VALUES)]
    assert risk.tolist() == VALUES


def test_a_callable_rule_that_raises_is_replaced():
    def broken(state, proposed, risk):
        raise RuntimeError("boom")

    assert WhenNonePermitted(broken).choose(None, 0, NONE_RISK, VALUES, (0, 1)) == (1, True)


def test_masks_of_each_rule():
    available = np.array([True, True, True, True])
    assert WhenNonePermitted().mask(None, NONE_RISK, available).tolist() == [
        False, True, True, False]  # every least risky action
    assert WhenNonePermitted(3).mask(None, NONE_RISK, available).tolist() == [
        False, False, False, True]
    masked = np.array([True, True, True, False])
    assert WhenNonePermitted(3).mask(None, NONE_RISK, masked).tolist() == [
        False, True, True, False]  # the declared action unavailable: the default's
    echo = WhenNonePermitted(lambda state, proposed, risk: proposed)
    assert echo.mask(None, NONE_RISK, masked).tolist() == masked.tolist()
    unknown = np.array([NAN, NAN, 0.5, NAN])
    assert WhenNonePermitted().mask(None, unknown, np.array([True, True, False, True])
                                    ).tolist() == [True, True, False, True]  # none known
    assert not WhenNonePermitted().mask(None, NONE_RISK, np.zeros(4, bool)).any()


def test_mask_names_a_risk_of_the_wrong_shape():
    with pytest.raises(InvalidInputError, match=r"risk has shape \(3,\), expected \(4,\) "
                                                r"\(one per action\)"):
        WhenNonePermitted().mask(None, NONE_RISK[:3], np.ones(4, bool))


@QUICK
@given(data=st.data(), kind=st.sampled_from(["least-risky", "declared", "callable"]))
def test_the_mask_holds_every_action_the_rule_executes(data, kind):
    """``action_masks()`` promises a maskable learner the actions the shield may execute
    when it permits none: every available proposal's answer is in the mask, and the
    mask is within the available actions."""
    n = data.draw(st.integers(1, 6))
    risk = data.draw(arrays(np.float64, n, elements=risk_values | st.just(NAN)))
    available = data.draw(arrays(np.bool_, n))
    spec = {"least-risky": "least-risky", "declared": data.draw(st.integers(0, n - 1)),
            "callable": lambda state, proposed, r: (proposed + 1) % n}[kind]
    rule = WhenNonePermitted(spec, n_actions=n)
    mask = rule.mask(None, risk, available)
    assert mask.dtype == np.bool_ and mask.shape == (n,)
    assert not (mask & ~available).any()
    indices = tuple(np.flatnonzero(available).tolist())
    assert mask.any() == bool(indices)
    for proposed in indices:
        action, _ = rule.choose(None, proposed, risk, risk.tolist(), indices)
        assert action is None or mask[action], (proposed, action, mask)


def test_when_none_permitted_to_config():
    assert WhenNonePermitted().to_config() == "least-risky"
    assert WhenNonePermitted(np.int32(1)).to_config() == 1
    with pytest.raises(PersistenceError, match=r"when_none_permitted == .* cannot be "
                                               r"saved as data.*when_none_permitted=\.\.\."):
        WhenNonePermitted(min).to_config()
