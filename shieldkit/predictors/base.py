"""The effect-predictor contract: P(unsafe | state, action), validated at the boundary.

A backend subclasses :class:`EffectPredictor` and implements two hooks on validated
arrays, ``_fit`` and ``_predict_proba`` (optionally ``_risk``, a faster single-state
path, and ``_get_arrays``/``_set_arrays`` to be saved). The public methods validate the
input, call the hook and check its output, so a backend that breaks the contract is
named in the error. What lives elsewhere: the known-unsafe memory
(:mod:`shieldkit.predictors.known_unsafe`) and the file format and component
descriptions (:mod:`shieldkit.persistence`); what a predictor file holds is here
(:meth:`EffectPredictor.to_header`, :meth:`EffectPredictor.from_header`).

**The output contract**, checked by :meth:`EffectPredictor.predict_proba`,
:meth:`EffectPredictor.risk` and the shield's own scoring alike
(:func:`output_problem`): a numpy array of exactly the expected shape, of a real-number
dtype (float, int or bool; converted to float64), every value in [0, 1] (so finite). A
Python list, a column of shape (n, 1) or a NaN breaks it: ``predict_proba`` raises
:class:`~shieldkit.errors.BackendContractError`, a shield counts a predictor failure and
permits nothing there (fail closed).

Parameters follow scikit-learn's protocol (``get_params(deep)``, ``set_params``), so
``sklearn.base.clone`` and parameter grids work without importing scikit-learn here.
"""

from __future__ import annotations

import inspect
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar, Self

import numpy as np

from shieldkit._validation import (
    check_actions,
    check_int,
    check_labels,
    check_state,
    check_states,
)
from shieldkit.errors import (
    BackendContractError,
    InvalidInputError,
    NotFittedError,
    PersistenceError,
)
from shieldkit.persistence import (
    params_config,
    params_from_config,
    read_archive,
    rebuild,
    write_archive,
)
from shieldkit.predictors.known_unsafe import KnownUnsafePairs

#: The archive members of the known-unsafe pairs (``KnownUnsafePairs.to_arrays``).
_KNOWN_STATES, _KNOWN_MASKS = "known_unsafe_states", "known_unsafe_masks"


def output_problem(proba: object, shape: tuple[int, ...]) -> str | None:
    """What breaks the output contract in ``proba`` before its values are read: None if
    it is a numpy array of exactly ``shape`` with a real-number dtype (bool, int, float),
    else a description. The values (in [0, 1]) are checked by the caller."""
    if not isinstance(proba, np.ndarray):
        return (f"returned a {type(proba).__name__}, expected a numpy array of shape "
                f"{shape}")
    if proba.shape != shape:
        return f"returned probabilities of shape {proba.shape}, expected {shape}"
    if proba.dtype.kind not in "biuf":
        return f"returned probabilities of dtype {proba.dtype}, expected float64"
    return None


class EffectPredictor(ABC):
    """Predicts the probability that taking ``action`` in ``state`` is unsafe.

    A backend implements the hooks ``_fit`` and ``_predict_proba`` (not ``fit`` and
    ``predict_proba``: those validate the input and the output and call the hooks).

    States are feature vectors: arrays of shape (n_samples, n_features), float64; actions
    are integers in ``[0, n_actions)``. Follows scikit-learn's conventions: ``__init__``
    stores its parameters, ``fit`` learns attributes ending in ``_`` and returns ``self``,
    and predicting before ``fit`` raises :class:`~shieldkit.errors.NotFittedError`.

    Learned backends keep the pairs labelled unsafe in their training data as a hard
    constraint (a ``remember_unsafe=True`` parameter, see
    :mod:`shieldkit.predictors.known_unsafe`).

    Attributes
    ----------
    n_features_in_ : int
        Number of state features seen at fit.
    n_actions_ : int
        Number of actions.
    known_unsafe_ : KnownUnsafePairs or None
        The remembered unsafe pairs (None when ``remember_unsafe`` is False or absent).
    """

    #: Whether ``fit`` learns the predictor's state. A model that is exact without data
    #: (an oracle) sets it to False and provides ``n_features_in_``/``n_actions_`` itself.
    learns_from_data: ClassVar[bool] = True
    #: Size of a finite observation space ``0 .. n - 1`` the predictor's states index,
    #: or None. A shield without a feature map then precomputes every decision.
    n_observations: ClassVar[int | None] = None
    # Learned by fit; models that need no data answer them with read-only properties.
    n_features_in_: int
    n_actions_: int
    known_unsafe_: KnownUnsafePairs | None = None

    def __new__(cls, *args: Any, **kwargs: Any) -> Self:
        # ABC's own refusal names the missing hooks; this one also says that the public
        # fit/predict_proba are not the ones to write (a common first attempt).
        missing = sorted(getattr(cls, "__abstractmethods__", ()))
        if missing:
            public = [name.lstrip("_") for name in missing
                      if any(name.lstrip("_") in vars(base) for base in cls.__mro__
                             if base is not EffectPredictor and base is not object)]
            hint = (f"; {cls.__name__} defines {' and '.join(public)}, which the base "
                    f"class provides: rename {'them' if len(public) > 1 else 'it'} "
                    f"{' and '.join('_' + name for name in public)}" if public else "")
            raise TypeError(
                f"Can't instantiate abstract class {cls.__name__}: implement "
                f"{' and '.join(missing)} (hooks on validated arrays; the public fit and "
                f"predict_proba validate input and output and call them){hint}")
        return super().__new__(cls)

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
        k = self.n_actions_
        states = np.ascontiguousarray(np.broadcast_to(state, (k, state.shape[0])))
        return self._predict_proba(states, np.arange(k))

    def _get_arrays(self) -> dict[str, np.ndarray]:
        """Learned arrays to save (names without leading underscores)."""
        raise _unsupported(self, "saving")

    def _set_arrays(self, arrays: dict[str, np.ndarray], extra: dict[str, Any]) -> None:
        """Restore learned state from :meth:`_get_arrays` output and :meth:`_get_extra`."""
        raise _unsupported(self, "loading")

    def _get_extra(self) -> dict[str, Any]:
        """JSON-able learned state beside the arrays."""
        return {}

    # ----------------------------------------------------------------- public API
    def fit(self, states: Any, actions: Any, unsafe: Any) -> Self:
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
        # A refit starts from nothing: no learned attribute of the previous fit survives
        # a failure half-way through.
        for name in [k for k in vars(self) if k.endswith("_") and not k.startswith("__")]:
            delattr(self, name)
        self.n_features_in_ = states.shape[1]
        self.n_actions_ = n_actions if n_actions is not None else int(actions.max()) + 1
        try:
            self._fit(states, actions, unsafe)
        except BaseException:
            vars(self).pop("n_features_in_", None)
            raise
        if getattr(self, "remember_unsafe", False):
            self.known_unsafe_ = KnownUnsafePairs(states[unsafe], actions[unsafe],
                                                  self.n_actions_)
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
        the backend computes, with the known-unsafe pairs applied; the caller checks it.
        """
        risk = self._risk(state)
        known = self.known_unsafe_
        if known is not None:
            mask = known.mask(state)
            # An answer that breaks the contract is left as it is, for the check to fail.
            if mask is not None and output_problem(risk, mask.shape) is None:
                risk = np.where(mask, 1.0, risk)
        return risk

    def predict_proba_unchecked(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """:meth:`predict_proba` without validation (validated arrays in, raw output out,
        with the known-unsafe pairs applied)."""
        proba = self._predict_proba(states, actions)
        known = self.known_unsafe_
        if (known is not None and len(known)
                and output_problem(proba, (len(states),)) is None):  # else left to fail
            proba = np.where(known.contains(states, actions), 1.0, proba)
        return proba

    @property
    def is_fitted(self) -> bool:
        """Whether :meth:`fit` has been called (always True for models that need no data)."""
        return "n_features_in_" in vars(self) or not self.learns_from_data

    def __sklearn_is_fitted__(self) -> bool:
        return self.is_fitted

    def _check_fitted(self) -> None:
        if not self.is_fitted:
            raise NotFittedError(
                f"This {type(self).__name__} instance is not fitted yet. Call 'fit' with "
                f"appropriate arguments before using this estimator."
            )

    def _check_output(self, proba: object, shape: tuple[int, ...]) -> np.ndarray:
        name = type(self).__name__
        problem = output_problem(proba, shape)
        if problem is not None:
            raise BackendContractError(f"backend {name} {problem}")
        assert isinstance(proba, np.ndarray)  # for mypy: output_problem checked it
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
    def _get_param_names(cls) -> list[str]:
        """The constructor's parameter names (scikit-learn's rule: explicit keywords)."""
        signature = inspect.signature(cls.__init__)
        return sorted(p.name for p in signature.parameters.values()
                      if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD))

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor parameters (scikit-learn's ``get_params``).

        With ``deep=True``, parameters of nested objects that have ``get_params``
        themselves (a scikit-learn estimator) are included as ``name__param``.
        """
        params: dict[str, Any] = {}
        for name in self._get_param_names():
            value = getattr(self, name)
            if deep and hasattr(value, "get_params") and not isinstance(value, type):
                params.update((f"{name}__{k}", v) for k, v in value.get_params().items())
            params[name] = value
        return params

    def set_params(self, **params: Any) -> Self:
        """Set constructor parameters (``name`` or nested ``name__param``); returns self.

        Learned attributes are kept until the next :meth:`fit`, as in scikit-learn.
        """
        valid = self._get_param_names()
        nested: dict[str, dict[str, Any]] = {}
        for key, value in params.items():
            name, _, sub = key.partition("__")
            if name not in valid:
                raise InvalidInputError(f"{key!r} is not a parameter of "
                                        f"{type(self).__name__}; valid: {valid}")
            if sub:
                nested.setdefault(name, {})[sub] = value
            else:
                setattr(self, name, value)
        for name, sub_params in nested.items():
            getattr(self, name).set_params(**sub_params)
        return self

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params(deep=False).items())
        return f"{type(self).__name__}({params})"

    # ----------------------------------------------------------------- persistence
    def to_header(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The JSON header and arrays that :meth:`save` writes.

        The header names the backend class and its constructor parameters (components
        such as a discretiser or a model by their own ``to_config``,
        :func:`~shieldkit.persistence.params_config`), the sizes and the backend's JSON
        extra; the arrays are the backend's learned state (``_get_arrays``) and the
        known-unsafe pairs.
        """
        self._check_fitted()
        cls = type(self)
        arrays = dict(self._get_arrays()) if self.learns_from_data else {}
        if self.known_unsafe_ is not None:
            arrays.update(self.known_unsafe_.to_arrays())
        header = {"backend": f"{cls.__module__}:{cls.__qualname__}",
                  "params": params_config(self),
                  "n_features_in": self.n_features_in_, "n_actions": self.n_actions_,
                  "extra": self._get_extra()}
        return header, arrays

    @classmethod
    def from_header(cls, header: dict[str, Any], arrays: dict[str, np.ndarray]
                    ) -> EffectPredictor:
        """Rebuild a predictor from :meth:`to_header` output (used by :func:`load_predictor`):
        the backend from its parameters, then its arrays, every shape checked.

        Raises
        ------
        PersistenceError
            The backend cannot be rebuilt, or the header and arrays do not fit it.
        """
        try:
            return _from_header(header, arrays)
        except PersistenceError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            backend = header.get("backend") if isinstance(header, dict) else None
            raise PersistenceError(
                f"cannot restore predictor {backend!r}: {type(exc).__name__}: {exc}") from None

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> Self:
        return cls(**params_from_config(config))

    def save(self, path: str | os.PathLike) -> Path:
        """Save the fitted predictor to ``path`` (``.npz`` data + JSON header, no pickle).

        The file is written atomically. Returns the path.
        """
        header, arrays = self.to_header()
        return write_archive(path, {"kind": "predictor", **header}, arrays)


def _unsupported(predictor: EffectPredictor, what: str) -> PersistenceError:
    """The error of a backend without ``_get_arrays``/``_set_arrays``."""
    return PersistenceError(f"{type(predictor).__name__} does not support {what}: implement "
                            f"_get_arrays() and _set_arrays() to save it as data")


def _from_header(header: dict[str, Any], arrays: dict[str, np.ndarray]) -> EffectPredictor:
    # An abstract base is fine: it is only checked with issubclass, never instantiated.
    predictor = rebuild({"class": header["backend"], "config": header["params"]},
                        base=EffectPredictor, what="backend")  # type: ignore[type-abstract]
    n_features, n_actions = int(header["n_features_in"]), int(header["n_actions"])
    arrays = dict(arrays)
    known_states = arrays.pop(_KNOWN_STATES, None)
    known_masks = arrays.pop(_KNOWN_MASKS, None)
    if not predictor.learns_from_data:
        # A model-based predictor knows its sizes; the header must agree with it.
        if (predictor.n_features_in_, predictor.n_actions_) != (n_features, n_actions):
            raise ValueError(f"the header says {n_features} features and {n_actions} "
                             f"actions, the rebuilt model has {predictor.n_features_in_} "
                             f"and {predictor.n_actions_}")
        return predictor
    predictor.n_features_in_, predictor.n_actions_ = n_features, n_actions
    if (known_states is None) != (known_masks is None):
        raise ValueError(f"{_KNOWN_STATES} and {_KNOWN_MASKS} must be saved together")
    if known_states is not None and known_masks is not None:  # both or neither, see above
        if (known_states.ndim != 2 or known_masks.ndim != 2
                or known_states.shape[0] != known_masks.shape[0]
                or known_states.shape[1] != n_features or known_masks.shape[1] != n_actions):
            raise ValueError(
                f"known-unsafe arrays have shapes {known_states.shape} and "
                f"{known_masks.shape}, expected (k, {n_features}) and (k, {n_actions})")
        predictor.known_unsafe_ = KnownUnsafePairs.from_arrays(known_states, known_masks)
    predictor._set_arrays(arrays, header.get("extra", {}))
    return predictor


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
