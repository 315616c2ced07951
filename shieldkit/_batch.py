"""Deciding states already scored: many at once (one scoring call, the shield's rule per
row), or one whose risk row the caller has."""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit._decision_table import make_decision
from shieldkit._replacement import Replacer
from shieldkit._scoring import FEW_ACTIONS
from shieldkit.decision import BatchDecision, Decision
from shieldkit.decision import permitted as permitted_by_rule
from shieldkit.errors import InvalidInputError


def decide_row(shield: Any, replacer: Replacer, state: Any, action: int, risk: Any,
               permitted: Any, preferences: Any, action_mask: Any) -> Decision:
    """:meth:`shieldkit.Shield.decide_scored` (see there) of a checked ``action``: the
    permission rule on ``risk`` within ``permitted`` and the environment mask, then the
    shield's replacement rule; the counters are the shield's."""
    risk = np.asarray(risk, dtype=np.float64)
    mask = np.asarray(permitted, dtype=bool)
    k = shield.n_actions
    if risk.shape != (k,) or mask.shape != (k,):
        raise InvalidInputError(f"risk and permitted have shapes {risk.shape} and "
                                f"{mask.shape}, expected ({k},)")
    mask = mask & permitted_by_rule(risk, shield.threshold)
    available = None if action_mask is None else shield._check_mask(action_mask)
    if available is not None:
        mask = mask & available
    if mask[action]:
        shield.stats.decisions += 1
        return make_decision(int(action), int(action), risk, mask, False, False)
    values = risk.tolist() if k <= FEW_ACTIONS else None
    return replacer.replace(state, int(action), risk, mask, preferences, available, values)


def decide_rows(shield: Any, replacer: Replacer, observations: Any, actions: Any,
                preferences: Any, action_masks: Any, decided: Any,
                scores: tuple[np.ndarray, np.ndarray] | None) -> BatchDecision:
    """:meth:`shieldkit.Shield.decide_batch` (see there): the rows' scores in one call
    (or ``scores``), the permission rule and the environment masks, then the shield's
    replacement rule for each blocked row; the counters are the shield's."""
    proposed = np.asarray(actions)
    n, k = len(proposed), shield.n_actions
    if (proposed.ndim != 1 or proposed.dtype.kind not in "iu"
            or (n and (proposed.min() < 0 or proposed.max() >= k))):
        raise InvalidInputError(f"actions == {actions!r}, must be {n} ints in [0, {k})")
    proposed = proposed.astype(np.int64)
    rows = np.ones(n, dtype=bool) if decided is None else np.asarray(decided, dtype=bool)
    if rows.shape != (n,):
        raise InvalidInputError(f"decided has shape {rows.shape}, expected ({n},)")
    if scores is None:
        risk = np.full((n, k), np.nan)
        mask = np.zeros((n, k), dtype=bool)
        if rows.any():
            active = np.flatnonzero(rows)
            chosen = (observations if rows.all()
                      else [observations[i] for i in active.tolist()])
            risk[active], mask[active] = shield.score_observations(chosen)
    else:
        risk, mask = scores
        mask = mask & permitted_by_rule(risk, shield.threshold)
    masks = None
    if action_masks is not None:
        masks = np.asarray(action_masks, dtype=bool)
        if masks.shape != (n, k):
            raise InvalidInputError(f"action_masks has shape {masks.shape}, expected "
                                    f"({n}, {k})")
        mask = mask & masks
    prefs = None
    if preferences is not None:
        prefs = np.asarray(preferences, dtype=np.float64)
        if prefs.shape != (n, k):
            raise InvalidInputError(f"preferences has shape {prefs.shape}, expected "
                                    f"({n}, {k})")
    executed = proposed.copy()
    overridden = np.zeros(n, dtype=bool)
    no_safe = np.zeros(n, dtype=bool)
    ok = mask[np.arange(n), proposed] | ~rows
    shield.stats.decisions += int(rows.sum()) - int((~ok).sum())
    for i in np.flatnonzero(~ok).tolist():
        row_risk = risk[i]
        decision = replacer.replace(
            observations[i], int(proposed[i]), row_risk, mask[i],
            None if prefs is None else prefs[i], None if masks is None else masks[i],
            row_risk.tolist() if k <= FEW_ACTIONS else None)
        executed[i] = decision.action
        overridden[i] = decision.overridden
        no_safe[i] = decision.no_safe_action
    return BatchDecision(executed, proposed, risk, mask, overridden, no_safe, rows)
