"""What the single and the vector shield wrappers share."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from shieldkit.errors import InvalidInputError
from shieldkit.shield import Shield, check_n_actions

#: ``unsafe(state, action, next_state, reward) -> bool``: whether a transition was unsafe
#: (a next-state predicate ignores ``reward``; a reward one, such as
#: :func:`~shieldkit.envs.transition_table.cliff_fall`, reads it).
UnsafePredicate = Callable[[Any, int, Any, float], bool]

#: ``preferences(observation) -> array (n_actions,)``: the learner's preference per action
#: (Q-values, action probabilities), so that the "best" fallback executes the learner's
#: best permitted action.
PreferenceSource = Callable[[Any], Any]


def check_shield(shield: Any, action_space: Any, where: str) -> Shield:
    """``shield`` if it is a Shield for a ``Discrete(n)`` space starting at 0, else raise."""
    if not isinstance(shield, Shield):
        raise InvalidInputError(f"shield == {shield!r}, must be a shieldkit.Shield")
    if not isinstance(action_space, spaces.Discrete) or int(action_space.start) != 0:
        raise InvalidInputError(f"{where} needs a Discrete(n) action space starting at 0, "
                                f"got {action_space}")
    check_n_actions(shield, int(action_space.n))
    return shield


def check_callable(value: Any, name: str, signature: str) -> Any:
    """``value`` if it is None or callable, else raise naming ``name``."""
    if value is not None and not callable(value):
        raise InvalidInputError(f"{name} == {value!r}, must be a callable {signature} or None")
    return value


def fallback_mask(risk: np.ndarray, available: np.ndarray) -> np.ndarray:
    """The least risky available actions (all of them when no risk is known): what the
    shield executes when it permits nothing, so a maskable learner always has a choice."""
    known = available & ~np.isnan(risk)
    if not known.any():
        return available.copy()
    return known & (risk == risk[known].min())
