"""Exhaustive verification of a shield against an oracle over a finite set of states.

For every state and every checked action, the shield's decision (permitted or not) is
compared with the oracle's ground truth (unsafe or not):

- a **false permit** is an unsafe transition the shield lets through (the error that
  matters for safety);
- a **false block** is a safe action the shield forbids (the cost of caution).

Examples
--------
>>> from shieldkit import OraclePredictor, Shield
>>> from shieldkit.envs import CliffWalkingModel, GridFeatures
>>> model = CliffWalkingModel(12, 4)
>>> shield = Shield(OraclePredictor(model), features=GridFeatures(12, 4, "index"))
>>> report = verify(shield, model, range(48))
>>> report.false_permits, report.false_blocks
(0, 0)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from shieldkit._io import jsonable
from shieldkit.errors import InvalidInputError
from shieldkit.shield import Shield
from shieldkit.verification.oracle import as_oracle
from shieldkit.verification.report import StateResult, VerificationReport


def _describe(obj: Any) -> str:
    text = repr(obj)
    return text if len(text) <= 300 else text[:297] + "..."


def _action_masks(actions: Any, n_states: int, n_actions: int) -> Callable[[int], np.ndarray]:
    if actions is None:
        full = np.ones(n_actions, dtype=bool)
        return lambda i: full
    if callable(actions):
        return lambda i: np.asarray(actions(i), dtype=bool).reshape(n_actions)
    array = np.asarray(actions)
    if array.size == 0 and array.ndim == 1:  # an empty list: nothing to check
        array = array.astype(np.int64)
    if array.dtype == np.bool_ and array.shape == (n_states, n_actions):
        return lambda i: array[i]
    if array.ndim == 1 and array.dtype.kind in "iu":
        if len(array) and (array.min() < 0 or array.max() >= n_actions):
            raise InvalidInputError(f"actions == {array.tolist()}, must be in [0, {n_actions})")
        mask = np.zeros(n_actions, dtype=bool)
        mask[array] = True
        return lambda i: mask
    raise InvalidInputError(
        f"actions has shape {array.shape} and dtype {array.dtype}; expected None, a list of "
        f"action indices, a bool array of shape ({n_states}, {n_actions}), or a callable "
        f"index -> bool mask")


def verify(shield: Shield, oracle: Any, states: Iterable[Any], *, actions: Any = None,
           labels: Sequence[Any] | None = None,
           metadata: dict[str, Any] | None = None) -> VerificationReport:
    """Compare ``shield`` with ``oracle`` on every state of ``states`` and every action.

    Parameters
    ----------
    shield : Shield
        Takes the states as observations (``shield.action_mask(state)``).
    oracle : Shield, SafetyModel or callable
        The ground truth; see :func:`as_oracle`.
    states : iterable of observations
        A finite set of states, for example ``range(48)`` for 12x4 Cliff Walking cells.
    actions : None, sequence of int, bool array of shape (n_states, n_actions), or callable
        Which actions to check. None: all. A list: those in every state. A bool array:
        per state (for example the environment's available moves). A callable: index of
        the state -> bool mask.
    labels : sequence or None
        A name per state recorded in the report (for example its BOXES cell).
    metadata : dict or None
        JSON-able context stored in the report.

    Returns
    -------
    VerificationReport
    """
    if not isinstance(shield, Shield):
        raise InvalidInputError(f"shield == {shield!r}, must be a Shield")
    truth_of = as_oracle(oracle)
    states = list(states)
    n_actions = shield.n_actions
    if labels is not None and len(labels) != len(states):
        raise InvalidInputError(f"labels has {len(labels)} entries, states has {len(states)}")
    checked_of = _action_masks(actions, len(states), n_actions)
    failures_before = shield.stats.predictor_failures
    n_pairs = n_unsafe = n_fp = n_fb = 0
    errors = []
    for i, state in enumerate(states):
        risk, permitted = shield.score(state)  # one scoring per state: one failure count
        unsafe = truth_of(state)
        if unsafe.shape != (n_actions,):
            raise InvalidInputError(f"the oracle returned a mask of shape {unsafe.shape} for "
                                    f"state {state!r}, expected ({n_actions},)")
        checked = checked_of(i)
        fp = np.flatnonzero(checked & unsafe & permitted)
        fb = np.flatnonzero(checked & ~unsafe & ~permitted)
        n_pairs += int(checked.sum())
        n_unsafe += int((checked & unsafe).sum())
        n_fp += len(fp)
        n_fb += len(fb)
        if len(fp) or len(fb):
            errors.append(StateResult(
                index=i, state=jsonable(state),
                label=None if labels is None else jsonable(labels[i]),
                unsafe=unsafe.tolist(), permitted=permitted.tolist(),
                risk=[None if math.isnan(r) else float(r) for r in risk],
                false_permits=fp.tolist(), false_blocks=fb.tolist()))
    return VerificationReport(
        n_states=len(states), n_pairs=n_pairs, n_unsafe=n_unsafe, false_permits=n_fp,
        false_blocks=n_fb, errors=errors, shield=_describe(shield), oracle=_describe(oracle),
        metadata=dict(metadata or {}),
        predictor_failures=shield.stats.predictor_failures - failures_before)
