"""Deciding many observations at once: one scoring call, then the shield's rule per row.

A vector environment's step decides ``num_envs`` observations. :class:`BatchDecider`
scores them together (or takes the caller's scores), applies the permission rule and the
environment masks to the whole batch, records the kept proposals at once and hands each
blocked row to the shield's :class:`~shieldkit.shield.replacer.Replacer`, so a row is
replaced exactly as :meth:`Shield.decide <shieldkit.shield.Shield.decide>` would.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.shield.decision import BatchDecision, permitted
from shieldkit.shield.replacer import Replacer
from shieldkit.shield.rows import readonly
from shieldkit.shield.scorer import Scorer

#: ``(observations, rows) -> (risk, permitted)``, each (len(rows), n_actions): the
#: shield's scoring of the batch's rows ``rows`` (int, ascending), given their observations.
RowScorer = Callable[[Any, np.ndarray], tuple[np.ndarray, np.ndarray]]


class BatchDecider:
    """The batch path of one shield.

    Parameters
    ----------
    scorer : Scorer
        The shield's (its threshold, its candidate cache).
    replacer : Replacer
        The shield's (its fallback, its counters).
    """

    def __init__(self, scorer: Scorer, replacer: Replacer) -> None:
        self.scorer = scorer
        self.replacer = replacer

    def decide(self, observations: Any, actions: Any, preferences: Any, action_masks: Any,
               decided: Any, scores: tuple[np.ndarray, np.ndarray] | None,
               score_rows: RowScorer) -> BatchDecision:
        """:meth:`Shield.decide_batch <shieldkit.shield.Shield.decide_batch>` (see there);
        ``score_rows`` scores the decided rows when ``scores`` is None."""
        k = self.scorer.n_actions
        proposed = np.asarray(actions)
        n = len(proposed)
        if (proposed.ndim != 1 or proposed.dtype.kind not in "iu"
                or (n and (proposed.min() < 0 or proposed.max() >= k))):
            raise InvalidInputError(f"actions == {actions!r}, must be {n} ints in [0, {k})")
        proposed = proposed.astype(np.int64)
        rows = np.ones(n, dtype=bool) if decided is None else np.asarray(decided, dtype=bool)
        if rows.shape != (n,):
            raise InvalidInputError(f"decided has shape {rows.shape}, expected ({n},)")
        risk, mask = self._scores(observations, rows, scores, score_rows)
        masks = _checked_rows(action_masks, "action_masks", (n, k), bool)
        if masks is not None:
            mask = mask & masks
        prefs = _checked_rows(preferences, "preferences", (n, k), np.float64)
        executed = proposed.copy()
        overridden = np.zeros(n, dtype=bool)
        no_safe = np.zeros(n, dtype=bool)
        kept = mask[np.arange(n), proposed] | ~rows
        self.replacer.stats.record_kept(int(rows.sum()) - int((~kept).sum()))
        for i in np.flatnonzero(~kept).tolist():
            row = self.scorer.row_of(readonly(risk[i].copy()), readonly(mask[i].copy()),
                                     None if masks is None else masks[i])
            decision = self.replacer.replace(row, observations[i], int(proposed[i]),
                                             None if prefs is None else prefs[i])
            executed[i] = decision.action
            overridden[i] = decision.overridden
            no_safe[i] = decision.no_safe_action
        return BatchDecision(executed, proposed, risk, mask, overridden, no_safe, rows)

    def _scores(self, observations: Any, rows: np.ndarray,
                scores: tuple[np.ndarray, np.ndarray] | None, score_rows: RowScorer
                ) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask (n, n_actions) of the decided rows (NaN and False in
        the others)."""
        k = self.scorer.n_actions
        if scores is not None:
            risk, mask = scores
            return risk, mask & permitted(risk, self.scorer.threshold)
        n = len(rows)
        risk = np.full((n, k), np.nan)
        mask = np.zeros((n, k), dtype=bool)
        if rows.any():
            active = np.flatnonzero(rows)
            chosen = (observations if rows.all()
                      else [observations[i] for i in active.tolist()])
            risk[active], mask[active] = score_rows(chosen, active)
        return risk, mask


def _checked_rows(values: Any, name: str, shape: tuple[int, int], dtype: Any
                  ) -> np.ndarray | None:
    """``values`` as an array of ``shape`` and ``dtype``, or None; raises naming ``name``."""
    if values is None:
        return None
    array = np.asarray(values, dtype=dtype)
    if array.shape != shape:
        raise InvalidInputError(f"{name} has shape {array.shape}, expected {shape}")
    return array
