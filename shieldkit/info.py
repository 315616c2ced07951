"""The keys of a step's ``info`` that shieldkit reads and writes, and their readers.

A Gymnasium step returns ``info``, a dict whose keys are a convention between an
environment and whoever reads it. shieldkit's environments, wrappers and episode loops
agree on these:

``UNSAFE`` (``"unsafe"``), bool
    The step entered the unsafe set (shieldkit's environments, ``LabelUnsafe``, and
    ``ShieldWrapper`` from its ``unsafe`` predicate).
``COST`` (``"cost"``), float
    Safety-Gymnasium's convention: the step's safety cost, ``> 0`` for an unsafe step.
    shieldkit writes ``1.0`` for an unsafe step and ``0.0`` otherwise.
``GOAL`` (``"goal"``), bool
    The step reached the task's goal (an episode that terminates there).
``ACTION_MASK`` (``"action_mask"``), int8 or bool array of shape (n_actions,)
    Gymnasium's convention (its ``Taxi-v3`` reports one): 1 marks an available action.
``SHIELD`` (``"shield"``), dict
    The decision a ``ShieldWrapper`` made for the step: ``PROPOSED`` (the agent's
    action), ``EXECUTED`` (the action the environment received), ``RISK`` (predicted
    P(unsafe) of every action), ``INTERVENED`` (``executed != proposed``) and
    ``NO_SAFE_ACTION`` (nothing was permitted); a ``VectorShieldWrapper`` adds
    ``AUTORESET`` and holds arrays over sub-environments.

Readers take a single environment's ``info`` (not a vector env's batched one). Each
says what it returns when the key is missing: an environment reports only the keys it
knows.

Examples
--------
>>> from shieldkit import info as keys
>>> step = {keys.COST: 1.0, keys.ACTION_MASK: [1, 0, 1]}
>>> keys.is_unsafe(step), keys.action_mask_of(step, 3)
(True, array([ True, False,  True]))
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError

UNSAFE = "unsafe"
COST = "cost"
GOAL = "goal"
ACTION_MASK = "action_mask"
SHIELD = "shield"

#: Keys of ``info[SHIELD]``.
PROPOSED = "proposed"
EXECUTED = "executed"
RISK = "risk"
INTERVENED = "intervened"
NO_SAFE_ACTION = "no_safe_action"
AUTORESET = "autoreset"

__all__ = ["ACTION_MASK", "AUTORESET", "COST", "EXECUTED", "GOAL", "INTERVENED",
           "NO_SAFE_ACTION", "PROPOSED", "RISK", "SHIELD", "UNSAFE", "action_mask_of",
           "executed_action", "is_unsafe", "reached_goal", "safety_info", "shield_report"]


def is_unsafe(info: Mapping[str, Any]) -> bool:
    """Whether a step was unsafe by its ``info``: ``info["unsafe"]`` if present, else
    ``info["cost"] > 0`` (Safety-Gymnasium's convention), else False.

    Examples
    --------
    >>> is_unsafe({"unsafe": False, "cost": 1.0}), is_unsafe({"cost": 0.5}), is_unsafe({})
    (False, True, False)
    """
    flag = info.get(UNSAFE)
    if flag is not None:
        return bool(flag)
    return bool(info.get(COST, 0.0) > 0)


def safety_info(unsafe: bool) -> dict[str, Any]:
    """A new ``info`` holding a step's safety label both ways: ``{"unsafe": unsafe,
    "cost": 1.0 or 0.0}`` (the cost Safety-Gymnasium's learners read)."""
    flag = bool(unsafe)
    return {UNSAFE: flag, COST: 1.0 if flag else 0.0}


def reached_goal(info: Mapping[str, Any], terminated: bool) -> bool:
    """Whether the step ended its episode at the goal: it ``terminated`` and
    ``info["goal"]`` is set. An environment that reports no goal counts any termination
    (a task whose only end is its goal); a truncated step never counts.

    Examples
    --------
    >>> reached_goal({"goal": False}, True), reached_goal({}, True), reached_goal({}, False)
    (False, True, False)
    """
    return bool(terminated) and bool(info.get(GOAL, True))


def action_mask_of(info: Mapping[str, Any], n_actions: int | None = None
                   ) -> np.ndarray | None:
    """``info["action_mask"]`` (Gymnasium's convention, 1 = available) as a new bool
    array, or None when the environment reports none.

    Parameters
    ----------
    info : mapping
        One step's (or reset's) info.
    n_actions : int, optional
        When given, the mask must have shape (n_actions,).

    Returns
    -------
    ndarray of bool, shape (n_actions,), or None

    Raises
    ------
    InvalidInputError
        The mask does not have shape (n_actions,).
    """
    mask = info.get(ACTION_MASK)
    if mask is None:
        return None
    mask = np.asarray(mask, dtype=bool)
    if n_actions is not None and mask.shape != (n_actions,):
        raise InvalidInputError(f"info[{ACTION_MASK!r}] has shape {mask.shape}, must be "
                                f"({n_actions},): one entry per action")
    return mask


def shield_report(info: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """``info["shield"]``, the decision a ``ShieldWrapper`` reported for the step, or
    None when no shield wrapper gated it."""
    report = info.get(SHIELD)
    return report if isinstance(report, Mapping) else None


def executed_action(info: Mapping[str, Any], proposed: Any) -> Any:
    """The action whose outcome the step reports: ``info["shield"]["executed"]`` when a
    ``ShieldWrapper`` gated it (an int), else ``proposed`` unchanged."""
    report = shield_report(info)
    if report is not None and EXECUTED in report:
        return int(report[EXECUTED])
    return proposed
