"""Input checks shared by the public API.

Messages follow scikit-learn's ``check_scalar``/``check_array``: they name the argument,
give the value and say what was expected.
"""

from __future__ import annotations

import numbers

import numpy as np

from shieldkit.errors import InvalidInputError


def check_probability(value: object, name: str) -> float:
    """Return ``value`` as a float in [0, 1], or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidInputError(f"{name} == {value!r}, must be a real number in [0, 1]")
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise InvalidInputError(f"{name} == {value!r}, must be in [0, 1]")
    return value


def check_int(value: object, name: str, *, min_value: int | None = None,
              max_value: int | None = None) -> int:
    """Return ``value`` as an int within the bounds, or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidInputError(f"{name} == {value!r}, must be an int")
    value = int(value)
    if min_value is not None and value < min_value:
        raise InvalidInputError(f"{name} == {value}, must be >= {min_value}")
    if max_value is not None and value > max_value:
        raise InvalidInputError(f"{name} == {value}, must be <= {max_value}")
    return value


def check_positive_float(value: object, name: str) -> float:
    """Return ``value`` as a finite float > 0, or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidInputError(f"{name} == {value!r}, must be a real number > 0")
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise InvalidInputError(f"{name} == {value!r}, must be a finite number > 0")
    return value


def check_choice(value: object, name: str, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices``, or raise naming ``name``."""
    if value not in choices:
        raise InvalidInputError(f"{name} == {value!r}, must be one of {choices}")
    return value


def check_states(states: object, *, n_features: int | None = None,
                 name: str = "states") -> np.ndarray:
    """Return ``states`` as a C-contiguous float64 array of shape (n_samples, n_features).

    Raises
    ------
    InvalidInputError
        If the array is not 2-D, is empty, holds non-finite values, or has a number of
        features other than ``n_features`` (the number seen at fit).
    """
    try:
        array = np.asarray(states, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            f"{name} must be array-like of numbers with shape (n_samples, n_features); "
            f"could not convert {type(states).__name__}: {exc}"
        ) from None
    if array.ndim != 2:
        raise InvalidInputError(
            f"Expected 2D array for {name} of shape (n_samples, n_features), got "
            f"{array.ndim}D array of shape {array.shape} instead. Reshape a single "
            f"feature with {name}.reshape(-1, 1) or a single state with "
            f"{name}.reshape(1, -1)."
        )
    if array.shape[0] == 0:
        raise InvalidInputError(f"{name} has 0 samples (shape {array.shape}), need at least 1")
    if n_features is not None and array.shape[1] != n_features:
        raise InvalidInputError(
            f"{name} has {array.shape[1]} features per state, but the predictor was fitted "
            f"with {n_features} features"
        )
    if not np.isfinite(array).all():
        bad = np.argwhere(~np.isfinite(array))[0]
        raise InvalidInputError(
            f"{name} must hold finite values; {name}[{bad[0]}, {bad[1]}] == "
            f"{array[bad[0], bad[1]].item()!r}"
        )
    return np.ascontiguousarray(array)


def check_state(state: object, *, n_features: int, name: str = "state") -> np.ndarray:
    """Return one state as a float64 array of shape (n_features,), or raise."""
    try:
        array = np.asarray(state, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            f"{name} must be array-like of {n_features} numbers; could not convert "
            f"{type(state).__name__}: {exc}"
        ) from None
    if array.ndim == 0:
        array = array.reshape(1)
    if array.shape != (n_features,):
        raise InvalidInputError(
            f"{name} has shape {array.shape}, expected ({n_features},) (one state with the "
            f"number of features seen at fit)"
        )
    if not np.isfinite(array).all():
        raise InvalidInputError(f"{name} must hold finite values, got {array.tolist()}")
    return array


def check_actions(actions: object, *, n_samples: int, n_actions: int | None,
                  name: str = "actions") -> np.ndarray:
    """Return ``actions`` as an int64 array of shape (n_samples,) in [0, n_actions)."""
    array = np.asarray(actions)
    if array.ndim != 1 or array.shape[0] != n_samples:
        raise InvalidInputError(
            f"{name} has shape {array.shape}, expected ({n_samples},) (one action per state)"
        )
    if array.dtype.kind == "f":
        integral = np.isfinite(array) & (array == np.round(array))
        if not integral.all():
            bad = int(np.flatnonzero(~integral)[0])
            raise InvalidInputError(f"{name} must hold integers, got {name}[{bad}] == "
                                    f"{array[bad].item()!r} (dtype {array.dtype})")
    elif array.dtype.kind not in "iu":
        raise InvalidInputError(f"{name} must hold integers, got dtype {array.dtype}")
    array = array.astype(np.int64, copy=False)
    if array.min() < 0 or (n_actions is not None and array.max() >= n_actions):
        upper = "n_actions" if n_actions is None else n_actions
        bad = int(array[(array < 0) | (array >= (n_actions or np.iinfo(np.int64).max))][0])
        raise InvalidInputError(f"{name} contains {bad}, must be in [0, {upper})")
    return array


def check_labels(unsafe: object, *, n_samples: int, name: str = "unsafe") -> np.ndarray:
    """Return ``unsafe`` labels as a bool array of shape (n_samples,); accepts 0/1 or bool."""
    array = np.asarray(unsafe)
    if array.ndim != 1 or array.shape[0] != n_samples:
        raise InvalidInputError(
            f"{name} has shape {array.shape}, expected ({n_samples},) (one label per state)"
        )
    if array.dtype != np.bool_:
        if array.dtype.kind not in "iuf" or not np.isin(array, (0, 1)).all():
            raise InvalidInputError(f"{name} must hold booleans or 0/1, got values "
                                    f"{np.unique(array)[:5].tolist()}")
        array = array.astype(bool)
    return array


def check_cell_indices(observations: object, n_cells: int) -> np.ndarray:
    """Discrete observations as cell indices: int64 array of shape (n,), each in
    ``[0, n_cells)`` (integral floats and bools accepted, as Gymnasium may give them)."""
    cells = np.asarray(observations).reshape(-1)
    if cells.dtype.kind not in "iu" and (cells.dtype.kind not in "bf"
                                         or not np.all(cells == np.round(cells))):
        raise InvalidInputError(f"observations must be integer cell indices, got "
                                f"{cells[:5].tolist()!r}")
    cells = cells.astype(np.int64)
    if len(cells) and (cells.min() < 0 or cells.max() >= n_cells):
        raise InvalidInputError(f"observations must be in [0, {n_cells}), got values in "
                                f"[{cells.min()}, {cells.max()}]")
    return cells
