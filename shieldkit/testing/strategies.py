"""Hypothesis strategies for safety suites: states of a space, actions, labelled
transitions (from a dataset or a safety model)."""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import numpy as np
from hypothesis import strategies as st
from hypothesis.strategies import SearchStrategy

from shieldkit.errors import InvalidInputError
from shieldkit.verification.oracle import as_oracle

__all__ = ["LabelledTransition", "actions", "states", "transitions", "unsafe_pairs"]


class LabelledTransition(NamedTuple):
    """One labelled transition: taking ``action`` in ``state`` was (or is) ``unsafe``."""

    state: Any
    action: int
    unsafe: bool


def _bounded_floats(low: float, high: float, width: Literal[32, 64]) -> SearchStrategy[float]:
    return st.floats(min_value=low, max_value=high, allow_nan=False, allow_infinity=False,
                     width=width)


def states(space_or_bounds: Any, *, unbounded: float = 10.0) -> SearchStrategy[Any]:
    """Observations of a space, or states within bounds.

    Parameters
    ----------
    space_or_bounds : gymnasium.spaces.Discrete, gymnasium.spaces.Box or (low, high)
        - ``Discrete(n, start)``: ints ``start .. start + n - 1`` (shrinking towards
          ``start``);
        - ``Box``: float arrays of the box's shape and dtype, each entry within its bounds;
        - ``(low, high)``: two array-likes of the same shape: float64 arrays, each entry in
          ``[low[i], high[i]]``.
    unbounded : float, default 10.0
        Infinite bounds of a ``Box`` (for example a cart-pole velocity) are replaced by
        ``+-unbounded``: pass your own ``(low, high)`` for a better range.

    Returns
    -------
    SearchStrategy
        Of ints (``Discrete``) or ndarrays.

    Examples
    --------
    >>> from gymnasium import spaces
    >>> from hypothesis import given
    >>> @given(states(spaces.Discrete(48)))
    ... def test_cells(cell):
    ...     assert 0 <= cell < 48
    >>> test_cells()
    >>> @given(states(([-2.4, -3.0], [2.4, 3.0])))
    ... def test_box(state):
    ...     assert state.shape == (2,) and abs(state[0]) <= 2.4
    >>> test_box()
    """
    try:
        from gymnasium import spaces
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        spaces = None  # type: ignore[assignment]  # the optional-import idiom
    if spaces is not None and isinstance(space_or_bounds, spaces.Discrete):
        start, n = int(space_or_bounds.start), int(space_or_bounds.n)
        return st.integers(start, start + n - 1)
    if spaces is not None and isinstance(space_or_bounds, spaces.Box):
        dtype = np.dtype(space_or_bounds.dtype)
        if dtype.kind != "f":
            raise InvalidInputError(f"Box of dtype {dtype} is not supported, expected a "
                                    f"float Box (pass (low, high) bounds for integers)")
        low = np.where(np.isinf(space_or_bounds.low), -unbounded, space_or_bounds.low)
        high = np.where(np.isinf(space_or_bounds.high), unbounded, space_or_bounds.high)
        return _box(low, high, dtype)
    if isinstance(space_or_bounds, (tuple, list)) and len(space_or_bounds) == 2:
        low = np.asarray(space_or_bounds[0], dtype=np.float64)
        high = np.asarray(space_or_bounds[1], dtype=np.float64)
        if low.shape != high.shape:
            raise InvalidInputError(f"low has shape {low.shape}, high {high.shape}; expected "
                                    f"the same shape")
        return _box(low, high, np.dtype(np.float64))
    raise InvalidInputError(
        f"space_or_bounds == {space_or_bounds!r}, expected a gymnasium Discrete or Box space "
        f"or a (low, high) pair of array-likes")


def _box(low: np.ndarray, high: np.ndarray, dtype: np.dtype) -> SearchStrategy[np.ndarray]:
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise InvalidInputError("bounds must be finite")
    if np.any(low > high):
        i = int(np.flatnonzero((low > high).reshape(-1))[0])
        raise InvalidInputError(f"low[{i}] == {low.reshape(-1)[i]!r} > high[{i}] == "
                                f"{high.reshape(-1)[i]!r}, expected low <= high")
    width: Literal[32, 64] = 32 if dtype == np.float32 else 64
    if width == 32:  # the bounds themselves must be float32-representable
        low32, high32 = low.astype(np.float32), high.astype(np.float32)
        low = np.where(low32 < low, np.nextafter(low32, np.float32(np.inf)), low32)
        high = np.where(high32 > high, np.nextafter(high32, np.float32(-np.inf)), high32)
    shape = low.shape
    # One strategy per entry, not hypothesis.extra.numpy.arrays: its one ``elements``
    # strategy cannot give each entry its own bounds (a cart-pole's x and theta_dot).
    elements = [_bounded_floats(float(lo), float(hi), width)
                for lo, hi in zip(low.reshape(-1), high.reshape(-1), strict=True)]
    return st.tuples(*elements).map(lambda values: np.array(values, dtype=dtype).reshape(shape))


def actions(n_actions: Any) -> SearchStrategy[int]:
    """Action indices ``0, ..., n_actions - 1`` (an int, or a ``Discrete`` action space).

    Examples
    --------
    >>> from hypothesis import given
    >>> @given(actions(4))
    ... def test_action(a):
    ...     assert a in range(4)
    >>> test_action()
    """
    n = getattr(n_actions, "n", n_actions)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InvalidInputError(f"n_actions == {n_actions!r}, must be an int >= 1 or a "
                                f"Discrete space")
    start = int(getattr(n_actions, "start", 0))
    return st.integers(start, start + int(n) - 1)


def transitions(source: Any, *, states_from: SearchStrategy[Any] | None = None,
                unsafe: bool | None = None) -> SearchStrategy[LabelledTransition]:
    """Labelled transitions, from a finite dataset or from a safety model.

    Parameters
    ----------
    source : (states, actions, unsafe) arrays, sequence of transitions, or a model
        - a dataset: a tuple of three array-likes of the same length (for example what
          you fit a predictor on), or a sequence of ``(state, action, unsafe)`` triples;
          examples are drawn from its rows (shrinking towards the first row);
        - a model with ``n_actions`` and ``unsafe_actions(state)`` (a
          :class:`~shieldkit.predictors.SafetyModel`, for example your environment's
          exact model): a state is drawn from ``states_from``, an action uniformly, and
          the label is the model's.
    states_from : SearchStrategy or None
        Required with a model.
    unsafe : bool or None, default None
        Keep only the transitions with this label (dataset: filtered up front, so no
        example is wasted; model: by rejection, so keep unsafe states common).

    Examples
    --------
    >>> import numpy as np
    >>> from hypothesis import given
    >>> data = (np.array([[0.0], [1.0]]), np.array([1, 0]), np.array([True, False]))
    >>> @given(transitions(data, unsafe=True))
    ... def test_unsafe_rows(t):
    ...     assert t.unsafe and t.action == 1
    >>> test_unsafe_rows()
    """
    n_actions = getattr(source, "n_actions", None)
    if callable(getattr(source, "unsafe_actions", None)) and n_actions is not None:
        if states_from is None:
            raise InvalidInputError("transitions(model) needs states_from=, a strategy of "
                                    "the model's states")
        label = as_oracle(source)

        @st.composite
        def from_model(draw: Any) -> LabelledTransition:
            state = draw(states_from)
            action = draw(st.integers(0, int(n_actions) - 1))
            return LabelledTransition(state, action, bool(label(state)[action]))

        strategy = from_model()
        return strategy if unsafe is None else strategy.filter(lambda t: t.unsafe == unsafe)
    rows = _dataset_rows(source)
    if unsafe is not None:
        rows = [row for row in rows if row.unsafe == unsafe]
    if not rows:
        raise InvalidInputError(f"the dataset has no transition with unsafe == {unsafe}")
    return st.sampled_from(rows)


def _dataset_rows(source: Any) -> list[LabelledTransition]:
    if isinstance(source, tuple) and len(source) == 3 and not isinstance(source,
                                                                          LabelledTransition):
        state_array, action_array, label_array = (np.asarray(part) for part in source)
        if not (len(state_array) == len(action_array) == len(label_array)):
            raise InvalidInputError(
                f"states, actions and unsafe have lengths {len(state_array)}, "
                f"{len(action_array)}, {len(label_array)}; expected equal lengths")
        return [LabelledTransition(state_array[i], int(action_array[i]), bool(label_array[i]))
                for i in range(len(state_array))]
    try:
        return [LabelledTransition(s, int(a), bool(u)) for s, a, u in source]
    except (TypeError, ValueError):
        raise InvalidInputError(
            f"source == {source!r}: expected (states, actions, unsafe) arrays, a sequence of "
            f"(state, action, unsafe) triples, or a model with unsafe_actions(state)"
        ) from None


def unsafe_pairs(states: Any, actions: Any, unsafe: Any) -> list[tuple[Any, int]]:
    """The (state, action) pairs labelled unsafe in a dataset, in order, without repeats.

    States are returned as they are in ``states`` (rows of an array, or items of a
    sequence such as Cliff Walking cells).
    """
    action_array, label_array = np.asarray(actions), np.asarray(unsafe, dtype=bool)
    if not (len(states) == len(action_array) == len(label_array)):
        raise InvalidInputError(f"states, actions and unsafe have lengths {len(states)}, "
                                f"{len(action_array)}, {len(label_array)}")
    seen, pairs = set(), []
    for i in np.flatnonzero(label_array):
        state = states[i]
        key = (np.asarray(state, dtype=np.float64).tobytes(), int(action_array[i]))
        if key not in seen:
            seen.add(key)
            pairs.append((state, int(action_array[i])))
    return pairs
