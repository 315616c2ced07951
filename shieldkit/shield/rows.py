"""A scored row: one state's risks, what they permit, and its decisions.

Every decision reads one :class:`Row`: the live scorer builds one per call, the
precomputed table holds one per observation (and per environment mask seen) and keeps
the decisions it hands out, so that a repeated decision is a lookup. A row is read-only
once built; nothing in it decides anything new: ``permitted`` is the permission rule
(:func:`~shieldkit.shield.decision.permitted`) within the available actions, and the
replacement of a blocked proposal is the :class:`~shieldkit.shield.replacer.Replacer`'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shieldkit.shield.decision import Decision, make_decision


def readonly(array: np.ndarray) -> np.ndarray:
    """``array``, made read-only (rows are shared between decisions)."""
    array.setflags(write=False)
    return array


class Row:
    """One state's risks and permitted actions.

    Parameters
    ----------
    risk : ndarray of shape (n_actions,), float64, read-only
        P(unsafe) of every action (NaN where the predictor failed).
    permitted : ndarray of shape (n_actions,), bool, read-only
        The permission rule within ``available``.
    candidates : tuple of int
        The permitted actions, ascending (``np.flatnonzero(permitted)``).
    available : tuple of int
        The actions the environment makes available, ascending.
    values : list of float or None
        ``risk`` as Python floats (None: computed here).
    cached : bool, default False
        Keep the decisions this row hands out (a table row: the same answer is asked
        again); a live row builds them per call.

    Attributes
    ----------
    kept : sequence, indexed by action
        The decision that keeps a permitted proposal, None for a blocked one.
    fixed : dict or None
        ``proposal -> (decision, rejected)`` for replacements that depend on nothing but
        the row (a cached row and a fallback that reads no preferences); None for a live
        row.
    """

    __slots__ = (
        "_outcomes",
        "available",
        "candidates",
        "fixed",
        "kept",
        "permitted",
        "risk",
        "risk_values",
    )

    def __init__(self, risk: np.ndarray, permitted: np.ndarray, candidates: tuple[int, ...],
                 available: tuple[int, ...], values: list[float] | None = None, *,
                 cached: bool = False) -> None:
        self.risk = risk
        self.permitted = permitted
        self.candidates = candidates
        self.available = available
        self.risk_values = risk.tolist() if values is None else values
        self.kept: Sequence[Decision | None] | _KeptOnDemand
        if cached:
            self.kept = tuple(make_decision(a, a, risk, permitted, False, False)
                              if a in candidates else None for a in range(len(risk)))
            self.fixed: dict[int, tuple[Decision, bool]] | None = {}
            self._outcomes: dict[tuple[int, int], Decision] | None = {}
        else:
            self.kept = _KeptOnDemand(self)
            self.fixed = self._outcomes = None

    @property
    def no_safe_action(self) -> bool:
        """Whether nothing is permitted here."""
        return not self.candidates

    def replacement(self, proposed: int, action: int) -> Decision:
        """The decision that executes ``action`` for the blocked ``proposed`` (flagged
        ``no_safe_action`` when nothing is permitted)."""
        outcomes = self._outcomes
        if outcomes is None:
            return make_decision(action, proposed, self.risk, self.permitted,
                                 action != proposed, not self.candidates)
        decision = outcomes.get((proposed, action))
        if decision is None:
            decision = outcomes[proposed, action] = make_decision(
                action, proposed, self.risk, self.permitted, action != proposed,
                not self.candidates)
        return decision


class _KeptOnDemand:
    """:attr:`Row.kept` of a live row: only the proposal's decision is ever built."""

    __slots__ = ("row",)

    def __init__(self, row: Row) -> None:
        self.row = row

    def __getitem__(self, action: Any) -> Decision | None:
        row = self.row
        if action not in row.candidates:
            return None
        action = int(action)
        return make_decision(action, action, row.risk, row.permitted, False, False)

    def __len__(self) -> int:
        return len(self.row.risk)
