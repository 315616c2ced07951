"""Every decision of a shield over a finite observation space, computed once.

The table maps an observation to a dict ``action -> item``. A permitted action's item is
its :class:`~shieldkit.decision.Decision` itself, so a permitted step costs two dict
lookups. A blocked action's item is first the observation's :class:`_Row` and, after
the first time it is asked, a :class:`_Blocked` entry holding the replacement
(precomputed when the fallback, or the shield's :class:`~shieldkit.fallback.WhenNonePermitted`
rule when nothing is permitted, allows it) and one cached decision per executed action.
Environment action masks get entries of their own, built on first sight.

Nothing here decides anything new: the rows come from the predictor's batch answers and
:func:`~shieldkit.decision.permitted`, and a blocked proposal is replaced by the rule of
:meth:`~shieldkit.Shield.decide` (:func:`replacement`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit._scoring import checked_output
from shieldkit.decision import Decision, permitted, valid_risk
from shieldkit.errors import InvalidInputError
from shieldkit.fallback import (  # the rules, written once (re-exported for old imports)
    Fallback,
    WhenNonePermitted,
    checked_answer,
    least_risky_of,
    no_safe_replacement,
)
from shieldkit.features import FeatureMap
from shieldkit.predictors.base import EffectPredictor

__all__ = ["MAX_MASKED_ENTRIES", "DecisionTable", "checked_answer", "least_risky_of",
           "make_decision", "no_safe_replacement"]

#: Masked entries cached beyond the observations' own (one per distinct mask seen).
MAX_MASKED_ENTRIES = 100_000

_new_decision = tuple.__new__  # Decision(...) through tuple.__new__: half the cost


def make_decision(action: int, proposed: int, risk: np.ndarray, permitted_mask: np.ndarray,
                  overridden: bool, no_safe_action: bool) -> Decision:
    """A :class:`Decision` built without the NamedTuple constructor's overhead."""
    return _new_decision(Decision, (action, proposed, risk, permitted_mask, overridden,
                                    no_safe_action))


def _readonly(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


class _Row:
    """One observation (or observation and mask): risks and what they permit."""

    __slots__ = ("available", "candidates", "permitted", "risk", "risk_values")

    def __init__(self, risk: np.ndarray, permitted_mask: np.ndarray,
                 available: tuple[int, ...]) -> None:
        self.risk = risk
        self.permitted = permitted_mask
        self.risk_values = risk.tolist()
        self.candidates = tuple(np.flatnonzero(permitted_mask).tolist())
        self.available = available


class _Blocked:
    """One blocked (observation, proposal): the replacement's cached decisions.

    ``fixed`` is the decision when it does not depend on the agent's preferences nor on
    a user callable (None otherwise); ``rejected`` says the fallback's own answer was not
    permitted (or, when nothing is, the declared action is unavailable), so each use
    counts a fallback rejection.
    """

    __slots__ = ("candidates", "fixed", "no_safe", "outcomes", "proposed", "rejected",
                 "risk_values", "row")

    def __init__(self, row: _Row, proposed: int, fixed: Decision | None,
                 rejected: bool) -> None:
        self.row = row
        self.candidates = row.candidates
        self.risk_values = row.risk_values
        self.no_safe = not row.candidates
        self.proposed = proposed
        self.fixed = fixed
        self.rejected = rejected
        self.outcomes: dict[int, Decision] = {}

    def outcome(self, action: int) -> Decision:
        decision = self.outcomes.get(action)
        if decision is None:
            row = self.row
            decision = self.outcomes[action] = make_decision(
                action, self.proposed, row.risk, row.permitted, True, False)
        return decision


def _entry(row: _Row, n_actions: int) -> dict[int, Any]:
    entry: dict[int, Any] = {}
    for action in range(n_actions):
        if row.permitted[action]:
            entry[action] = make_decision(action, action, row.risk, row.permitted, False,
                                          False)
        else:
            entry[action] = row
    return entry


def build_table(predictor: EffectPredictor, features: FeatureMap, threshold: float,
                fallback: Fallback, when_none_permitted: WhenNonePermitted | None = None
                ) -> DecisionTable | None:
    """The table of every observation of ``features`` (finite), from one batch call of
    ``predictor``; None if the predictor raises or breaks the output contract anywhere
    (the shield then scores live, where each failure is counted and fails closed)."""
    observations = features.all_observations()
    states = features.transform(observations)
    n, k = len(observations), predictor.n_actions_
    try:
        risk = predictor.predict_proba_unchecked(np.repeat(states, k, axis=0),
                                                 np.tile(np.arange(k), n))
        risk = checked_output(risk, (n * k,)).reshape(n, k)
    except Exception:  # a failing predictor is scored live, fail-closed
        return None
    if not valid_risk(risk).all():
        return None  # scored live, where failures are counted per decision
    return DecisionTable(observations.tolist(), risk, threshold, fallback,
                         when_none_permitted)


class DecisionTable:
    """The decisions of one shield (predictor, threshold, fallback) over observations.

    Parameters
    ----------
    observations : list
        Hashable observations (for example the ints ``0 .. n - 1``).
    risk : ndarray of shape (n_observations, n_actions)
        Valid probabilities (the shield builds no table from a failing predictor).
    threshold : float
    fallback : Fallback
    when_none_permitted : WhenNonePermitted or None
        The rule when nothing is permitted (None: ``"least-risky"``).
    """

    def __init__(self, observations: list[Any], risk: np.ndarray, threshold: float,
                 fallback: Fallback, when_none_permitted: WhenNonePermitted | None = None
                 ) -> None:
        self.n_actions = risk.shape[1]
        self.threshold = threshold
        self.fallback = fallback
        self.none_permitted = when_none_permitted or WhenNonePermitted()
        self._precompute_fallback = fallback.precomputable
        # For the shield's inlined fast path of a blocked proposal (Shield.decide).
        self.uses_preferences = fallback.uses_preferences
        self.choose_fast = fallback.choose_fast
        self.preference_shape = (self.n_actions,)
        self.entries: dict[Any, dict[int, Any]] = {}
        self._rows: dict[Any, _Row] = {}
        mask = permitted(risk, threshold)
        every_action = tuple(range(self.n_actions))
        for obs, risk_row, mask_row in zip(observations, risk, mask, strict=True):
            row = _Row(_readonly(risk_row.copy()), _readonly(mask_row.copy()), every_action)
            self._rows[obs] = row
            self.entries[obs] = _entry(row, self.n_actions)
        self.masked: dict[tuple[Any, bytes], dict[int, Any]] = {}

    def row(self, observation: Any) -> _Row:
        """The row of an observation (KeyError if unknown)."""
        return self._rows[observation]

    def score_rows(self, observations: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask of a batch of observations, (n, n_actions) each."""
        rows = [self._rows[self.key(obs)] for obs in observations]
        k = self.n_actions
        return (np.array([row.risk for row in rows]).reshape(-1, k),
                np.array([row.permitted for row in rows]).reshape(-1, k))

    def key(self, observation: Any) -> Any:
        """The key of an observation: itself, or the scalar of a 0-d or one-element array
        (which the live path accepts too); raises InvalidInputError for anything else."""
        entries = self.entries
        try:
            if observation in entries:
                return observation
        except TypeError:  # an unhashable array
            pass
        try:
            array = np.asarray(observation)
            if array.size == 1 and array.dtype.kind in "biuf" and array.item() in entries:
                return array.item()
        except (TypeError, ValueError):
            pass
        raise InvalidInputError(f"state == {observation!r}, must be an observation in "
                                f"[0, {len(entries)})")

    def masked_entry(self, observation: Any, mask: Any) -> dict[int, Any]:
        """The entry of an observation under an environment mask (array-like of bool or
        0/1, shape (n_actions,)); cached up to :data:`MAX_MASKED_ENTRIES` masks.

        A 1-D mask of one-byte items (bool, int8, uint8: Gymnasium's masks) is keyed by
        its bytes, which then say exactly which actions are available; other masks are
        converted to bool first.
        """
        if mask.__class__ is not np.ndarray:
            mask = np.asarray(mask)
        if mask.ndim == 1 and mask.itemsize == 1:
            key = (observation, mask.tobytes())
            entry = self.masked.get(key)
            if entry is not None:
                return entry
        if mask.shape != (self.n_actions,):
            raise InvalidInputError(f"action_mask has shape {mask.shape}, expected "
                                    f"({self.n_actions},)")
        available = mask.astype(bool)
        key = (observation, (mask if mask.itemsize == 1 else available).tobytes())
        entry = self.masked.get(key)
        if entry is None:
            base = self._rows[observation]
            row = _Row(base.risk, _readonly(base.permitted & available),
                       tuple(np.flatnonzero(available).tolist()))
            entry = _entry(row, self.n_actions)
            if len(self.masked) < MAX_MASKED_ENTRIES:
                self.masked[key] = entry
        return entry

    def blocked(self, entry: dict[int, Any], proposed: int) -> _Blocked:
        """The blocked item of ``proposed`` in ``entry``, built on first use."""
        item = entry[proposed]
        if item.__class__ is _Blocked:
            return item
        row: _Row = item
        fixed, rejected = None, False
        if not row.candidates:  # nothing permitted: the same answer whatever the fallback
            rule = self.none_permitted
            if rule.precomputable:  # else (a callable) decided per call by the Replacer
                action, rejected = rule.choose(None, proposed, row.risk, row.risk_values,
                                               row.available)
                assert action is not None  # a table holds valid risks only: never all NaN
                fixed = make_decision(action, proposed, row.risk, row.permitted,
                                      action != proposed, True)
        elif self._precompute_fallback:
            try:
                answer = self.fallback.choose_fast(proposed, row.candidates,
                                                   row.risk_values, None)
                if answer is None:
                    answer = self.fallback.choose(None, proposed, row.risk, row.permitted,
                                                  None)
            except Exception:  # a broken fallback must not unblock the action
                answer = None
            action = checked_answer(answer, row.candidates)
            rejected = action is None
            if action is None:
                action = least_risky_of(row.candidates, row.risk_values)
            fixed = make_decision(action, proposed, row.risk, row.permitted, True, False)
        blocked = entry[proposed] = _Blocked(row, proposed, fixed, rejected)
        for action in row.candidates:  # every permitted replacement, decided once
            blocked.outcome(action)
        return blocked
