"""Scoring observations with a predictor, fail-closed: the shield's live path.

A :class:`Scorer` turns an observation into the predictor's state (through the feature
map), asks the predictor for the risk of every action, and applies the permission rule
(:mod:`shieldkit.shield.decision`); :meth:`Scorer.row` gives the :class:`~shieldkit.shield.rows.Row`
a decision reads. A predictor that raises, or breaks the output contract that
:meth:`~shieldkit.predictors.EffectPredictor.predict_proba` checks (not a numpy array of
the expected shape and a real dtype, :func:`~shieldkit.predictors.base.output_problem`;
or NaN, or outside [0, 1]), permits nothing there and is counted in
``stats.predictor_failures``. The common answer (a float64 array of the right shape) is
recognised by two attribute tests, so the check costs the fast path nothing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit._validation import check_states
from shieldkit.errors import BackendContractError, InvalidInputError
from shieldkit.features import FeatureMap
from shieldkit.predictors.base import EffectPredictor, output_problem
from shieldkit.shield.decision import ShieldStats, permitted, valid_risk
from shieldkit.shield.rows import Row, readonly

#: Up to this many actions a state's risks are checked as Python floats (measured: a few
#: numpy calls on a 4-vector cost ~3 µs, the same in Python ~0.5 µs).
FEW_ACTIONS = 16

_NAN = float("nan")


def checked_output(proba: Any, shape: tuple[int, ...]) -> np.ndarray:
    """A predictor's raw answer as float64 of ``shape`` if it keeps the structural
    contract (:func:`~shieldkit.predictors.base.output_problem`), else raise
    :class:`~shieldkit.errors.BackendContractError` (the caller counts a failure). The
    values are checked by the caller."""
    if proba.__class__ is np.ndarray and proba.dtype == np.float64 and proba.shape == shape:
        return proba
    problem = output_problem(proba, shape)
    if problem is not None:
        raise BackendContractError(problem)
    return np.asarray(proba, dtype=np.float64)


def check_mask(action_mask: Any, n_actions: int) -> np.ndarray:
    """An environment's action mask as bool of shape (n_actions,), or raise."""
    if action_mask.__class__ is np.ndarray and action_mask.shape == (n_actions,):
        return action_mask if action_mask.dtype == np.bool_ else action_mask.astype(bool)
    mask = np.asarray(action_mask, dtype=bool)
    if mask.shape != (n_actions,):
        raise InvalidInputError(f"action_mask has shape {mask.shape}, expected "
                                f"({n_actions},)")
    return mask


class Scorer:
    """Risk and permitted actions of observations, for one predictor and threshold.

    Parameters
    ----------
    predictor : EffectPredictor
        Fitted.
    threshold : float in [0, 1]
    features : FeatureMap or None
    stats : ShieldStats
        Where predictor failures are counted (the shield's).
    """

    def __init__(self, predictor: EffectPredictor, threshold: float,
                 features: FeatureMap | None, stats: ShieldStats) -> None:
        self.predictor = predictor
        self.threshold = threshold
        self.features = features
        self.stats = stats
        self.n_actions = predictor.n_actions_
        self.n_features = predictor.n_features_in_
        self._state_shape = (self.n_features,)
        self.all_permitted = readonly(np.ones(self.n_actions, dtype=bool))
        self.every_action = tuple(range(self.n_actions))
        self._masks: dict[tuple[bool, ...], np.ndarray] = {}
        self._candidates: dict[bytes, tuple[int, ...]] = {}

    def encode(self, observation: Any) -> np.ndarray:
        """The predictor's state of one observation, float64 of shape (n_features,)."""
        features = self.features
        if features is not None:
            return features(observation)
        if (observation.__class__ is np.ndarray and observation.dtype == np.float64
                and observation.shape == self._state_shape):
            return observation
        state = np.asarray(observation, dtype=np.float64)
        if state.shape != self._state_shape:
            state = state.reshape(-1)
            if state.shape != self._state_shape:
                raise InvalidInputError(f"state has shape {np.shape(observation)}, expected "
                                        f"({self.n_features},)")
        return state

    def mask_of(self, flags: list[bool]) -> np.ndarray:
        """A read-only bool array of ``flags``, shared between equal masks."""
        key = tuple(flags)
        mask = self._masks.get(key)
        if mask is None:
            mask = self._masks[key] = readonly(np.array(flags, dtype=bool))
        return mask

    def candidates_of(self, mask: np.ndarray) -> tuple[int, ...]:
        """The indices where ``mask`` (bool, (n_actions,)) is True, ascending; computed
        once per distinct mask."""
        key = mask.tobytes()
        candidates = self._candidates.get(key)
        if candidates is None:
            candidates = self._candidates[key] = tuple(np.flatnonzero(mask).tolist())
        return candidates

    def row(self, state: np.ndarray, available: np.ndarray | None = None) -> Row:
        """The live row of one encoded state (shape (n_features,)): :meth:`score` within
        the environment's ``available`` actions (bool, (n_actions,), or None: all)."""
        risk, mask, values = self.score(state)
        return self.row_of(risk, mask, available, values)

    def row_of(self, risk: np.ndarray, mask: np.ndarray, available: np.ndarray | None,
               values: list[float] | None = None) -> Row:
        """A live row of risks already scored (``mask``: what the rule permits)."""
        if available is None:
            return Row(risk, mask, self.candidates_of(mask), self.every_action, values)
        mask = readonly(mask & available)
        return Row(risk, mask, self.candidates_of(mask), self.candidates_of(available),
                   values)

    def score(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[float] | None]:
        """Risk (n_actions,), permitted mask (read-only, (n_actions,)) and, for at most
        :data:`FEW_ACTIONS` actions, the risks as Python floats, of one encoded state."""
        k = self.n_actions
        try:
            risk = self.predictor.risk_unchecked(state)
            if (risk.__class__ is not np.ndarray or risk.dtype != np.float64
                    or risk.shape != (k,)):
                risk = checked_output(risk, (k,))  # raises if a list, (k, 1), ...
        except Exception:  # fail closed on any predictor failure
            self.stats.record_failures()
            return np.full(k, np.nan), self.mask_of([False] * k), [_NAN] * k
        threshold = self.threshold
        if k > FEW_ACTIONS:
            valid = valid_risk(risk)
            if not valid.all():
                self.stats.record_failures()
                risk = np.where(valid, risk, np.nan)
            return risk, readonly(permitted(risk, threshold)), None
        values = risk.tolist()
        total = sum(values)  # NaN if any value is NaN (min and max may skip a NaN)
        low, high = min(values), max(values)
        if total == total and low >= 0.0 and high <= threshold:
            return risk, self.all_permitted, values
        if not (total == total and low >= 0.0 and high <= 1.0):
            self.stats.record_failures()
            values = [v if 0.0 <= v <= 1.0 else _NAN for v in values]
            risk = np.array(values)
        return risk, self.mask_of([0.0 <= v <= threshold for v in values]), values

    def score_batch(self, states: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask of many encoded states with one predictor call.

        Parameters
        ----------
        states : array-like of shape (n, n_features)

        Returns
        -------
        risk : ndarray of shape (n, n_actions)
            NaN where the predictor failed or answered outside [0, 1] (each such row is
            counted once in ``stats.predictor_failures``).
        permitted : ndarray of bool, shape (n, n_actions)
        """
        states = check_states(states, n_features=self.n_features)
        n, k = len(states), self.n_actions
        try:
            risk = self.predictor.predict_proba_unchecked(
                np.repeat(states, k, axis=0), np.tile(np.arange(k), n))
            risk = checked_output(risk, (n * k,)).reshape(n, k)
        except Exception:  # fail closed on any predictor failure
            self.stats.record_failures(n)
            return np.full((n, k), np.nan), np.zeros((n, k), dtype=bool)
        valid = valid_risk(risk)
        if not valid.all():
            self.stats.record_failures(int((~valid).any(axis=1).sum()))
            risk = np.where(valid, risk, np.nan)
        return risk, permitted(risk, self.threshold)

    def encode_batch(self, observations: Any) -> np.ndarray:
        """The states of a batch of observations, (n, n_features)."""
        if self.features is not None:
            return self.features.transform(observations)
        return np.asarray(observations, dtype=np.float64).reshape(-1, self.n_features)
