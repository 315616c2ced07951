"""Checking the inputs of the :class:`~shieldkit.formal.mdp.FiniteMDP` builders.

Every helper raises :class:`~shieldkit.errors.InvalidInputError` naming the argument, its
value and what was expected; none casts silently (a float array is not a bool mask, an
int array is not a 0/1 mask: :func:`state_set`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError


def shown(value: Any) -> str:
    """A short repr of an argument's value, for messages."""
    text = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= 60 else text[:57] + "..."


def as_array(value: Any, name: str) -> np.ndarray:
    try:
        return np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise InvalidInputError(f"{name} == {shown(value)} is not an array: {exc}") from None


def mixes_bools(value: Any) -> bool:
    """Whether a (nested) list holds bools beside other numbers (numpy made ints of it)."""
    if isinstance(value, np.ndarray):
        return False
    items = np.asarray(value, dtype=object).ravel().tolist()
    kinds = {isinstance(x, bool | np.bool_) for x in items}
    return len(kinds) > 1


def state_set(value: Any, n_states: int, name: str) -> np.ndarray:
    """A set of states as a bool mask of shape (n_states,), from None (no state), a bool
    mask, or integer indices in [0, n_states) without repeats (see the module
    docstring); raises InvalidInputError for anything else."""
    n = n_states
    if value is None:
        return np.zeros(n, dtype=bool)
    array = as_array(value, name)
    expected = (f"expected a bool mask of shape ({n},) or integer state indices in "
                f"[0, {n})")
    if array.ndim == 1 and array.size == 0:  # [] (numpy makes floats of it): no state
        return np.zeros(n, dtype=bool)
    if array.ndim != 1:
        raise InvalidInputError(f"{name} has shape {array.shape}, {expected}")
    if array.dtype == np.bool_:
        if array.shape != (n,):
            raise InvalidInputError(f"{name} is a bool mask of shape {array.shape}, "
                                    f"expected ({n},) (one entry per state)")
        return array.copy()
    if array.dtype.kind not in "iu" or mixes_bools(value):
        raise InvalidInputError(f"{name} == {shown(value)} (dtype {array.dtype}), "
                                f"{expected}; a float or mixed array is neither")
    bad = array[(array < 0) | (array >= n)]
    if len(bad):
        raise InvalidInputError(f"{name} == {shown(value)} holds index {int(bad[0])}, "
                                f"expected state indices in [0, {n}) (an int array is "
                                f"read as indices; a mask must be bool)")
    unique, counts = np.unique(array, return_counts=True)
    if (counts > 1).any():
        raise InvalidInputError(
            f"{name} == {shown(value)} repeats index {int(unique[counts > 1][0])}: an "
            f"int array is read as state indices, not as a 0/1 mask; for a mask pass "
            f"bools (np.asarray(mask, dtype=bool))")
    mask = np.zeros(n, dtype=bool)
    mask[array] = True
    return mask


def bool_array(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``value`` as a bool array of exactly ``shape`` (dtype bool, or nested lists of
    Python bools); raises InvalidInputError for anything else (0/1 ints, floats)."""
    array = as_array(value, name)
    if array.shape != shape:
        raise InvalidInputError(f"{name} has shape {array.shape}, expected {shape}")
    if array.dtype != np.bool_:
        raise InvalidInputError(f"{name} has dtype {array.dtype}, expected bool (pass "
                                f"np.asarray({name}, dtype=bool) to read nonzero as True)")
    return array.copy()


def number_array(value: Any, name: str, kinds: str, what: str) -> np.ndarray:
    """A 1-D array of ``value`` whose dtype kind is one of ``kinds``, else raise."""
    array = as_array(value, name)
    if array.ndim == 1 and array.size == 0:
        return array.astype(np.int64 if "f" not in kinds else np.float64)
    if array.ndim != 1 or array.dtype.kind not in kinds or mixes_bools(value):
        raise InvalidInputError(f"{name} == {shown(value)} (shape {array.shape}, dtype "
                                f"{array.dtype}), expected a 1-D array of {what}")
    return array

