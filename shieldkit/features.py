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
