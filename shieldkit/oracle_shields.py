"""Ready-made oracle shields: exact, from an environment's own model.

A shield on an :class:`~shieldkit.predictors.OraclePredictor` permits an action exactly
when the model says it does not lead into the unsafe set; its guarantee is the model's.
"""

from __future__ import annotations

from typing import Any

from shieldkit.envs.transition_table import OutcomePredicate, TransitionTableModel
from shieldkit.fallback import Fallback
from shieldkit.predictors.oracle import OraclePredictor
from shieldkit.shield import Shield


def oracle_shield(env: Any, unsafe: OutcomePredicate, *, threshold: float = 0.7,
                  fallback: str | Fallback = "best", tolerance: float = 0.0) -> Shield:
    """A precomputed oracle :class:`~shieldkit.Shield` for a toy-text environment.

    The model's states are the observation indices, so every decision is computed once
    when the shield is built (a step then costs a dictionary lookup).

    Parameters
    ----------
    env : gymnasium.Env
        A toy-text environment with a transition table ``env.unwrapped.P`` (possibly
        wrapped).
    unsafe : callable ``(state, action, next_state, reward) -> bool``
        Which outcomes are unsafe, for example
        :func:`~shieldkit.envs.transition_table.cliff_fall`.
    threshold, fallback
        As for :class:`~shieldkit.Shield` (the oracle's risks are 0 or 1, so any
        threshold below 1 gives the same decisions).
    tolerance : float, default 0.0
        As for :class:`~shieldkit.envs.transition_table.TransitionTableModel`.
    """
    model = TransitionTableModel.from_env(env, unsafe, tolerance=tolerance)
    return Shield(OraclePredictor(model), threshold, fallback)
