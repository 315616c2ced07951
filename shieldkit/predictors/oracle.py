"""Oracle predictor: the ground truth of an environment model. Exact by construction."""

from __future__ import annotations

from typing import Any, Protocol, Self, runtime_checkable

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.predictors.base import EffectPredictor


@runtime_checkable
class SafetyModel(Protocol):
    """An exact model of which actions lead into the unsafe set.

    A model may also have ``n_states``: its states are then the indices ``0 ..
    n_states - 1`` (one feature) and shields built on it precompute every decision.

    Attributes
    ----------
    n_actions : int
        Number of discrete actions.
    n_features : int
        Length of the state vector the model reads.
    """

    n_actions: int
    n_features: int

    def unsafe_actions(self, state: np.ndarray) -> np.ndarray:
        """Boolean array (n_actions,): which actions from ``state`` are unsafe."""
        ...


class OraclePredictor(EffectPredictor):
    """Risk 1.0 for an action the model says is unsafe, else 0.0.

    Needs no data: it is usable without ``fit`` (``fit`` accepts and ignores data). Its
    guarantee is exactly the model's: with the environment's own transition model
    (``CliffWalkingModel``, ``CartPoleModel``) the shield permits an action exactly when
    the environment's step does not enter the unsafe set.

    Parameters
    ----------
    model : SafetyModel
    """

    learns_from_data = False

    def __init__(self, model: SafetyModel):
        self.model = model

    # Read-only overrides of fit's attributes: this fit never assigns them.
    @property
    def n_features_in_(self) -> int:  # type: ignore[override]
        return self._model_attr("n_features")

    @property
    def n_actions_(self) -> int:  # type: ignore[override]
        return self._model_attr("n_actions")

    @property
    def n_observations(self) -> int | None:  # type: ignore[override]
        """The model's number of states when its states are indices ``0 .. n - 1`` (one
        feature), else None; a shield without a feature map then precomputes."""
        n = getattr(self.model, "n_states", None)
        return int(n) if n is not None and self.n_features_in_ == 1 else None

    def _model_attr(self, name: str) -> int:
        # A plain getattr: a runtime Protocol isinstance check costs about 9 µs, and this
        # runs on every risk() call.
        try:
            value = getattr(self.model, name)
            self.model.unsafe_actions  # noqa: B018 - the protocol's method must exist
        except AttributeError:
            raise InvalidInputError(
                f"model == {self.model!r}, must provide n_actions, n_features and "
                f"unsafe_actions(state) (the SafetyModel protocol)") from None
        return int(value)

    def fit(self, states: Any = None, actions: Any = None, unsafe: Any = None
            ) -> Self:
        """No-op (the oracle needs no data); checks the model and returns self."""
        self._model_attr("n_actions")
        return self

    def _fit(self, states: np.ndarray, actions: np.ndarray, unsafe: np.ndarray) -> None:
        """Never called: :meth:`fit` learns nothing."""

    def _predict_proba(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        batch = getattr(self.model, "unsafe_batch", None)
        if batch is not None:
            return np.asarray(batch(states, actions), dtype=np.float64)
        unsafe_actions = self.model.unsafe_actions
        return np.fromiter((unsafe_actions(s)[a] for s, a in zip(states, actions, strict=True)),
                           np.float64, len(states))

    def _risk(self, state: np.ndarray) -> np.ndarray:
        return np.asarray(self.model.unsafe_actions(state), dtype=np.float64)
