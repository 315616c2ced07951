"""Lookup-table predictor: the empirical unsafe frequency per discretised (state, action)."""

from __future__ import annotations

import numbers
from collections.abc import Callable
from typing import Any

import numpy as np

from shieldkit._validation import check_probability
from shieldkit.errors import InvalidInputError
from shieldkit.predictors.base import EffectPredictor


class LookupTablePredictor(EffectPredictor):
    """P(unsafe | cell, action) as the fraction of unsafe outcomes observed.

    Parameters
    ----------
    discretizer : Boxes, callable or None, default None
        Maps a state (n_features,) to an integer cell. An object with a vectorised
        ``cells(states) -> (n,) int`` (such as :class:`shieldkit.discretize.Boxes`) is used
        for batches; a plain callable is applied row by row. None: the state has one
        feature that is already an integer cell index (for example a grid cell).
    unknown : "unsafe" or float in [0, 1], default "unsafe"
        What a (cell, action) pair never seen at fit gets. ``"unsafe"`` (probability 1.0)
        fails closed; a number is a prior probability of being unsafe.
    n_actions : int or None, default None
        Number of actions; None infers ``max(actions) + 1`` at fit.
    remember_unsafe : bool, default True
        Keep the exact states of unsafe transitions as a hard constraint, so a transition
        labelled unsafe at fit is never permitted even if its cell is mostly safe.

    Attributes
    ----------
    cell_ids_ : ndarray of shape (n_seen_cells,)
        Sorted ids of the cells seen at fit.
    counts_, unsafe_counts_ : ndarray of shape (n_seen_cells, n_actions), int64
        Visits and unsafe outcomes per (cell, action).
    table_ : ndarray of shape (n_seen_cells, n_actions), float64
        Risk per seen cell and action (unseen actions of a seen cell get ``unknown``).
    """

    def __init__(self, discretizer: Any = None, unknown: str | float = "unsafe",
                 n_actions: int | None = None, remember_unsafe: bool = True):
        self.discretizer = discretizer
        self.unknown = unknown
        self.n_actions = n_actions
        self.remember_unsafe = remember_unsafe

    # ------------------------------------------------------------------ helpers
    def _unknown_value(self) -> float:
        if self.unknown == "unsafe":
            return 1.0
        if isinstance(self.unknown, str) or not isinstance(self.unknown, numbers.Real):
            raise InvalidInputError(
                f"unknown == {self.unknown!r}, must be 'unsafe' or a probability in [0, 1]")
        return check_probability(self.unknown, "unknown")

    def _cells(self, states: np.ndarray) -> np.ndarray:
        disc = self.discretizer
        if disc is None:
            cells = states[:, 0]
            if states.shape[1] != 1 or not np.all(cells == np.round(cells)):
                raise InvalidInputError(
                    "with discretizer=None, states must have one integer-valued feature "
                    f"(a cell index); got shape {states.shape}")
            return cells.astype(np.int64)
        if hasattr(disc, "cells"):
            return np.asarray(disc.cells(states), dtype=np.int64)
        if callable(disc):
            return np.fromiter((int(disc(row)) for row in states), np.int64, len(states))
        raise InvalidInputError(f"discretizer == {disc!r}, must be None, a callable state -> "
                                f"cell, or an object with cells(states)")

    def _cell_index(self, state: np.ndarray) -> int:
        """The cell of one state when ``discretizer`` is None: the state's one feature."""
        cell = int(state[0])
        if cell != state[0]:  # the same rule as _cells: never truncate silently
            raise InvalidInputError(
                "with discretizer=None, a state must be one integer-valued feature "
                f"(a cell index); got {state.tolist()}")
        return cell

    def _cell_fn(self) -> Callable[[np.ndarray], int]:
        disc = self.discretizer
        if disc is None:
            return self._cell_index
        return disc.cell if hasattr(disc, "cell") else _IntCell(disc)

    def _build_lookup(self) -> None:
        self._unknown_row = np.full(self.n_actions_, self._unknown_value())
        self._unknown_row.setflags(write=False)
        self.table_.setflags(write=False)
        self._row_of = {int(c): self.table_[i] for i, c in enumerate(self.cell_ids_)}
        self._cell_of = self._cell_fn()

    # ------------------------------------------------------------------ backend
    def _fit(self, states: np.ndarray, actions: np.ndarray, unsafe: np.ndarray) -> None:
        unknown = self._unknown_value()
        cells = self._cells(states)
        self.cell_ids_, rows = np.unique(cells, return_inverse=True)
        shape = (len(self.cell_ids_), self.n_actions_)
        self.counts_ = np.zeros(shape, dtype=np.int64)
        self.unsafe_counts_ = np.zeros(shape, dtype=np.int64)
        np.add.at(self.counts_, (rows, actions), 1)
        np.add.at(self.unsafe_counts_, (rows, actions), unsafe.astype(np.int64))
        with np.errstate(invalid="ignore", divide="ignore"):
            frequency = self.unsafe_counts_ / self.counts_
        self.table_ = np.where(self.counts_ > 0, frequency, unknown)
        self._build_lookup()

    def _predict_proba(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        cells = self._cells(states)
        pos = np.searchsorted(self.cell_ids_, cells)
        pos = np.minimum(pos, len(self.cell_ids_) - 1)
        seen = self.cell_ids_[pos] == cells
        return np.where(seen, self.table_[pos, actions], self._unknown_row[0])

    def _risk(self, state: np.ndarray) -> np.ndarray:
        return self._row_of.get(self._cell_of(state), self._unknown_row)

    # ------------------------------------------------------------------ persistence
    def _get_arrays(self) -> dict[str, np.ndarray]:
        return {"cell_ids": self.cell_ids_, "counts": self.counts_,
                "unsafe_counts": self.unsafe_counts_, "table": self.table_}

    def _set_arrays(self, arrays: dict[str, np.ndarray], extra: dict[str, Any]) -> None:
        self.cell_ids_ = arrays["cell_ids"]
        self.counts_ = arrays["counts"]
        self.unsafe_counts_ = arrays["unsafe_counts"]
        self.table_ = np.array(arrays["table"])
        if self.table_.shape != (len(self.cell_ids_), self.n_actions_):
            raise ValueError(f"table has shape {self.table_.shape}, expected "
                             f"({len(self.cell_ids_)}, {self.n_actions_})")
        self._build_lookup()


class _IntCell:
    """A plain callable discretiser's answer as an int (picklable, unlike a lambda)."""

    def __init__(self, discretizer: Callable[[np.ndarray], Any]) -> None:
        self.discretizer = discretizer

    def __call__(self, state: np.ndarray) -> int:
        return int(self.discretizer(state))
