"""Replacing a blocked proposal: the fallback, its re-check, and the no-safe-action rule.

When the proposal is not permitted, the shield asks its fallback for a replacement among
the permitted actions and checks the answer again: an answer that is not a permitted
action (or a fallback that raises) is replaced by the least risky permitted action and
counted as a rejection. When nothing is permitted the fallback is not asked: the shield's
:class:`~shieldkit.fallback.WhenNonePermitted` rule chooses (by default the least risky
available action, the proposal itself when it ties; or the action the user declared
safe; or a user callable, whose answer is checked) and the decision is flagged. If no
risk is known at all (the predictor failed) and no action was declared, the proposal
cannot be trusted either: the fallback chooses among the available actions (a
``fixed:<a>`` fallback is the natural "safe default"), and the decision is flagged.

A replacement that depends on nothing but the row (a fallback that reads no
preferences and draws no random numbers, or the no-safe rule without a callable) is
decided once per cached row and proposal and kept in ``Row.fixed``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.fallback import Fallback, WhenNonePermitted, checked_answer, least_risky_of
from shieldkit.shield.decision import Decision, ShieldStats
from shieldkit.shield.rows import Row

#: Up to this many actions the fallback is first asked on Python floats
#: (:meth:`Fallback.choose_fast <shieldkit.fallback.Fallback.choose_fast>`): a few numpy
#: calls on a 4-vector cost ~3 µs, the same in Python ~0.5 µs.
FEW_ACTIONS = 16


class Replacer:
    """The replacement rule of one shield.

    Parameters
    ----------
    fallback : Fallback
    n_actions : int
    stats : ShieldStats
        The shield's counters: :meth:`replace` records every decision it makes there.
    when_none_permitted : WhenNonePermitted or None
        The rule when nothing is permitted (None: ``"least-risky"``).
    """

    def __init__(self, fallback: Fallback, n_actions: int, stats: ShieldStats,
                 when_none_permitted: WhenNonePermitted | None = None) -> None:
        self.fallback = fallback
        self.none_permitted = when_none_permitted or WhenNonePermitted()
        self.n_actions = n_actions
        self.stats = stats
        self._uses_preferences = fallback.uses_preferences
        self._fixed_fallback = fallback.precomputable
        self._preference_shape = (n_actions,)

    def replace(self, row: Row, state: Any, proposed: int, preferences: Any) -> Decision:
        """The decision for the blocked ``proposed`` in ``row`` (``state`` is the
        observation, passed to a user callable), recorded in the counters.

        Parameters
        ----------
        row : Row
        state : observation
        proposed : int in [0, n_actions), not permitted in ``row``
        preferences : array-like of shape (n_actions,) or None
            Read only by a fallback that uses preferences.
        """
        if preferences is not None and not self._uses_preferences:
            preferences = None
        fixed = row.fixed
        if fixed is not None and preferences is None:
            known = fixed.get(proposed)
            if known is not None:
                self.stats.record(*known)
                return known[0]
        if row.candidates:
            action, rejected = self._fallback_answer(row, state, proposed, preferences)
            cacheable = self._fixed_fallback and preferences is None
        else:
            action, rejected = self._none_permitted_answer(row, state, proposed, preferences)
            # A cached row holds valid risks only (the table is built from them), so the
            # rule's answer depends on the row alone unless the rule is a callable.
            cacheable = self.none_permitted.precomputable
        decision = row.replacement(proposed, action)
        if fixed is not None and cacheable:
            fixed[proposed] = (decision, rejected)
        self.stats.record(decision, rejected)
        return decision

    def preference_values(self, preferences: Any) -> list[float] | None:
        """The preferences (shape (n_actions,)) as Python floats, checked; None stays None."""
        if preferences is None:
            return None
        if preferences.__class__ is not np.ndarray or preferences.dtype.kind != "f":
            preferences = np.asarray(preferences, dtype=np.float64)
        if preferences.shape != self._preference_shape:
            raise InvalidInputError(f"preferences has shape {preferences.shape}, expected "
                                    f"({self.n_actions},)")
        return preferences.tolist()

    def _fallback_answer(self, row: Row, state: Any, proposed: int, preferences: Any
                         ) -> tuple[int, bool]:
        """The fallback's answer among ``row.candidates`` and whether it was rejected
        (replaced by the least risky candidate). Few actions and plain preferences: the
        fallback's fast answer on Python floats first; anything else (or no fast answer)
        takes :meth:`ask_fallback`, which checks everything."""
        candidates = row.candidates
        if len(row.risk_values) <= FEW_ACTIONS and (
                preferences is None or (preferences.__class__ is np.ndarray
                                        and preferences.shape == self._preference_shape)):
            try:
                answer = self.fallback.choose_fast(
                    proposed, candidates, row.risk_values,
                    None if preferences is None else preferences.tolist())
            except Exception:  # decided again, and rejected, by the full path
                answer = None
            if answer.__class__ is int and answer in candidates:
                return answer, False
        answer = self.ask_fallback(row, state, proposed, preferences, candidates)
        if answer is None:
            return least_risky_of(candidates, row.risk_values), True
        return answer, False

    def ask_fallback(self, row: Row, state: Any, proposed: int, preferences: Any,
                     candidates: tuple[int, ...]) -> int | None:
        """The fallback's answer if it is one of ``candidates``, else None (a fallback
        that raises never unblocks an action)."""
        values = self.preference_values(preferences)
        fallback = self.fallback
        try:
            answer = None
            if len(row.risk_values) <= FEW_ACTIONS:
                answer = fallback.choose_fast(proposed, candidates, row.risk_values, values)
            if answer is None:
                allowed = row.permitted
                if candidates is not row.candidates:
                    allowed = np.zeros(self.n_actions, dtype=bool)
                    allowed[list(candidates)] = True
                answer = fallback.choose(state, proposed, row.risk, allowed,
                                         None if values is None else np.asarray(values))
        except Exception:  # a broken fallback must not unblock the action
            return None
        return checked_answer(answer, candidates)

    def _none_permitted_answer(self, row: Row, state: Any, proposed: int, preferences: Any
                               ) -> tuple[int, bool]:
        """What is executed when nothing is permitted: the shield's
        :class:`~shieldkit.fallback.WhenNonePermitted` rule among the available actions;
        when it knows no risk at all, the fallback's choice among them (never the
        proposal's by default). Returns the action and whether an answer was rejected."""
        usable = row.available
        action, rejected = self.none_permitted.choose(state, proposed, row.risk,
                                                      row.risk_values, usable)
        if action is None:
            action = self.ask_fallback(row, state, proposed, preferences, usable)
            if action is None:
                return usable[0], True
        return action, rejected
