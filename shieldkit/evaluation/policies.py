"""Collection policies: what acts in the controlled setup while transitions are recorded.

:func:`~shieldkit.evaluation.dataset.collect_transitions` accepts any of

- ``"random"``: :class:`RandomPolicy`, uniform over the available actions;
- :class:`EpsilonGreedy` over a given policy (the paper's "highly random policy" is
  epsilon 0.9);
- any callable ``observation -> action`` (deterministic; its own randomness is its own);
- any object with ``act(observation, mask, rng) -> action`` (:class:`CollectionPolicy`);
- :class:`AgentPolicy`: a tabular agent that learns while it explores (the paper's
  collection: SARSA at epsilon 0.9, :func:`~shieldkit.evaluation.collect.collect`).

A policy with ``update`` (and ``end_episode``) learns from every recorded step, as an
agent of the episode loop does (:class:`~shieldkit.evaluation.episodes.EpisodicAgent`).
Random draws come from the generator the collection seeds (an :class:`AgentPolicy`:
from its agent's), so the same seed gives the same transitions.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from shieldkit._validation import check_probability
from shieldkit.agents.tabular import TabularAgent
from shieldkit.errors import InvalidInputError

__all__ = ["AgentPolicy", "CollectionPolicy", "EpsilonGreedy", "RandomPolicy", "as_agent",
           "as_policy"]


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


class AgentPolicy:
    """A tabular agent as a collection policy that learns from what it collects.

    ``act`` is ``agent.propose(state_index(observation), mask)`` (the agent's own
    generator draws); ``update`` and ``end_episode`` forward every recorded step to the
    agent (the executed action; SARSA bootstraps a truncated episode with the action it
    would take next). With a SARSA agent whose epsilon stays at 0.9 this is the paper's
    collection, :func:`~shieldkit.evaluation.collect.collect`.

    Parameters
    ----------
    agent : TabularAgent
    state_index : callable observation -> int, optional
        The agent's Q-table row of an observation (for example ``Boxes.cell``); default
        ``int``.
    """

    def __init__(self, agent: TabularAgent, state_index: Callable[[Any], int] | None = None):
        if not isinstance(agent, TabularAgent):
            raise InvalidInputError(f"agent == {agent!r}, must be a TabularAgent")
        if state_index is not None and not callable(state_index):
            raise InvalidInputError(f"state_index == {state_index!r}, must be a callable "
                                    f"observation -> int or None")
        self.agent = agent
        self.state_index = state_index if state_index is not None else int

    def act(self, observation: Any, mask: np.ndarray, rng: np.random.Generator) -> int:
        """The agent's epsilon-greedy action among the available ones (``rng`` unused:
        the agent draws from its own generator)."""
        return self.agent.propose(self.state_index(observation), mask)

    def update(self, observation: Any, action: int, reward: float, next_observation: Any,
               next_action: int | None, terminated: bool,
               next_mask: np.ndarray | None = None) -> None:
        """One TD update of the agent (:meth:`TabularAgent.update`) on the step's cells."""
        index = self.state_index
        self.agent.update(index(observation), action, reward, index(next_observation),
                          next_action, terminated, next_mask)

    def end_episode(self) -> None:
        """The agent's end of episode (its epsilon decay)."""
        self.agent.end_episode()

    def __repr__(self) -> str:
        return f"AgentPolicy({self.agent!r}, state_index={self.state_index!r})"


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


class _PolicyAgent:
    """A collection policy as an agent of the episode loop (see :func:`as_agent`)."""

    def __init__(self, policy: Any, rng: np.random.Generator, n_actions: int):
        acting = as_policy(policy)
        self._act, self._given, self._rng, self._n = acting.act, policy, rng, n_actions
        self._everything = np.ones(n_actions, dtype=bool)
        self._everything.setflags(write=False)
        self.update = getattr(acting, "update", None)
        self.end_episode = getattr(acting, "end_episode", None)

    def propose(self, observation: Any, mask: np.ndarray | None = None) -> int:
        action = self._act(observation, self._everything if mask is None else mask, self._rng)
        if isinstance(action, bool) or not isinstance(action, int | np.integer) or not (
                0 <= action < self._n):
            raise InvalidInputError(f"policy {self._given!r} returned action == {action!r}, "
                                    f"must be an int in [0, {self._n})")
        return int(action)


def as_agent(policy: Any, rng: np.random.Generator, n_actions: int) -> Any:
    """``policy`` (anything :func:`as_policy` takes) as an agent of
    :func:`~shieldkit.evaluation.episodes.run_episodes` whose states are the
    observations themselves (run it with ``state_index`` the identity).

    It proposes ``policy.act(observation, mask, rng)`` (``mask`` all True when the
    environment reports none), checked to be an int in ``[0, n_actions)``. It learns
    only if the policy has ``update``: the loop then bootstraps truncated episodes; a
    policy that only acts is never asked for an action that is not executed, so it
    draws nothing more than the actions recorded.

    Raises
    ------
    InvalidInputError
        ``policy`` is not a policy (at once), or it returns a bad action (when it does).
    """
    return _PolicyAgent(policy, rng, n_actions)
