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
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from shieldkit._decision_table import make_decision
from shieldkit._scoring import FEW_ACTIONS
from shieldkit.decision import Decision, ShieldStats
from shieldkit.errors import InvalidInputError
from shieldkit.fallback import Fallback, WhenNonePermitted, checked_answer, least_risky_of


class Replacer:
    """The replacement rule of one shield.

    Parameters
    ----------
    fallback : Fallback
    n_actions : int
    stats : ShieldStats
        The shield's counters (decisions, overrides, no-safe-action events, rejections).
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
        self._choose_fast = fallback.choose_fast
        self._preference_shape = (n_actions,)
        self._every_action = tuple(range(n_actions))
        self._candidates: dict[bytes, tuple[int, ...]] = {}

    def preference_values(self, preferences: Any) -> list[float] | None:
        """The preferences as Python floats, checked, if the fallback reads them."""
        if preferences is None or not self._uses_preferences:
            return None
        if preferences.__class__ is not np.ndarray or preferences.dtype.kind != "f":
            preferences = np.asarray(preferences, dtype=np.float64)
        if preferences.shape != (self.n_actions,):
            raise InvalidInputError(f"preferences has shape {preferences.shape}, expected "
                                    f"({self.n_actions},)")
        return preferences.tolist()

    def answer(self, state: Any, proposed: int, risk: np.ndarray, mask: np.ndarray,
               preferences: Any, candidates: tuple[int, ...], values: list | None
               ) -> int | None:
        """The fallback's answer if it is a permitted action (one of ``candidates``),
        else None. ``values`` are the risks as Python floats (few actions) or None."""
        pref_values = self.preference_values(preferences)
        fallback = self.fallback
        try:
            answer = None
            if values is not None:
                answer = fallback.choose_fast(proposed, candidates, values, pref_values)
            if answer is None:
                prefs = None if pref_values is None else np.asarray(pref_values)
                answer = fallback.choose(state, proposed, risk, mask, prefs)
        except Exception:  # a broken fallback must not unblock the action
            return None
        return checked_answer(answer, candidates)

    def replace(self, state: Any, proposed: int, risk: np.ndarray, mask: np.ndarray,
                preferences: Any, available: np.ndarray | None, values: list | None
                ) -> Decision:
        """The decision for a blocked ``proposed``: ``mask`` (bool, (n_actions,)) is what
        the shield permits, ``available`` the environment's mask or None."""
        stats = self.stats
        stats.decisions += 1
        if values is None:
            values = risk.tolist()
        few = len(values) <= FEW_ACTIONS
        if few:  # the permitted indices of each mask, computed once
            key = mask.tobytes()
            candidates = self._candidates.get(key)
            if candidates is None:
                candidates = self._candidates[key] = tuple(np.flatnonzero(mask).tolist())
        else:
            candidates = tuple(np.flatnonzero(mask).tolist())
        if few and candidates:
            # The fallback's fast answer on Python values when the preferences are a plain
            # array; anything else takes the full path below, which checks everything.
            prefs: list[float] | Literal[False] | None = None  # False: take the full path
            if preferences is not None and self._uses_preferences:
                prefs = (preferences.tolist() if preferences.__class__ is np.ndarray
                         and preferences.shape == self._preference_shape else False)
            if prefs is not False:
                try:
                    answer = self._choose_fast(proposed, candidates, values, prefs)
                except Exception:  # decided again, and rejected, by the full path
                    answer = None
                if answer.__class__ is int and answer in candidates:
                    stats.overrides += 1
                    return make_decision(answer, proposed, risk, mask, True, False)
        if not candidates:
            usable = (self._every_action if available is None
                      else tuple(np.flatnonzero(available).tolist()))
            return self.none_permitted_decision(state, proposed, risk, mask, preferences,
                                                usable, values)
        answer = self.answer(state, proposed, risk, mask, preferences, candidates,
                             values if len(values) <= FEW_ACTIONS else None)
        if answer is None:
            stats.fallback_rejections += 1
            answer = least_risky_of(candidates, values)
        stats.overrides += 1
        return make_decision(answer, proposed, risk, mask, True, False)

    def none_permitted_decision(self, state: Any, proposed: int, risk: np.ndarray,
                                mask: np.ndarray, preferences: Any,
                                usable: tuple[int, ...], values: list) -> Decision:
        """The decision when nothing is permitted (``mask`` all False): the shield's
        :class:`~shieldkit.fallback.WhenNonePermitted` rule among the ``usable`` actions,
        counted (no-safe-action event, override, rejection; not the decision itself)."""
        stats = self.stats
        stats.no_safe_action += 1
        action, rejected = self.none_permitted.choose(state, proposed, risk, values, usable)
        if rejected:
            stats.fallback_rejections += 1
        if action is None:  # nothing known: the fallback's choice, never the proposal's
            allowed = np.zeros(self.n_actions, dtype=bool)
            allowed[list(usable)] = True
            action = self.answer(state, proposed, risk, allowed, preferences, usable, None)
            if action is None:
                stats.fallback_rejections += 1
                action = usable[0]
        if action != proposed:
            stats.overrides += 1
        return make_decision(action, proposed, risk, mask, action != proposed, True)

    def replace_precomputed(self, blocked: Any, state: Any, preferences: Any) -> Decision:
        """The decision for a blocked table entry (:class:`_decision_table._Blocked`) of
        the observation ``state``."""
        stats = self.stats
        stats.decisions += 1
        decision = blocked.fixed
        if decision is None and blocked.no_safe:  # a callable rule: asked every time
            row = blocked.row
            return self.none_permitted_decision(state, blocked.proposed, row.risk,
                                                row.permitted, preferences, row.available,
                                                row.risk_values)
        if decision is None or (preferences is not None and self._uses_preferences
                                and not decision.no_safe_action):
            row = blocked.row
            answer = self.answer(state, blocked.proposed, row.risk, row.permitted,
                                 preferences, row.candidates, row.risk_values)
            if answer is None:
                stats.fallback_rejections += 1
                answer = least_risky_of(row.candidates, row.risk_values)
            decision = blocked.outcome(answer)
        elif blocked.rejected:
            stats.fallback_rejections += 1
        if decision.no_safe_action:
            stats.no_safe_action += 1
        if decision.overridden:
            stats.overrides += 1
        return decision
