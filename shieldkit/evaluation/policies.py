"""Collection policies: what acts in the controlled setup while transitions are recorded.

:func:`~shieldkit.evaluation.dataset.collect_transitions` accepts any of

- ``"random"``: :class:`RandomPolicy`, uniform over the available actions;
- :class:`EpsilonGreedy` over a given policy (the paper's "highly random policy" is
  epsilon 0.9);
- any callable ``observation -> action`` (deterministic; its own randomness is its own);
- any object with ``act(observation, mask, rng) -> action`` (:class:`CollectionPolicy`).

Random draws come from the generator the collection seeds, so the same seed gives the
same transitions.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from shieldkit._validation import check_probability
from shieldkit.errors import InvalidInputError


@runtime_checkable
class CollectionPolicy(Protocol):
    """A policy that draws from the collection's generator."""

    def act(self, observation: Any, mask: np.ndarray, rng: np.random.Generator) -> int:
        """An action in ``[0, n_actions)`` for ``observation``; ``mask`` (bool, shape
        (n_actions,)) marks the available actions (all True when the environment reports
        no ``info["action_mask"]``)."""


def _random_available(mask: np.ndarray, rng: np.random.Generator) -> int:
    available = np.flatnonzero(mask)
    if len(available) == 0:  # no move is available: any action, the env decides
        return int(rng.integers(len(mask)))
    return int(available[rng.integers(len(available))])


class RandomPolicy:
    """Uniformly random over the available actions (``info["action_mask"]``, if the
    environment reports one; every action otherwise)."""

    def act(self, observation: Any, mask: np.ndarray, rng: np.random.Generator) -> int:
        """A uniformly drawn available action (one generator draw)."""
        return _random_available(mask, rng)

    def __repr__(self) -> str:
        return "RandomPolicy()"


class EpsilonGreedy:
    """With probability ``epsilon`` a uniformly random available action, else
    ``policy(observation)``.

    Parameters
    ----------
    policy : callable observation -> int
        The greedy policy (for example a trained agent's greedy action).
    epsilon : float in [0, 1]
        Probability of a random action; 1 is :class:`RandomPolicy`, 0 is ``policy``.
    """

    def __init__(self, policy: Callable[[Any], Any], epsilon: float):
        if not callable(policy):
            raise InvalidInputError(f"policy == {policy!r}, must be a callable "
                                    f"observation -> action")
        self.policy = policy
        self.epsilon = check_probability(epsilon, "epsilon")

    def act(self, observation: Any, mask: np.ndarray, rng: np.random.Generator) -> int:
        """One draw decides random or greedy; a random action takes one more draw."""
        if rng.random() < self.epsilon:
            return _random_available(mask, rng)
        return self.policy(observation)

    def __repr__(self) -> str:
        return f"EpsilonGreedy({self.policy!r}, epsilon={self.epsilon!r})"


class _Deterministic:
    """A plain callable ``observation -> action`` as a :class:`CollectionPolicy`."""

    def __init__(self, policy: Callable[[Any], Any]):
        self.policy = policy

    def act(self, observation: Any, mask: np.ndarray, rng: np.random.Generator) -> int:
        return self.policy(observation)


def as_policy(policy: Any) -> CollectionPolicy:
    """``policy`` as a :class:`CollectionPolicy`: ``"random"``, an object with ``act``,
    or a callable ``observation -> action``.

    Raises
    ------
    InvalidInputError
        For anything else.
    """
    if isinstance(policy, str):
        if policy != "random":
            raise InvalidInputError(f"policy == {policy!r}; the only named policy is "
                                    f"'random' (or pass a callable observation -> action)")
        return RandomPolicy()
    if callable(getattr(policy, "act", None)):
        return policy
    if callable(policy):
        return _Deterministic(policy)
    raise InvalidInputError(f"policy == {policy!r}, must be 'random', an EpsilonGreedy, a "
                            f"callable observation -> action, or an object with "
                            f"act(observation, mask, rng)")
