"""What a shield decides, what it counts, and the one rule by which it permits an action.

**The permission rule.** An action is *permitted* when its risk is a probability no
greater than the threshold: ``0 <= risk <= threshold``. A NaN risk, or one outside
[0, 1] (a broken predictor), is never permitted: the shield fails closed.
:func:`permitted` applies the rule to arrays and :func:`permits` to one float; every
part of shieldkit that needs the rule calls one of them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

_new_tuple = tuple.__new__


def permitted(risk: np.ndarray, threshold: float) -> np.ndarray:
    """The permission rule on an array: ``(risk >= 0) & (risk <= threshold)``.

    Parameters
    ----------
    risk : ndarray of any shape, float
    threshold : float in [0, 1]

    Returns
    -------
    ndarray of bool, the shape of ``risk`` (False where ``risk`` is NaN)
    """
    return (risk >= 0.0) & (risk <= threshold)


def permits(risk: float, threshold: float) -> bool:
    """The permission rule on one float (False for NaN)."""
    return 0.0 <= risk <= threshold


def valid_risk(risk: np.ndarray) -> np.ndarray:
    """Which entries are probabilities, ``0 <= risk <= 1`` (False for NaN): the others
    are predictor failures."""
    return (risk >= 0.0) & (risk <= 1.0)


class Decision(NamedTuple):
    """What the shield decided for one step.

    Attributes
    ----------
    action : int
        The action to execute.
    proposed : int
        The agent's proposal.
    risk : ndarray of shape (n_actions,)
        Predicted P(unsafe) of every action (NaN where the predictor failed).
    permitted : ndarray of bool, shape (n_actions,)
        Which actions the shield permits (and the environment makes available).
    overridden : bool
        Whether ``action != proposed`` because the proposal was not permitted.
    no_safe_action : bool
        No action was permitted: ``action`` is the least risky one (the proposal itself
        when it ties for least risky), not a safe one.
    """

    action: int
    proposed: int
    risk: np.ndarray
    permitted: np.ndarray
    overridden: bool
    no_safe_action: bool


def make_decision(action: int, proposed: int, risk: np.ndarray, permitted_mask: np.ndarray,
                  overridden: bool, no_safe_action: bool) -> Decision:
    """A :class:`Decision` built through ``tuple.__new__`` (half the NamedTuple
    constructor's cost: the shield's tables build one per (observation, action))."""
    return _new_tuple(Decision, (action, proposed, risk, permitted_mask, overridden,
                                 no_safe_action))


class BatchDecision(NamedTuple):
    """What the shield decided for a batch of states (one row per state).

    Attributes
    ----------
    action, proposed : ndarray of shape (n,), int64
    risk : ndarray of shape (n, n_actions), float64
        NaN where the predictor failed (and in rows that were not decided).
    permitted : ndarray of shape (n, n_actions), bool
    overridden, no_safe_action : ndarray of shape (n,), bool
    decided : ndarray of shape (n,), bool
        Rows the shield decided; the others passed their proposal through unchecked
        (for example a vector environment's rows that are about to autoreset).
    """

    action: np.ndarray
    proposed: np.ndarray
    risk: np.ndarray
    permitted: np.ndarray
    overridden: np.ndarray
    no_safe_action: np.ndarray
    decided: np.ndarray


@dataclass
class ShieldStats:
    """Counters since construction or the last :meth:`Shield.reset_stats`.

    Attributes
    ----------
    decisions : int
        Decisions made (``decide``, and each decided row of ``decide_batch``).
    overrides : int
        Decisions whose executed action differs from the proposal.
    no_safe_action : int
        Decisions in which no action was permitted.
    predictor_failures : int
        Scorings in which the predictor raised or answered outside [0, 1] (fail closed).
    fallback_rejections : int
        Fallback answers that were not a permitted action (replaced by the least risky
        permitted action).
    """

    decisions: int = 0
    overrides: int = 0
    no_safe_action: int = 0
    predictor_failures: int = 0
    fallback_rejections: int = 0

    def record(self, decision: Decision, rejected: bool = False) -> None:
        """Count one decision: the override and the no-safe-action event it shows, and
        ``rejected``, whether a fallback answer (or a declared action) was replaced."""
        self.decisions += 1
        if decision.overridden:
            self.overrides += 1
        if decision.no_safe_action:
            self.no_safe_action += 1
        if rejected:
            self.fallback_rejections += 1

    def record_kept(self, n: int = 1) -> None:
        """Count ``n`` decisions that kept a permitted proposal."""
        self.decisions += n

    def record_failures(self, n: int = 1) -> None:
        """Count ``n`` scorings in which the predictor failed (each fails closed)."""
        self.predictor_failures += n

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return asdict(self)
