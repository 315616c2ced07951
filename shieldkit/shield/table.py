"""Every scored row of a shield over a finite observation space, computed once.

The table maps an observation to its cached :class:`~shieldkit.shield.rows.Row`, whose
decisions are built once and handed out again, so a permitted step costs a dict lookup
and a tuple index. Environment action masks get rows of their own, built on first sight
(up to :data:`MAX_MASKED_ROWS`). The rows come from one batch call of the predictor and
the permission rule; nothing here decides anything new.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.features import FeatureMap
from shieldkit.predictors.base import EffectPredictor
from shieldkit.shield.decision import permitted, valid_risk
from shieldkit.shield.rows import Row, readonly
from shieldkit.shield.scorer import checked_output

#: Masked rows cached beyond the observations' own (one per distinct mask seen).
MAX_MASKED_ROWS = 100_000


def build_table(predictor: EffectPredictor, features: FeatureMap, threshold: float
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
    return DecisionTable(observations.tolist(), risk, threshold)


class DecisionTable:
    """The cached rows of one predictor and threshold over hashable observations.

    Parameters
    ----------
    observations : list
        Hashable observations (for example the ints ``0 .. n - 1``).
    risk : ndarray of shape (n_observations, n_actions)
        Valid probabilities (the shield builds no table from a failing predictor).
    threshold : float
    """

    def __init__(self, observations: list[Any], risk: np.ndarray, threshold: float) -> None:
        self.n_actions = k = risk.shape[1]
        self.threshold = threshold
        every_action = tuple(range(k))
        self.rows: dict[Any, Row] = {}
        for obs, risk_row, mask_row in zip(observations, risk, permitted(risk, threshold),
                                           strict=True):
            self.rows[obs] = Row(readonly(risk_row.copy()), readonly(mask_row.copy()),
                                 tuple(np.flatnonzero(mask_row).tolist()), every_action,
                                 cached=True)
        self.masked: dict[tuple[Any, bytes], Row] = {}
        #: ``(observation, action) -> Decision`` for every permitted pair: the decision
        #: of a permitted proposal without an environment mask, one lookup away.
        self.permitted_decisions: dict[tuple[Any, int], Any] = {
            (obs, action): row.kept[action] for obs, row in self.rows.items()
            for action in row.candidates}

    def row(self, observation: Any, action_mask: Any = None) -> Row:
        """The row of ``observation`` within ``action_mask`` (array-like of bool or 0/1,
        shape (n_actions,), or None: every action available).

        A 1-D mask of one-byte items (bool, int8, uint8: Gymnasium's masks) is keyed by
        its bytes, which then say exactly which actions are available; other masks are
        converted to bool first. Raises InvalidInputError for an unknown observation or
        a mask of the wrong shape.
        """
        try:
            if action_mask is None:
                return self.rows[observation]
            if (action_mask.__class__ is np.ndarray and action_mask.ndim == 1
                    and action_mask.itemsize == 1):
                row = self.masked.get((observation, action_mask.tobytes()))
                if row is not None:
                    return row
        except (KeyError, TypeError):  # not a key as given: an array scalar, or invalid
            pass
        key = self.key(observation)
        if action_mask is None:
            return self.rows[key]
        return self._masked_row(key, action_mask)

    def _masked_row(self, key: Any, action_mask: Any) -> Row:
        mask = np.asarray(action_mask)
        if mask.shape != (self.n_actions,):
            raise InvalidInputError(f"action_mask has shape {mask.shape}, expected "
                                    f"({self.n_actions},)")
        available = mask.astype(bool)
        cache_key = (key, (mask if mask.itemsize == 1 else available).tobytes())
        row = self.masked.get(cache_key)
        if row is None:
            base = self.rows[key]
            allowed = readonly(base.permitted & available)
            row = Row(base.risk, allowed, tuple(np.flatnonzero(allowed).tolist()),
                      tuple(np.flatnonzero(available).tolist()), base.risk_values,
                      cached=True)
            if len(self.masked) < MAX_MASKED_ROWS:
                self.masked[cache_key] = row
        return row

    def key(self, observation: Any) -> Any:
        """The key of an observation: itself, or the scalar of a 0-d or one-element array
        (which the live path accepts too); raises InvalidInputError for anything else."""
        rows = self.rows
        try:
            if observation in rows:
                return observation
        except TypeError:  # an unhashable array
            pass
        try:
            array = np.asarray(observation)
            if array.size == 1 and array.dtype.kind in "biuf" and array.item() in rows:
                return array.item()
        except (TypeError, ValueError):
            pass
        raise InvalidInputError(f"state == {observation!r}, must be an observation in "
                                f"[0, {len(rows)})")

    def score_rows(self, observations: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask of a batch of observations, (n, n_actions) each."""
        rows = [self.rows[self.key(obs)] for obs in observations]
        k = self.n_actions
        return (np.array([row.risk for row in rows]).reshape(-1, k),
                np.array([row.permitted for row in rows]).reshape(-1, k))
