"""Saving predictors as data: a JSON header (backend, parameters, shapes) plus arrays.

The header names the backend class and its constructor parameters (components such as a
discretiser or a model are described by their own ``to_config``); the arrays are the
backend's learned state (``_get_arrays``) and the known-unsafe pairs. Loading rebuilds
the backend from its parameters and restores the arrays, checking every shape.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldkit import _config
from shieldkit.errors import PersistenceError
from shieldkit.persistence import read_archive, write_archive
from shieldkit.predictors.known_unsafe import KnownUnsafePairs

if TYPE_CHECKING:
    from shieldkit.predictors.base import EffectPredictor

_KNOWN_STATES, _KNOWN_MASKS = "known_unsafe_states", "known_unsafe_masks"


def unsupported(predictor: Any, what: str) -> PersistenceError:
    """The error of a backend without ``_get_arrays``/``_set_arrays``."""
    return PersistenceError(f"{type(predictor).__name__} does not support {what}: implement "
                            f"_get_arrays() and _set_arrays() to save it as data")


def params_config(predictor: Any) -> dict[str, Any]:
    """Constructor parameters as JSON data; components (discretisers, models) via their
    ``to_config``."""
    config = {}
    for name, value in predictor.get_params(deep=False).items():
        if value is None or isinstance(value, bool | int | float | str | list | dict):
            config[name] = value
        else:
            config[name] = {"__component__": _config.describe(value, what=name)}
    return config


def params_from_config(config: dict[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`params_config`."""
    params = {}
    for name, value in config.items():
        if isinstance(value, dict) and "__component__" in value:
            value = _config.rebuild(value["__component__"], base=object, what=name)
        params[name] = value
    return params


def to_header(predictor: Any) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header and arrays of a fitted predictor."""
    cls = type(predictor)
    arrays = dict(predictor._get_arrays()) if predictor.learns_from_data else {}
    if predictor.known_unsafe_ is not None:
        arrays.update(predictor.known_unsafe_.to_arrays())
    header = {"backend": f"{cls.__module__}:{cls.__qualname__}",
              "params": params_config(predictor),
              "n_features_in": predictor.n_features_in_, "n_actions": predictor.n_actions_,
              "extra": predictor._get_extra()}
    return header, arrays


def from_header(header: dict[str, Any], arrays: dict[str, np.ndarray], *,
                base: type[EffectPredictor]) -> Any:
    """Rebuild a predictor (an instance of ``base``) from :func:`to_header` output."""
    try:
        return _from_header(header, arrays, base)
    except PersistenceError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        backend = header.get("backend") if isinstance(header, dict) else None
        raise PersistenceError(
            f"cannot restore predictor {backend!r}: {type(exc).__name__}: {exc}") from None


def _from_header(header: dict[str, Any], arrays: dict[str, np.ndarray],
                 base: type[EffectPredictor]) -> Any:
    predictor = _config.rebuild({"class": header["backend"], "config": header["params"]},
                                base=base, what="backend")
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


def write(path: str | os.PathLike, header: dict[str, Any], arrays: dict[str, np.ndarray]
          ) -> Path:
    """Write a predictor file atomically."""
    return write_archive(path, {"kind": "predictor", **header}, arrays)


def read(path: str | os.PathLike) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a predictor file, checked against its header."""
    return read_archive(path, kind="predictor")
