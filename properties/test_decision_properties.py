"""Properties of what a shield permits and executes, on scripted risk rows (any float:
NaN, negative, above one, infinite), each against the documented rule:

(a) *Scored rows never permit NaN or over-threshold risks*: ``score_batch`` (and
    ``score_observations``, precomputed or live) permits exactly the risks with
    ``0 <= risk <= threshold`` and reports the others as NaN; ``decide_scored`` permits
    exactly the caller's mask and the environment's mask intersected with that rule, and
    executes a permitted action whenever there is one (the proposal if it is one).
(b) *When nothing is permitted*, the decision says ``no_safe_action`` and executes an
    available action of least risk among the available actions whose risk is a number
    (NaN excluded), the proposal itself when it ties; with no risk known at all, an
    available action. Precomputed and live, with and without an environment mask,
    whatever the fallback.
(c) *The "best" fallback* executes the *most* preferred permitted action (ties: the
    lowest index), preferences given as an array or a list, precomputed and live, with
    and without an environment mask; without preferences the least risky permitted one.

Planted defects at the end: the rule written ``not risk > threshold`` (True for NaN),
the no-safe-action choice by ``argmin`` (which returns a NaN), and a "best" fallback
that returns the first permitted action.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from properties._helpers import FAILS, ScriptedRisk, no_shrink_settings, record
from shieldkit import BestPreferred, Decision, DiscreteIndex, Shield

K = 4
NAN = float("nan")
#: Any float a broken backend might answer.
entries = (st.floats(0.0, 1.0) | st.just(NAN)
           | st.sampled_from([-0.1, 1.5, float("inf"), -float("inf")]))
thresholds = st.floats(0.0, 1.0)
masks = st.none() | arrays(bool, K, elements=st.booleans(), fill=st.nothing())


def _row(elements: st.SearchStrategy[float]) -> st.SearchStrategy[np.ndarray]:
    return arrays(np.float64, K, elements=elements, fill=st.nothing())


def one_state_shield(risk: Any, threshold: float, *, precompute: bool,
                     shield_cls: type[Shield] = Shield, **kwargs: Any) -> tuple[Shield, Any]:
    """A shield over one state whose predictor answers ``risk``, and that state (the
    observation 0 of a precomputed one, the feature vector [0.0] of a live one)."""
    predictor = ScriptedRisk(np.asarray(risk, dtype=np.float64).reshape(1, -1))
    shield = shield_cls(predictor, threshold=threshold, precompute=precompute,
                        features=DiscreteIndex(1) if precompute else None, **kwargs)
    return shield, (0 if precompute else np.zeros(1))


def _rule(risk: np.ndarray, threshold: float) -> np.ndarray:
    """The documented permission rule, written here: a probability <= the threshold."""
    return np.array([bool(0.0 <= r <= threshold) for r in risk.tolist()])


# --------------------------------------------------------------------------- (a) scored
def scored_rows_fail_closed(shield_cls: type[Shield] = Shield, **given_settings: Any
                            ) -> Callable[[], None]:
    """The property (a) for shields ``shield_cls(...)``."""
    from hypothesis import settings

    @given(risks=st.integers(1, 5).flatmap(
               lambda n: arrays(np.float64, (n, K), elements=entries, fill=st.nothing())),
           threshold=thresholds, precompute=st.booleans())
    @example(risks=np.array([[NAN, 0.2, 0.9, 0.1], [0.3, -0.1, 1.5, 0.0]]), threshold=0.5,
             precompute=False)
    @settings(**given_settings)
    def batch(risks: np.ndarray, threshold: float, precompute: bool) -> None:
        n = len(risks)
        shield = shield_cls(ScriptedRisk(risks), threshold=threshold, precompute=precompute,
                            features=DiscreteIndex(n) if precompute else None)
        valid = (risks >= 0.0) & (risks <= 1.0)
        scored = {"score_batch": shield.score_batch(np.arange(n, dtype=np.float64)[:, None]),
                  "score_observations": shield.score_observations(list(range(n)))}
        for name, (risk, permitted) in scored.items():
            expected = np.array([_rule(row, threshold) for row in risks])
            wrong = np.argwhere(permitted != expected)
            assert not len(wrong), (
                f"{name} at threshold {threshold}: risk {risks[tuple(wrong[0])]!r} "
                f"permitted={bool(permitted[tuple(wrong[0])])}, the rule says "
                f"{bool(expected[tuple(wrong[0])])}")
            np.testing.assert_array_equal(risk, np.where(valid, risks, np.nan),
                                          err_msg=f"{name}: reported risks")
        if not valid.all():
            record("a row with an invalid risk")

    @given(risk=_row(entries), caller=arrays(bool, K, elements=st.booleans()),
           threshold=thresholds, proposal=st.integers(0, K - 1), env_mask=masks,
           preferences=st.none() | _row(st.floats(-10.0, 10.0)))
    @example(risk=np.array([NAN, 0.2, 0.9, 0.1]), caller=np.ones(K, bool), threshold=0.5,
             proposal=0, env_mask=None, preferences=None)  # pinned: a NaN proposal
    @settings(**given_settings)
    def scored(risk: np.ndarray, caller: np.ndarray, threshold: float, proposal: int,
               env_mask: np.ndarray | None, preferences: np.ndarray | None) -> None:
        shield, state = one_state_shield(np.zeros(K), threshold, precompute=False,
                                         shield_cls=shield_cls)
        decision = shield.decide(state, proposal, preferences=preferences, action_mask=env_mask,
                                 scores=(risk, caller))
        allowed = caller & _rule(risk, threshold)
        if env_mask is not None:
            allowed &= env_mask
        assert np.array_equal(decision.permitted, allowed), (
            f"risk {risk.tolist()} at threshold {threshold}, caller's mask "
            f"{caller.tolist()}, environment's {env_mask}: permitted "
            f"{decision.permitted.tolist()}, the rule gives {allowed.tolist()}")
        if allowed.any():
            assert not decision.no_safe_action and allowed[decision.action], (
                f"risk {risk.tolist()}: executed {decision.action}, permitted "
                f"{allowed.tolist()}")
            if allowed[proposal]:
                assert decision.action == proposal and not decision.overridden
        else:
            assert decision.no_safe_action
            record("decide_scored: nothing permitted")

    def check() -> None:
        batch()
        scored()

    return check


test_scored_rows_never_permit_nan_or_over_threshold_risks = scored_rows_fail_closed()


# --------------------------------------------------------------------------- (b) no safe
#: Risks no threshold <= 0.5 permits: above 0.5 (ties common), NaN or invalid.
blocked_entries = (st.sampled_from([0.6, 0.8, 1.0]) | st.floats(0.5, 1.0, exclude_min=True)
                   | st.just(NAN) | st.sampled_from([1.5, -0.1]))


def least_risky_when_nothing_is_permitted(shield_cls: type[Shield] = Shield,
                                          **given_settings: Any) -> Callable[[], None]:
    """The property (b) for shields ``shield_cls(...)``."""
    from hypothesis import settings

    @given(risk=_row(blocked_entries), threshold=st.floats(0.0, 0.5),
           proposal=st.integers(0, K - 1), env_mask=masks, precompute=st.booleans(),
           fallback=st.sampled_from(["best", "least-risky", "random", "fixed:1"]),
           preferences=st.none() | _row(st.floats(-10.0, 10.0)))
    @example(risk=np.array([NAN, 0.9, 0.8, NAN]), threshold=0.5, proposal=0, env_mask=None,
             precompute=False, fallback="best", preferences=None)  # NaN first: not chosen
    @example(risk=np.array([0.9, 0.8, 0.8, 1.0]), threshold=0.5, proposal=2, env_mask=None,
             precompute=True, fallback="best", preferences=None)  # the proposal ties
    @example(risk=np.array([0.6, NAN, 0.7, 0.6]), threshold=0.5, proposal=1,
             env_mask=np.array([False, True, True, True]), precompute=False,
             fallback="least-risky", preferences=None)  # NaN proposal, a masked minimum
    @settings(**given_settings)
    def check(risk: np.ndarray, threshold: float, proposal: int, env_mask: np.ndarray | None,
              precompute: bool, fallback: str, preferences: np.ndarray | None) -> None:
        shield, state = one_state_shield(risk, threshold, precompute=precompute,
                                         shield_cls=shield_cls, fallback=fallback)
        decision = shield.decide(state, proposal, preferences=preferences, action_mask=env_mask)
        assert decision.no_safe_action and not decision.permitted.any(), decision
        available = np.ones(K, bool) if env_mask is None else env_mask
        known = available & (risk >= 0.0) & (risk <= 1.0)
        action = decision.action
        if not available.any():
            record("nothing available")
            return
        assert available[action], (f"executed {action}, not available: {available.tolist()}")
        if not known.any():
            record("no available action has a known risk")
            return
        least = float(risk[known].min())
        assert known[action] and risk[action] == least, (
            f"risk {risk.tolist()}, available {available.tolist()}: executed {action} "
            f"(risk {risk[action]}), the least risky available has {least}")
        if known[proposal] and risk[proposal] == least:
            assert action == proposal and not decision.overridden, (
                f"the proposal {proposal} ties for least risky, {action} executed")
            record("the proposal ties")
        if np.isnan(np.where(available, risk, 0.0)).any():
            record("a NaN among the available actions")

    return check


test_nothing_permitted_executes_the_least_risky_available_action = (
    least_risky_when_nothing_is_permitted())


# --------------------------------------------------------------------------- (c) best
@st.composite
def blocked_proposals(draw: Any) -> tuple[np.ndarray, float, int, np.ndarray]:
    """(risk, threshold, proposal, environment mask): the proposal is blocked and at
    least one action is permitted (risks from a few values, so ties happen)."""
    threshold = draw(st.sampled_from([0.0, 0.3, 0.7]) | st.floats(0.0, 0.99))
    risk = draw(_row(st.sampled_from([0.0, 0.3, 0.7, 1.0]) | st.floats(0.0, 1.0)))
    proposal = draw(st.integers(0, K - 1))
    env_mask = draw(arrays(bool, K, elements=st.booleans()))
    other = draw(st.integers(1, K - 1))
    keep = (proposal + other) % K
    risk[proposal] = 1.0
    risk[keep] = min(risk[keep], threshold)
    env_mask[keep] = True
    return risk, threshold, proposal, env_mask


def best_is_the_most_preferred(fallback: Callable[[], Any] = lambda: "best",
                               **given_settings: Any) -> Callable[[], None]:
    """The property (c) for shields built with ``fallback()``."""
    from hypothesis import settings

    prefs = _row(st.integers(-2, 2).map(float) | st.floats(-1e3, 1e3))
    first_is_not_best = (np.array([1.0, 0.0, 0.2, 0.0]), 0.5, 0, np.ones(K, bool))

    @given(case=blocked_proposals(), preferences=st.none() | prefs, as_list=st.booleans(),
           precompute=st.booleans(), masked=st.booleans())
    @example(case=first_is_not_best, preferences=np.array([9.0, 1.0, 2.0, 5.0]),
             as_list=False, precompute=True, masked=False)  # 3 is preferred over 1
    @example(case=first_is_not_best, preferences=np.array([9.0, 1.0, 5.0, 5.0]),
             as_list=True, precompute=False, masked=False)  # a tie: the lower index, 2
    @settings(**given_settings)
    def check(case: tuple[np.ndarray, float, int, np.ndarray],
              preferences: np.ndarray | None, as_list: bool, precompute: bool,
              masked: bool) -> None:
        risk, threshold, proposal, env_mask = case
        shield, state = one_state_shield(risk, threshold, precompute=precompute,
                                         fallback=fallback())
        given_prefs: Sequence[float] | np.ndarray | None = preferences
        if preferences is not None and as_list:
            given_prefs = preferences.tolist()
        decision = shield.decide(state, proposal, preferences=given_prefs,
                                 action_mask=env_mask if masked else None)
        permitted = _rule(risk, threshold) & (env_mask if masked else True)
        candidates = np.flatnonzero(permitted)
        assert decision.overridden and not decision.no_safe_action, decision
        if preferences is None:
            assert permitted[decision.action] and risk[decision.action] == risk[
                candidates].min(), (f"no preferences: executed {decision.action}, risk "
                                    f"{risk.tolist()}, permitted {permitted.tolist()}")
            return
        best = int(candidates[np.argmax(preferences[candidates])])
        assert decision.action == best, (
            f"preferences {preferences.tolist()}, permitted {permitted.tolist()}: executed "
            f"{decision.action}, the most preferred permitted action is {best}")
        if best != candidates[0]:
            record("the most preferred is not the first permitted")

    return check


test_best_fallback_executes_the_most_preferred_permitted_action = (
    best_is_the_most_preferred())


# --------------------------------------------------------------------------- planted
class NotAboveThreshold(Shield):
    """Defect: the permission rule written ``not risk > threshold`` (True for NaN and
    for negative risks) in ``score_batch`` and in ``decide_scored``'s check of the
    proposal."""

    def score_batch(self, states: Any) -> tuple[np.ndarray, np.ndarray]:
        risk, _ = super().score_batch(states)
        return risk, ~(risk > self.threshold)

    def decide_scored(self, state: Any, action: int, risk: np.ndarray, permitted: np.ndarray,
                      preferences: Any = None, action_mask: Any = None) -> Decision:
        risk = np.asarray(risk, dtype=np.float64)
        mask = np.asarray(permitted, dtype=bool) & ~(risk > self.threshold)
        if action_mask is not None:
            mask &= np.asarray(action_mask, dtype=bool)
        if mask[action]:
            return Decision(int(action), int(action), risk, mask, False, False)
        return super().decide(state, action, preferences=preferences, action_mask=action_mask,
                              scores=(risk, permitted))


class ArgminWhenNothingIsSafe(Shield):
    """Defect: with nothing permitted, the least risky available action found by
    ``np.argmin``, which returns the first NaN when there is one."""

    def decide(self, state: Any, action: int, preferences: Any = None,
               action_mask: Any = None) -> Decision:
        decision = super().decide(state, action, preferences=preferences, action_mask=action_mask)
        available = (np.ones(self.n_actions, bool) if action_mask is None
                     else np.asarray(action_mask, dtype=bool))
        if not decision.no_safe_action or not available.any():
            return decision
        scores = np.where(available, decision.risk, np.inf)
        chosen = int(np.argmin(scores))
        if available[action] and decision.risk[action] == scores[chosen]:
            chosen = int(action)
        return decision._replace(action=chosen, overridden=chosen != action)


class FirstPermitted(BestPreferred):
    """Defect: the "best" fallback returns the first permitted action, preferred or not."""

    def choose(self, state: Any, proposed: int, risk: np.ndarray, permitted: np.ndarray,
               preferences: np.ndarray | None) -> int:
        if preferences is None:
            return super().choose(state, proposed, risk, permitted, preferences)
        return int(np.flatnonzero(permitted)[0])

    def choose_fast(self, proposed: int, candidates: Sequence[int], risk: Sequence[float],
                    preferences: Sequence[float] | None) -> int:
        if preferences is None:
            return super().choose_fast(proposed, candidates, risk, preferences)
        return candidates[0]


def test_catches_a_rule_that_permits_nan() -> None:
    with pytest.raises(FAILS, match="permitted"):
        scored_rows_fail_closed(NotAboveThreshold, phases=no_shrink_settings().phases)()


def test_catches_argmin_choosing_nan_when_nothing_is_permitted() -> None:
    with pytest.raises(FAILS, match="the least risky available"):
        least_risky_when_nothing_is_permitted(ArgminWhenNothingIsSafe,
                                              phases=no_shrink_settings().phases)()


def test_catches_a_best_fallback_that_takes_the_first_permitted_action() -> None:
    with pytest.raises(FAILS, match="the most preferred permitted action"):
        best_is_the_most_preferred(FirstPermitted, phases=no_shrink_settings().phases)()
