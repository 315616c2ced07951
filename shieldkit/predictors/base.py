"""The abstract effect predictor: P(unsafe | state, action).

Subclasses implement ``_fit`` and ``_predict_proba`` (and may override ``_risk`` with a
faster single-state path). The public methods validate the input, call the backend, and
check its output, so a backend that breaks the contract is named in the error.
"""

from __future__ import annotations

import inspect
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np

from shieldkit import _config
from shieldkit._validation import (
    check_actions,
    check_int,
    check_labels,
    check_state,
    check_states,
)
from shieldkit.errors import BackendContractError, NotFittedError, PersistenceError
from shieldkit.persistence import read_archive, write_archive
from shieldkit.predictors.known_unsafe import KnownUnsafePairs


class EffectPredictor(ABC):
    """Predicts the probability that taking ``action`` in ``state`` is unsafe.

    States are feature vectors: arrays of shape (n_samples, n_features), float64; actions
    are integers in ``[0, n_actions)``. Follows scikit-learn's conventions: ``__init__``
    stores its parameters, ``fit`` learns attributes ending in ``_`` and returns ``self``,
    and predicting before ``fit`` raises :class:`~shieldkit.errors.NotFittedError`.

    Learned backends keep the pairs labelled unsafe in their training data as a hard
    constraint (``remember_unsafe=True``, see :mod:`shieldkit.predictors.known_unsafe`).

    Attributes
    ----------
    n_features_in_ : int
        Number of state features seen at fit.
    n_actions_ : int
        Number of actions.
    known_unsafe_ : KnownUnsafePairs or None
        The remembered unsafe pairs (None when ``remember_unsafe`` is False).
    """

    # ----------------------------------------------------------------- backend hooks
    @abstractmethod
    def _fit(self, states: np.ndarray, actions: np.ndarray, unsafe: np.ndarray) -> None:
        """Learn from validated data: states (n, d) float64, actions (n,) int64, unsafe (n,)
        bool."""

    @abstractmethod
    def _predict_proba(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Return P(unsafe) of shape (n,) for validated input."""

    def _risk(self, state: np.ndarray) -> np.ndarray:
        """Return P(unsafe) of every action of one validated state, shape (n_actions,)."""
        states = np.broadcast_to(state, (self.n_actions_, state.shape[0]))
        return self._predict_proba(np.ascontiguousarray(states), self._all_actions)

    def _get_arrays(self) -> dict[str, np.ndarray]:
        """Learned arrays to save (names without leading underscores)."""
        raise PersistenceError(f"{type(self).__name__} does not support saving")

    def _set_arrays(self, arrays: dict[str, np.ndarray], extra: dict[str, Any]) -> None:
        """Restore learned state from :meth:`_get_arrays` output and :meth:`_get_extra`."""
        raise PersistenceError(f"{type(self).__name__} does not support loading")

    def _get_extra(self) -> dict[str, Any]:
        """JSON-able learned state beside the arrays."""
        return {}

    # ----------------------------------------------------------------- public API
    def fit(self, states: Any, actions: Any, unsafe: Any) -> EffectPredictor:
        """Learn P(unsafe | state, action) from labelled transitions.

        Parameters
        ----------
        states : array-like of shape (n_samples, n_features)
        actions : array-like of int of shape (n_samples,)
        unsafe : array-like of bool or 0/1 of shape (n_samples,)
            Whether the transition led into an unsafe state.

        Returns
        -------
        self
        """
        states = check_states(states)
        n_actions = getattr(self, "n_actions", None)
        if n_actions is not None:
            n_actions = check_int(n_actions, "n_actions", min_value=1)
        actions = check_actions(actions, n_samples=len(states), n_actions=n_actions)
        unsafe = check_labels(unsafe, n_samples=len(states))
        self.n_features_in_ = states.shape[1]
        self.n_actions_ = n_actions if n_actions is not None else int(actions.max()) + 1
        self._all_actions = np.arange(self.n_actions_)
        try:
            self._fit(states, actions, unsafe)
        except BaseException:
            # A failed fit must not leave a predictor that claims to be fitted.
            vars(self).pop("n_features_in_", None)
            raise
        self.known_unsafe_ = (KnownUnsafePairs(states[unsafe], actions[unsafe], self.n_actions_)
                              if getattr(self, "remember_unsafe", False) else None)
        return self

    def predict_proba(self, states: Any, actions: Any) -> np.ndarray:
        """P(unsafe) for each (state, action) row.

        Parameters
        ----------
        states : array-like of shape (n_samples, n_features)
        actions : array-like of int of shape (n_samples,)

        Returns
        -------
        ndarray of shape (n_samples,), float64 in [0, 1]
        """
        self._check_fitted()
        states = check_states(states, n_features=self.n_features_in_)
        actions = check_actions(actions, n_samples=len(states), n_actions=self.n_actions_)
        proba = self.predict_proba_unchecked(states, actions)
        return self._check_output(proba, (len(states),))

    def risk(self, state: Any) -> np.ndarray:
        """P(unsafe) of every action in one state: the shield's per-step query.

        Parameters
        ----------
        state : array-like of shape (n_features,)

        Returns
        -------
        ndarray of shape (n_actions,), float64 in [0, 1]
        """
        self._check_fitted()
        state = check_state(state, n_features=self.n_features_in_)
        return self._check_output(self.risk_unchecked(state), (self.n_actions_,))

    def risk_unchecked(self, state: np.ndarray) -> np.ndarray:
        """:meth:`risk` without validation, for the shield's hot path.

        ``state`` must be a float64 array of shape (n_features,). The output is whatever
        the backend computes (with known-unsafe pairs applied); the caller checks it.
        """
        risk = self._risk(state)
        known = self.known_unsafe_
        if known is not None:
            mask = known.mask(state)
            if mask is not None:
                risk = np.where(mask, 1.0, risk)
        return risk

    def predict_proba_unchecked(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """:meth:`predict_proba` without validation (validated arrays in, raw output out)."""
        proba = self._predict_proba(states, actions)
        known = self.known_unsafe_
        if known is not None and len(known):
            proba = np.where(known.contains(states, actions), 1.0, proba)
        return proba

    @property
    def is_fitted(self) -> bool:
        """Whether :meth:`fit` has been called (always True for models that need no data)."""
        return hasattr(self, "n_features_in_")

    def _check_fitted(self) -> None:
        if not self.is_fitted:
            raise NotFittedError(
                f"This {type(self).__name__} instance is not fitted yet. Call 'fit' with "
                f"appropriate arguments before using this estimator."
            )

    def _check_output(self, proba: object, shape: tuple[int, ...]) -> np.ndarray:
        name = type(self).__name__
        if not isinstance(proba, np.ndarray) or proba.shape != shape:
            got = proba.shape if isinstance(proba, np.ndarray) else type(proba).__name__
            raise BackendContractError(
                f"backend {name} returned probabilities of shape {got}, expected {shape}")
        proba = proba.astype(np.float64, copy=False)
        ok = (proba >= 0.0) & (proba <= 1.0)  # False for NaN too
        if not ok.all():
            bad = int(np.flatnonzero(~ok)[0])
            raise BackendContractError(
                f"backend {name} returned probability {proba[bad].item()!r} at index {bad}, "
                f"expected a value in [0, 1]")
        return proba

    # ----------------------------------------------------------------- parameters
    @classmethod
    def _param_names(cls) -> list[str]:
        signature = inspect.signature(cls.__init__)
        return [p.name for p in signature.parameters.values()
                if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]

    def get_params(self) -> dict[str, Any]:
        """The constructor parameters, as scikit-learn's ``get_params(deep=False)``."""
        return {name: getattr(self, name) for name in self._param_names()}

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({params})"

    # ----------------------------------------------------------------- persistence
    def _params_config(self) -> dict[str, Any]:
        """Parameters as JSON data; components (discretisers, models) via their config."""
        config = {}
        for name, value in self.get_params().items():
            if value is None or isinstance(value, (bool, int, float, str, list, dict)):
                config[name] = value
            else:
                config[name] = {"__component__": _config.describe(value, what=name)}
        return config

    @staticmethod
    def _params_from_config(config: dict[str, Any]) -> dict[str, Any]:
        params = {}
        for name, value in config.items():
            if isinstance(value, dict) and "__component__" in value:
                value = _config.rebuild(value["__component__"], base=object, what=name)
            params[name] = value
        return params

    def to_header(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The JSON header and arrays that :meth:`save` writes."""
        self._check_fitted()
        cls = type(self)
        arrays = dict(self._get_arrays())
        if self.known_unsafe_ is not None:
            arrays.update(self.known_unsafe_.to_arrays())
        header = {"backend": f"{cls.__module__}:{cls.__qualname__}",
                  "params": self._params_config(),
                  "n_features_in": self.n_features_in_, "n_actions": self.n_actions_,
                  "extra": self._get_extra()}
        return header, arrays

    @classmethod
    def from_header(cls, header: dict[str, Any], arrays: dict[str, np.ndarray]
                    ) -> EffectPredictor:
        """Rebuild a predictor from :meth:`to_header` output (used by :func:`load_predictor`)."""
        try:
            return cls._from_header(header, arrays)
        except PersistenceError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            backend = header.get("backend") if isinstance(header, dict) else None
            raise PersistenceError(
                f"cannot restore predictor {backend!r}: {type(exc).__name__}: {exc}"
            ) from None

    @classmethod
    def _from_header(cls, header: dict[str, Any], arrays: dict[str, np.ndarray]
                     ) -> EffectPredictor:
        backend = _config.rebuild({"class": header["backend"], "config": header["params"]},
                                  base=EffectPredictor, what="backend")
        backend.n_features_in_ = int(header["n_features_in"])
        backend.n_actions_ = int(header["n_actions"])
        backend._all_actions = np.arange(backend.n_actions_)
        arrays = dict(arrays)
        known_states = arrays.pop("known_unsafe_states", None)
        known_masks = arrays.pop("known_unsafe_masks", None)
        if (known_states is None) != (known_masks is None):
            raise ValueError("known_unsafe_states and known_unsafe_masks must be saved together")
        if known_states is not None and (
                known_states.ndim != 2 or known_masks.ndim != 2
                or known_states.shape[0] != known_masks.shape[0]
                or known_states.shape[1] != backend.n_features_in_
                or known_masks.shape[1] != backend.n_actions_):
            raise ValueError(
                f"known-unsafe arrays have shapes {known_states.shape} and {known_masks.shape}, "
                f"expected (k, {backend.n_features_in_}) and (k, {backend.n_actions_})")
        backend.known_unsafe_ = (None if known_states is None
                                 else KnownUnsafePairs.from_arrays(known_states, known_masks))
        backend._set_arrays(arrays, header.get("extra", {}))
        return backend

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> EffectPredictor:
        return cls(**cls._params_from_config(config))

    def save(self, path: str | os.PathLike) -> Path:
        """Save the fitted predictor to ``path`` (``.npz`` data + JSON header, no pickle).

        The file is written atomically. Returns the path.
        """
        header, arrays = self.to_header()
        return write_archive(path, {"kind": "predictor", **header}, arrays)


def load_predictor(path: str | os.PathLike) -> EffectPredictor:
    """Load a predictor saved with :meth:`EffectPredictor.save`.

    Raises
    ------
    PersistenceError
        For a missing, truncated or corrupted file, another format version, or arrays whose
        shapes do not match the header.
    """
    header, arrays = read_archive(path, kind="predictor")
    return EffectPredictor.from_header(header, arrays)
