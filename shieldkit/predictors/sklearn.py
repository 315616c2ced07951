"""Any scikit-learn classifier with ``predict_proba`` as an effect predictor."""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError, PersistenceError
from shieldkit.predictors.base import EffectPredictor


class SklearnPredictor(EffectPredictor):
    """Wraps a scikit-learn classifier; its input is the state followed by the one-hot action.

    Parameters
    ----------
    estimator : classifier
        Any object with ``fit(X, y)`` and ``predict_proba(X)``; it is cloned at fit.
    n_actions : int or None, default None
    remember_unsafe : bool, default True
        Keep the pairs labelled unsafe at fit as a hard constraint (risk 1.0).

    Notes
    -----
    A fitted scikit-learn estimator cannot be saved as plain data in general, so
    :meth:`save` raises :class:`~shieldkit.errors.PersistenceError`; refit after loading
    or use one of the saveable backends.
    """

    def __init__(self, estimator: Any, n_actions: int | None = None,
                 remember_unsafe: bool = True):
        self.estimator = estimator
        self.n_actions = n_actions
        self.remember_unsafe = remember_unsafe

    def _inputs(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return np.hstack([states, np.eye(self.n_actions_)[actions]])

    def _fit(self, states: np.ndarray, actions: np.ndarray, unsafe: np.ndarray) -> None:
        if not hasattr(self.estimator, "predict_proba"):
            raise InvalidInputError(f"estimator == {self.estimator!r} has no predict_proba")
        if unsafe.all() or not unsafe.any():
            # One class only: most classifiers refuse to fit; the answer is that class.
            self.constant_: float | None = float(unsafe[0])
            self.estimator_ = None
            return
        from sklearn.base import clone  # imported here: scikit-learn costs ~0.9 s to load

        self.constant_ = None
        self.estimator_ = clone(self.estimator).fit(self._inputs(states, actions), unsafe)
        self.unsafe_column_ = int(np.flatnonzero(self.estimator_.classes_ == 1)[0])

    def _predict_proba(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        if self.estimator_ is None:
            return np.full(len(states), self.constant_)
        proba = self.estimator_.predict_proba(self._inputs(states, actions))
        return np.asarray(proba, dtype=np.float64)[:, self.unsafe_column_]

    def save(self, path: Any) -> Any:
        raise PersistenceError(
            "SklearnPredictor cannot be saved without pickle; shieldkit saves data only. "
            "Refit it, or use MLPPredictor/LookupTablePredictor/OraclePredictor.")
