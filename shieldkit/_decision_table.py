"""Every decision of a shield over a finite observation space, computed once.

The table maps an observation to a dict ``action -> item``. A permitted action's item is
its :class:`~shieldkit.decision.Decision` itself, so a permitted step costs two dict
lookups. A blocked action's item is first the observation's :class:`_Row` and, after
the first time it is asked, a :class:`_Blocked` entry holding the replacement
(precomputed when the fallback allows it) and one cached decision per executed action.
Environment action masks get entries of their own, built on first sight.

Nothing here decides anything new: the rows come from the predictor's batch answers and
:func:`~shieldkit.decision.permitted`, and a blocked proposal is replaced by the rule of
:meth:`~shieldkit.Shield.decide` (:func:`replacement`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shieldkit.decision import Decision, permitted
from shieldkit.errors import InvalidInputError
from shieldkit.fallback import Fallback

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


def least_risky_of(candidates: Sequence[int], risk: Sequence[float]) -> int:
    """The first candidate of smallest risk; NaN counts as +inf; the first candidate
    when no risk is a number."""
    best, best_value = candidates[0], float("inf")
    for action in candidates:
        value = risk[action]
        if value < best_value:  # False for NaN
            best, best_value = action, value
    return best


def checked_answer(action: Any, candidates: Sequence[int]) -> int | None:
    """A fallback's answer as an int if it is one of the permitted ``candidates``, else
    None (a bool, a float or an action out of range is never accepted)."""
    if action.__class__ is not int and not isinstance(action, np.integer):
        return None
    action = int(action)
    return action if action in candidates else None


def no_safe_replacement(proposed: int, available: Sequence[int], risk: Sequence[float]
                        ) -> int | None:
    """What a shield executes when it permits nothing: the least risky available action,
    or the proposal itself when it is available and as little risky, since replacing it
    would change the agent's choice for no safety. None when no available action has a
    known risk (the predictor failed): the shield then asks its fallback."""
    if not available:  # nothing available at all: keep the proposal
        return proposed
    if all(risk[a] != risk[a] for a in available):  # every risk NaN
        return None
    best = least_risky_of(available, risk)
    if proposed in available and risk[proposed] == risk[best]:
        return proposed
    return best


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

    ``fixed`` is the decision when it does not depend on the agent's preferences (None
    otherwise); ``rejected`` says the fallback's own answer was not permitted, so each
    use counts a fallback rejection.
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
    """

    def __init__(self, observations: list[Any], risk: np.ndarray, threshold: float,
                 fallback: Fallback) -> None:
        self.n_actions = risk.shape[1]
        self.threshold = threshold
        self.fallback = fallback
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
            action = no_safe_replacement(proposed, row.available, row.risk_values)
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
