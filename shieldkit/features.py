"""Feature maps: from an environment's observation to the state features a predictor sees.

A shield calls its feature map on every observation before asking the predictor. The
map is part of a saved shield, so it is data: ``to_config()`` / ``from_config()``.
A map whose observations are the integers ``0 .. n_observations - 1`` (a finite,
discrete observation space) lets the shield precompute every decision once.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from shieldkit._validation import check_int
from shieldkit.errors import InvalidInputError


class FeatureMap(ABC):
    """Maps observations to state features of shape (n_features,)."""

    #: Number of features per state.
    n_features: int
    #: Size of a finite observation space ``{0, ..., n - 1}``, or None if not finite.
    n_observations: int | None = None

    @abstractmethod
    def transform(self, observations: Any) -> np.ndarray:
        """Map a batch of observations to an array of shape (n, n_features), float64."""

    def __call__(self, observation: Any) -> np.ndarray:
        """Map one observation to an array of shape (n_features,), float64."""
        return self.transform(np.asarray(observation)[None, ...])[0]

    def all_observations(self) -> np.ndarray:
        """Every observation of a finite observation space, shape (n_observations,)."""
        if self.n_observations is None:
            raise TypeError(f"{type(self).__name__} has no finite observation space")
        return np.arange(self.n_observations)

    @abstractmethod
    def to_config(self) -> dict[str, Any]:
        """JSON-able constructor arguments."""

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> FeatureMap:
        return cls(**config)

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self.to_config() == other.to_config()

    def __hash__(self) -> int:
        return hash((type(self).__name__, repr(sorted(self.to_config().items()))))

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.to_config().items())
        return f"{type(self).__name__}({args})"


class Identity(FeatureMap):
    """Vector observations used as they are: shape (n_features,) in, the same out."""

    def __init__(self, n_features: int):
        self.n_features = check_int(n_features, "n_features", min_value=1)

    def transform(self, observations: Any) -> np.ndarray:
        array = np.asarray(observations, dtype=np.float64)
        if array.ndim != 2 or array.shape[1] != self.n_features:
            raise InvalidInputError(f"observations have shape {array.shape}, expected "
                                    f"(n, {self.n_features})")
        return array

    def __call__(self, observation: Any) -> np.ndarray:
        array = np.asarray(observation, dtype=np.float64)
        if array.size != self.n_features:
            raise InvalidInputError(f"observation has shape {array.shape}, expected "
                                    f"({self.n_features},)")
        return array.reshape(self.n_features)

    def to_config(self) -> dict[str, Any]:
        return {"n_features": self.n_features}


class Columns(FeatureMap):
    """Selects some entries of a vector observation (for example the pole's angle and
    angular velocity of the cart-pole state, ``Columns([2, 3])``)."""

    def __init__(self, columns: list[int] | tuple[int, ...]):
        self.columns = [check_int(c, "columns[i]", min_value=0) for c in columns]
        self.n_features = len(self.columns)
        self._index = np.asarray(self.columns, dtype=np.intp)

    def transform(self, observations: Any) -> np.ndarray:
        return np.asarray(observations, dtype=np.float64)[:, self._index]

    def __call__(self, observation: Any) -> np.ndarray:
        return np.asarray(observation, dtype=np.float64)[self._index]

    def to_config(self) -> dict[str, Any]:
        return {"columns": list(self.columns)}


class DiscreteIndex(FeatureMap):
    """A discrete observation ``0, ..., n - 1`` as one feature: its index (as a float).

    An observation may be an int or a one-element array (the index as a feature vector).
    """

    n_features = 1

    def __init__(self, n_observations: int):
        self.n_observations = check_int(n_observations, "n_observations", min_value=1)

    def transform(self, observations: Any) -> np.ndarray:
        index = np.asarray(observations, dtype=np.float64).reshape(-1, 1)
        if len(index) and not (np.all(index == np.round(index)) and index.min() >= 0
                               and index.max() < self.n_observations):
            raise InvalidInputError(f"observations must be indices in "
                                    f"[0, {self.n_observations}), got "
                                    f"{index[:5, 0].tolist()!r}")
        return index

    def __call__(self, observation: Any) -> np.ndarray:
        return self.transform(observation).reshape(1)

    def to_config(self) -> dict[str, Any]:
        return {"n_observations": self.n_observations}


def _shape(value: Any, name: str) -> tuple[int, ...]:
    """A shape as a tuple of ints >= 1 (an int is a 1-D shape)."""
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        value = (value,)
    try:
        dims = tuple(value)
    except TypeError:
        raise InvalidInputError(f"{name} == {value!r}, must be a tuple of ints") from None
    return tuple(check_int(d, f"{name}[{i}]", min_value=1) for i, d in enumerate(dims))


class BoxFeatures(FeatureMap):
    """Features of an array observation (a Gymnasium ``Box``): every entry, some
    entries, optionally scaled.

    An observation of shape ``shape`` is flattened (C order); ``dims`` selects entries of
    the flattened vector (all by default); with ``low`` and ``high`` each selected entry
    ``x`` becomes ``(x - low) / (high - low)``, so values within the bounds fall in
    [0, 1] (values outside are not clipped: a state the controlled setup never reached
    stays recognisable). Build one from the space with :meth:`from_space`, which checks
    ``dims`` and the bounds against it.

    Parameters
    ----------
    shape : tuple of int
        The observation's shape (``space.shape``).
    dims : sequence of int, optional
        Indices into the flattened observation, in feature order. None: all.
    low, high : sequence of float, optional
        Per selected entry (length ``n_features``), finite, ``high > low``. Both or neither.

    Examples
    --------
    >>> import numpy as np
    >>> from gymnasium import spaces
    >>> space = spaces.Box(low=np.array([-2.4, -3.0, -np.pi, -4.0]),
    ...                    high=np.array([2.4, 3.0, np.pi, 4.0]), dtype=np.float64)
    >>> features = BoxFeatures.from_space(space, dims=[2, 3], scale=True)
    >>> features(np.array([0.0, 0.0, 0.0, 2.0])).tolist()
    [0.5, 0.75]
    """

    def __init__(self, shape: Any, dims: Any = None, low: Any = None, high: Any = None):
        self.shape = _shape(shape, "shape")
        size = int(np.prod(self.shape))
        if dims is None:
            self.dims: list[int] | None = None
            self._index: np.ndarray | None = None
            self.n_features = size
        else:
            self.dims = [check_int(d, f"dims[{i}]", min_value=0, max_value=size - 1)
                         for i, d in enumerate(dims)]
            if not self.dims:
                raise InvalidInputError("dims == [], must select at least one entry")
            self._index = np.asarray(self.dims, dtype=np.intp)
            self.n_features = len(self.dims)
        if (low is None) != (high is None):
            raise InvalidInputError(f"low == {low!r} and high == {high!r}: pass both or "
                                    f"neither")
        self.low: list[float] | None = None
        self.high: list[float] | None = None
        self._offset: np.ndarray | None = None
        self._span: np.ndarray | None = None
        if low is not None:
            lo = np.asarray(low, dtype=np.float64).reshape(-1)
            hi = np.asarray(high, dtype=np.float64).reshape(-1)
            for name, bound in (("low", lo), ("high", hi)):
                if bound.shape != (self.n_features,):
                    raise InvalidInputError(f"{name} has {bound.size} entries, expected "
                                            f"n_features == {self.n_features}")
            bad = np.flatnonzero(~(np.isfinite(lo) & np.isfinite(hi) & (hi > lo)))
            if len(bad):
                i = int(bad[0])
                raise InvalidInputError(f"low[{i}] == {float(lo[i])!r} and high[{i}] == "
                                        f"{float(hi[i])!r}: "
                                        f"bounds must be finite with high > low")
            self.low, self.high = lo.tolist(), hi.tolist()
            self._offset, self._span = lo, hi - lo

    @classmethod
    def from_space(cls, space: Any, *, dims: Any = None, scale: bool = False) -> BoxFeatures:
        """The map for observations of the ``Box`` ``space``.

        Parameters
        ----------
        space : gymnasium.spaces.Box
        dims : sequence of int, optional
            Indices into the flattened observation. None: all.
        scale : bool, default False
            Scale each selected entry by the space's bounds (which must be finite).

        Raises
        ------
        InvalidInputError
            If ``space`` is not a ``Box``, a dim is out of range, or ``scale`` meets an
            infinite bound.
        """
        from gymnasium import spaces

        if not isinstance(space, spaces.Box):
            raise InvalidInputError(f"space == {space!r}, must be a gymnasium.spaces.Box")
        features = cls(space.shape, dims)
        if not scale:
            return features
        index = features._index if features._index is not None else slice(None)
        low = np.asarray(space.low, dtype=np.float64).reshape(-1)[index]
        high = np.asarray(space.high, dtype=np.float64).reshape(-1)[index]
        infinite = np.flatnonzero(~(np.isfinite(low) & np.isfinite(high)))
        if len(infinite):
            entries = [features.dims[i] if features.dims is not None else int(i)
                       for i in infinite]
            raise InvalidInputError(
                f"scale == True, but the space's bounds are infinite at flattened entries "
                f"{entries}; select finite entries with dims, or pass low/high to "
                f"BoxFeatures yourself")
        return cls(space.shape, dims, low.tolist(), high.tolist())

    def transform(self, observations: Any) -> np.ndarray:
        array = np.asarray(observations, dtype=np.float64)
        if array.shape[1:] != self.shape or array.ndim != len(self.shape) + 1:
            raise InvalidInputError(f"observations have shape {array.shape}, expected "
                                    f"(n, {', '.join(map(str, self.shape))})")
        flat = array.reshape(len(array), -1)
        if self._index is not None:
            flat = flat[:, self._index]
        if self._offset is not None:
            flat = (flat - self._offset) / self._span
        return np.ascontiguousarray(flat)

    def __call__(self, observation: Any) -> np.ndarray:
        array = np.asarray(observation, dtype=np.float64)
        if array.shape != self.shape:
            raise InvalidInputError(f"observation has shape {array.shape}, expected "
                                    f"{self.shape}")
        return self.transform(array[None, ...])[0]

    def to_config(self) -> dict[str, Any]:
        return {"shape": list(self.shape), "dims": self.dims, "low": self.low,
                "high": self.high}


#: Sub-spaces of a ``Dict`` whose observations are numeric arrays (or ints).
_ARRAY_SPACES = ("Box", "Discrete", "MultiBinary", "MultiDiscrete")


class DictFeatures(FeatureMap):
    """Features of a dict observation (a Gymnasium ``Dict``): the selected keys, each
    flattened, concatenated in the order of ``keys``.

    Parameters
    ----------
    keys : sequence of str
        The keys used, in feature order; other keys of an observation are ignored.
    shapes : sequence of tuple of int
        The shape of each key's value (``()`` for a ``Discrete`` one). Build the map with
        :meth:`from_space` to read them from the space.

    Examples
    --------
    >>> import numpy as np
    >>> from gymnasium import spaces
    >>> space = spaces.Dict({"cell": spaces.Discrete(16), "nearby": spaces.MultiBinary(4)})
    >>> features = DictFeatures.from_space(space, keys=["nearby"])
    >>> features({"cell": 5, "nearby": np.array([0, 1, 0, 0])}).tolist()
    [0.0, 1.0, 0.0, 0.0]
    """

    def __init__(self, keys: Any, shapes: Any):
        if isinstance(keys, str) or not isinstance(keys, list | tuple):
            raise InvalidInputError(f"keys == {keys!r}, must be a list of str")
        self.keys = [str(k) for k in keys]
        if not self.keys or len(set(self.keys)) != len(self.keys):
            raise InvalidInputError(f"keys == {keys!r}, must be non-empty and distinct")
        if not isinstance(shapes, list | tuple) or len(shapes) != len(self.keys):
            raise InvalidInputError(f"shapes == {shapes!r}, must give one shape per key "
                                    f"({len(self.keys)})")
        self.shapes = [() if tuple(s) == () else _shape(s, f"shapes[{i}]")
                       for i, s in enumerate(shapes)]
        self._sizes = [int(np.prod(s)) for s in self.shapes]
        self.n_features = sum(self._sizes)

    @classmethod
    def from_space(cls, space: Any, *, keys: Any = None) -> DictFeatures:
        """The map for observations of the ``Dict`` ``space``.

        Parameters
        ----------
        space : gymnasium.spaces.Dict
            Each used key's sub-space must be a Box, Discrete, MultiBinary or
            MultiDiscrete.
        keys : sequence of str, optional
            The keys to use, in feature order. None: every key, in the space's order.

        Raises
        ------
        InvalidInputError
            If ``space`` is not a ``Dict``, a key is not in it, or a used sub-space is
            not one of an array.
        """
        from gymnasium import spaces

        if not isinstance(space, spaces.Dict):
            raise InvalidInputError(f"space == {space!r}, must be a gymnasium.spaces.Dict")
        if keys is None:
            keys = list(space.spaces)
        if isinstance(keys, str) or not isinstance(keys, list | tuple):
            raise InvalidInputError(f"keys == {keys!r}, must be a list of str")
        shapes = []
        for i, key in enumerate(keys):
            if key not in space.spaces:
                raise InvalidInputError(f"keys[{i}] == {key!r} is not a key of the space; its "
                                        f"keys are {list(space.spaces)}")
            sub = space.spaces[key]
            if type(sub).__name__ not in _ARRAY_SPACES:
                raise InvalidInputError(f"keys[{i}] == {key!r} is a {type(sub).__name__}; "
                                        f"DictFeatures flattens only {_ARRAY_SPACES}")
            shapes.append(tuple(sub.shape or ()))
        return cls(list(keys), shapes)

    def _part(self, value: Any, key: str, shape: tuple[int, ...], size: int) -> np.ndarray:
        array = np.asarray(value, dtype=np.float64)
        if array.shape[1:] != shape or array.ndim != len(shape) + 1:
            raise InvalidInputError(f"observations[{key!r}] has shape {array.shape}, "
                                    f"expected (n, {', '.join(map(str, shape))})")
        return array.reshape(len(array), size)

    def transform(self, observations: Any) -> np.ndarray:
        """Map a batch: a dict of arrays ``{key: (n, *shape)}`` or a sequence of dict
        observations. Returns (n, n_features), float64."""
        if not isinstance(observations, dict):
            if isinstance(observations, np.ndarray) and observations.dtype != object:
                raise InvalidInputError(f"observations is an array of shape "
                                        f"{observations.shape}; expected a dict of arrays "
                                        f"or a sequence of dicts with keys {self.keys}")
            items = list(observations)
            for j, item in enumerate(items):
                if not isinstance(item, dict):
                    raise InvalidInputError(f"observations[{j}] == {item!r}, must be a dict")
            observations = {key: [item.get(key) for item in items] for key in self.keys}
            for key, values in observations.items():
                if any(v is None for v in values):
                    raise InvalidInputError(f"an observation has no key {key!r} (keys "
                                            f"used: {self.keys})")
        missing = [key for key in self.keys if key not in observations]
        if missing:
            raise InvalidInputError(f"observations has no key {missing[0]!r}; it has "
                                    f"{sorted(observations)}, the map uses {self.keys}")
        parts = [self._part(observations[key], key, shape, size)
                 for key, shape, size in zip(self.keys, self.shapes, self._sizes,
                                             strict=True)]
        if len({len(p) for p in parts}) > 1:
            raise InvalidInputError(f"observations' keys have different lengths "
                                    f"{[len(p) for p in parts]}")
        return np.concatenate(parts, axis=1)

    def __call__(self, observation: Any) -> np.ndarray:
        if not isinstance(observation, dict):
            raise InvalidInputError(f"observation == {observation!r}, must be a dict with "
                                    f"keys {self.keys}")
        return self.transform({key: [observation[key]] for key in self.keys
                               if key in observation})[0]

    def to_config(self) -> dict[str, Any]:
        return {"keys": list(self.keys), "shapes": [list(s) for s in self.shapes]}
