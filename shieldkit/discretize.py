"""BOXES discretisation: per-variable ranges and bin counts (Michie and Chambers, 1968).

A continuous state of ``d`` variables is mapped to one integer cell: each variable is
binned into ``bins[i]`` equal intervals of ``[low[i], high[i]]`` and the per-variable
bin indices are combined in row-major (C) order, the first variable varying slowest.
Values outside a range fall into the edge bins; wrapped variables (angles) are first
brought into ``[low, high)`` periodically.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shieldkit._seeding import check_random_state
from shieldkit._validation import check_int
from shieldkit.errors import InvalidInputError

__all__ = ["Boxes"]


def _as_vector(name: str, value: Any, dtype: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} == {value!r}, must be an array of numbers") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise InvalidInputError(f"{name} has shape {arr.shape}, must be (d,) with d >= 1")
    return arr


class Boxes:
    """A BOXES discretiser.

    Parameters
    ----------
    low, high : array-like of shape (d,)
        Finite per-variable ranges, ``low < high`` (units of the state variables).
    bins : array-like of shape (d,)
        Ints >= 1: equal-width bins per variable.
    wrap : array-like of shape (d,) of bool, or None
        Variables that are periodic with period ``high - low`` (e.g. an angle in
        [-pi, pi)); None for none.

    Examples
    --------
    >>> boxes = Boxes([0.0, -1.0], [1.0, 1.0], [2, 4])
    >>> boxes.n_cells
    8
    >>> boxes.cell([0.75, -0.9])
    4
    """

    def __init__(self, low: Any, high: Any, bins: Any, wrap: Any = None) -> None:
        low_arr = _as_vector("low", low, np.float64)
        high_arr = _as_vector("high", high, np.float64)
        bins_raw = _as_vector("bins", bins, object)
        d = low_arr.size
        if high_arr.shape != (d,):
            raise InvalidInputError(
                f"high has shape {high_arr.shape}, must match low's shape {low_arr.shape}"
            )
        if bins_raw.shape != (d,):
            raise InvalidInputError(
                f"bins has shape {bins_raw.shape}, must match low's shape {low_arr.shape}"
            )
        for i, b in enumerate(bins_raw):
            if isinstance(b, bool | np.bool_) or not isinstance(b, int | np.integer) or b < 1:
                raise InvalidInputError(f"bins[{i}] == {b!r}, must be an int >= 1")
        if not (np.all(np.isfinite(low_arr)) and np.all(np.isfinite(high_arr))):
            raise InvalidInputError(
                f"low == {low_arr.tolist()!r}, high == {high_arr.tolist()!r}, must be finite"
            )
        bad = np.flatnonzero(~(low_arr < high_arr))
        if bad.size:
            i = int(bad[0])
            raise InvalidInputError(
                f"low[{i}] == {float(low_arr[i])!r} and high[{i}] == {float(high_arr[i])!r}, "
                "must have low < high"
            )
        if wrap is None:
            wrap_arr = np.zeros(d, dtype=bool)
        else:
            wrap_raw = _as_vector("wrap", wrap, object)
            if wrap_raw.shape != (d,):
                raise InvalidInputError(
                    f"wrap has shape {wrap_raw.shape}, must match low's shape {low_arr.shape}"
                )
            for i, w in enumerate(wrap_raw):
                if not isinstance(w, bool | np.bool_):
                    raise InvalidInputError(f"wrap[{i}] == {w!r}, must be a bool")
            wrap_arr = wrap_raw.astype(bool)
        self._low = low_arr
        self._high = high_arr
        self._bins = np.array([int(b) for b in bins_raw], dtype=np.int64)
        self._wrap = wrap_arr
        for arr in (self._low, self._high, self._bins, self._wrap):
            arr.setflags(write=False)
        strides = np.ones(d, dtype=np.int64)
        for i in range(d - 2, -1, -1):
            strides[i] = strides[i + 1] * self._bins[i + 1]
        self._strides = strides
        self._width = self._high - self._low
        self._scale = self._bins / self._width
        # Plain-Python copies for `cell`: per-element numpy access costs ~100 ns each.
        # Variables with one bin add nothing to the index: `cell` skips them (only their
        # NaN check remains).
        self._py = [
            (
                i,
                float(self._low[i]),
                float(self._high[i]),
                float(self._width[i]),
                float(self._scale[i]),
                int(self._bins[i]) - 1,
                int(strides[i]),
                bool(self._wrap[i]),
            )
            for i in range(d)
            if self._bins[i] > 1
        ]
        self._d = d
        self._n_cells = int(np.prod(self._bins))

    @classmethod
    def paper_cartpole(cls) -> Boxes:
        """The paper's Table I for the state (x, x_dot, theta, theta_dot), angles in rad.

        x in [-4.8, 4.8] m, 1 bin; x_dot in [-4, 4] m/s, 1 bin; theta in [-pi, pi) rad,
        90 bins (4 degrees each), wrapped; theta_dot in [-4, 4] rad/s, 8 bins: 720 cells.
        """
        return cls(
            low=[-4.8, -4.0, -math.pi, -4.0],
            high=[4.8, 4.0, math.pi, 4.0],
            bins=[1, 1, 90, 8],
            wrap=[False, False, True, False],
        )

    @property
    def n_vars(self) -> int:
        """Number of state variables d."""
        return int(self._low.size)

    @property
    def n_cells(self) -> int:
        """Number of cells, the product of ``bins``."""
        return self._n_cells

    @property
    def low(self) -> np.ndarray:
        """Lower ends of the ranges, shape (d,) (read-only)."""
        return self._low

    @property
    def high(self) -> np.ndarray:
        """Upper ends of the ranges, shape (d,) (read-only)."""
        return self._high

    @property
    def bins(self) -> np.ndarray:
        """Bins per variable, shape (d,), int64 (read-only)."""
        return self._bins

    @property
    def wrap(self) -> np.ndarray:
        """Which variables wrap, shape (d,), bool (read-only)."""
        return self._wrap

    @property
    def edges(self) -> list[np.ndarray]:
        """Bin edges per variable: d arrays of shapes (bins[i] + 1,)."""
        return [
            np.linspace(lo, hi, int(b) + 1)
            for lo, hi, b in zip(self._low, self._high, self._bins, strict=True)
        ]

    def cell(self, state: Any) -> int:
        """Return the cell index of one state.

        Parameters
        ----------
        state : sequence of d floats
            One state (any indexable of length d, e.g. an ndarray of shape (d,)).

        Returns
        -------
        int
            In ``[0, n_cells)``.
        """
        if type(state) is np.ndarray:
            state = state.tolist()  # Python floats: scalar numpy arithmetic is slower
        if len(state) != self._d:
            raise InvalidInputError(
                f"state has length {len(state)}, must be {self._d} (one per variable)"
            )
        for value in state:
            if value != value:
                raise InvalidInputError(f"state == {list(state)!r}, must not contain NaN")
        index = 0
        for i, low, high, width, scale, last, stride, wrap in self._py:
            v = float(state[i])
            if wrap and not low <= v < high:
                if math.isinf(v):
                    raise InvalidInputError(
                        f"state == {list(state)!r}, a wrapped variable must be finite"
                    )
                v = low + (v - low) % width
            if v >= high:
                k = last
            elif v > low:
                k = int((v - low) * scale)
            else:
                k = 0
            index += (k if k < last else last) * stride
        return index

    def cells(self, states: Any) -> np.ndarray:
        """Return the cell indices of a batch of states.

        Parameters
        ----------
        states : array-like of shape (n, d)

        Returns
        -------
        ndarray of shape (n,), int64
        """
        arr = np.asarray(states, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != self.n_vars:
            raise InvalidInputError(f"states has shape {arr.shape}, must be (n, {self.n_vars})")
        if np.isnan(arr).any():
            raise InvalidInputError("states contains NaN, must not")
        if self._wrap.any():
            w = self._wrap
            if not np.isfinite(arr[:, w]).all():
                raise InvalidInputError("states has an infinite wrapped variable, must be finite")
            arr = arr.copy()
            sub = arr[:, w]
            low, high, width = self._low[w], self._high[w], self._width[w]
            outside = (sub < low) | (sub >= high)
            sub = np.where(outside, low + np.mod(sub - low, width), sub)
            arr[:, w] = sub
        scaled = (arr - self._low) * self._scale
        k = np.floor(np.clip(scaled, 0.0, None))
        k = np.minimum(k, self._bins - 1).astype(np.int64)
        return k @ self._strides

    def cell_boxes(self, bounds: tuple[Any, Any] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """The box of every cell, in cell order.

        Parameters
        ----------
        bounds : (low, high) or None
            Narrower per-variable ranges (array-likes of shape (d,)) to clip the cells to:
            the edge bins of a clipped variable hold every value beyond its range, so
            they have no finite box of their own. None: the discretiser's ranges.

        Returns
        -------
        low, high : ndarray of shape (n_cells, d)
            Cell ``c`` holds the states with ``low[c] <= s <= high[c]`` (its upper face
            belongs to the next cell, except at the range's end).
        """
        d = self.n_vars
        lo_clip, hi_clip = ((np.full(d, -np.inf), np.full(d, np.inf)) if bounds is None
                            else (_as_vector("bounds[0]", bounds[0], np.float64),
                                  _as_vector("bounds[1]", bounds[1], np.float64)))
        if lo_clip.shape != (d,) or hi_clip.shape != (d,):
            raise InvalidInputError(f"bounds have shapes {lo_clip.shape} and {hi_clip.shape}, "
                                    f"expected ({d},) each")
        edges = self.edges
        grid = np.indices(tuple(int(b) for b in self._bins)).reshape(d, -1).T  # (n_cells, d)
        low = np.stack([np.maximum(edges[i][grid[:, i]], lo_clip[i]) for i in range(d)],
                       axis=1)
        high = np.stack([np.minimum(edges[i][grid[:, i] + 1], hi_clip[i]) for i in range(d)],
                        axis=1)
        if np.any(high < low):
            raise InvalidInputError(f"bounds == {bounds!r} exclude some cells entirely")
        return low, high

    def sample(self, n_per_cell: int, *, seed: Any = 0,
               bounds: tuple[Any, Any] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``n_per_cell`` uniform samples inside every cell (clipped to ``bounds``).

        Parameters
        ----------
        n_per_cell : int
        seed : int, Generator or None
        bounds : (low, high) or None
            As for :meth:`cell_boxes`.

        Returns
        -------
        states : ndarray of shape (n_cells * n_per_cell, d)
        cells : ndarray of shape (n_cells * n_per_cell,), int64
            The cell of each sample (by :meth:`cells`).
        """
        n_per_cell = check_int(n_per_cell, "n_per_cell", min_value=1)
        rng = check_random_state(seed)
        low, high = self.cell_boxes(bounds)
        low = np.repeat(low, n_per_cell, axis=0)
        high = np.repeat(high, n_per_cell, axis=0)
        states = low + (high - low) * rng.random(low.shape)
        return states, self.cells(states)

    def to_config(self) -> dict[str, list]:
        """Return a JSON-able dict: ``{"low", "high", "bins", "wrap"}`` as lists."""
        return {
            "low": self._low.tolist(),
            "high": self._high.tolist(),
            "bins": self._bins.tolist(),
            "wrap": self._wrap.tolist(),
        }

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> Boxes:
        """Build from :meth:`to_config`'s dict (``wrap`` optional)."""
        if not isinstance(config, dict):
            raise InvalidInputError(f"config == {config!r}, must be a dict")
        missing = [k for k in ("low", "high", "bins") if k not in config]
        if missing:
            raise InvalidInputError(f"config lacks {missing!r}, must have low, high, bins")
        return cls(config["low"], config["high"], config["bins"], config.get("wrap"))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Boxes):
            return NotImplemented
        return (
            np.array_equal(self._low, other._low)
            and np.array_equal(self._high, other._high)
            and np.array_equal(self._bins, other._bins)
            and np.array_equal(self._wrap, other._wrap)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable-looking arrays; equality by value

    def __repr__(self) -> str:
        c = self.to_config()
        return (
            f"Boxes(low={c['low']!r}, high={c['high']!r}, bins={c['bins']!r}, wrap={c['wrap']!r})"
        )
