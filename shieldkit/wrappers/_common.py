"""What the single and the vector shield wrappers share."""

from __future__ import annotations

from typing import Any

from gymnasium import spaces

from shieldkit.errors import InvalidInputError
from shieldkit.shield import Shield, check_n_actions
from shieldkit.types import PreferenceSource, UnsafePredicate

__all__ = ["PreferenceSource", "UnsafePredicate", "check_callable", "check_shield",
           "observation_row"]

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


def observation_row(observations: Any, i: int) -> Any:
    """Sub-environment ``i``'s observation in a vector env's batch (a dict observation:
    each entry's row)."""
    if isinstance(observations, dict):
        return {key: observation_row(value, i) for key, value in observations.items()}
    if isinstance(observations, tuple):
        return tuple(observation_row(value, i) for value in observations)
    return observations[i]
