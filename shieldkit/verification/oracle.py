"""The ground truth a shield is checked against, whatever form it comes in.

An *oracle* says which actions are truly unsafe. It can be a
:class:`~shieldkit.Shield` (typically around an
:class:`~shieldkit.predictors.OraclePredictor`: an action is unsafe when it does not
permit it), an :class:`~shieldkit.predictors.EffectPredictor` (unsafe when its risk is
above 0.5), a :class:`~shieldkit.predictors.SafetyModel` (``unsafe_actions(state)``,
optionally ``unsafe_batch(states, actions)``), or a callable ``observation -> unsafe
mask``. :func:`as_oracle` and :func:`oracle_labels` are the one adapter that
verification, calibration and the testing helpers share.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.predictors.base import EffectPredictor
from shieldkit.shield import Shield
from shieldkit.types import OracleFunction


def as_oracle(oracle: Any) -> OracleFunction:
    """Turn an oracle into a function ``observation -> unsafe mask (n_actions,) of bool``.

    Parameters
    ----------
    oracle : Shield, EffectPredictor, SafetyModel or callable
        - a :class:`~shieldkit.Shield`: an action is unsafe when that shield does not
          permit it (``~oracle.action_mask(observation)``);
        - an :class:`~shieldkit.predictors.EffectPredictor`: unsafe when
          ``risk(state) > 0.5``;
        - an object with ``unsafe_actions(state)`` (a
          :class:`~shieldkit.predictors.SafetyModel` such as ``CliffWalkingModel`` or
          ``CartPoleModel``);
        - a callable ``observation -> bool array (n_actions,)`` of *unsafe* actions.

        Predictors and models are called with the observation as a 1-D float64 array (a
        Cliff Walking cell ``c`` becomes ``[c]``, the model's index state).
    """
    if isinstance(oracle, Shield):
        return lambda observation: ~oracle.action_mask(observation)
    if isinstance(oracle, EffectPredictor):
        return lambda observation: oracle.risk(_state(observation)) > 0.5
    unsafe_actions = getattr(oracle, "unsafe_actions", None)
    if callable(unsafe_actions):
        return lambda observation: np.asarray(unsafe_actions(_state(observation)), dtype=bool)
    if callable(oracle):
        return lambda observation: np.asarray(oracle(observation), dtype=bool)
    raise InvalidInputError(f"oracle == {oracle!r}, must be a Shield, an EffectPredictor, "
                            f"an object with unsafe_actions(state), or a callable "
                            f"state -> unsafe mask")


def _state(observation: Any) -> np.ndarray:
    return np.atleast_1d(np.asarray(observation, dtype=np.float64))


def oracle_labels(oracle: Any, states: Any, actions: Any) -> np.ndarray:
    """The oracle's truth for (state, action) pairs: whether each is unsafe.

    Parameters
    ----------
    oracle : Shield, EffectPredictor, SafetyModel or callable
        See :func:`as_oracle`. A predictor is asked in one batch (``predict_proba``), a
        model with ``unsafe_batch`` too; the others state by state.
    states : array-like of shape (n, n_features)
    actions : array-like of int of shape (n,)

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    states = np.asarray(states, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.int64)
    if states.ndim != 2 or actions.shape != (len(states),):
        raise InvalidInputError(f"states and actions have shapes {states.shape} and "
                                f"{actions.shape}, expected (n, n_features) and (n,)")
    if isinstance(oracle, EffectPredictor):
        return oracle.predict_proba(states, actions) > 0.5
    batch = getattr(oracle, "unsafe_batch", None)
    if callable(batch) and not isinstance(oracle, Shield):
        return np.asarray(batch(states, actions), dtype=bool)
    truth = as_oracle(oracle)
    return np.fromiter((bool(truth(s)[a]) for s, a in zip(states, actions, strict=True)),
                       bool, len(states))
