"""The paper's collection: a SARSA agent explores the controlled setup at epsilon 0.9.

:func:`collect` is :func:`~shieldkit.evaluation.dataset.collect_transitions` with an
:class:`~shieldkit.evaluation.policies.AgentPolicy` (the agent learns while it
explores) and returns the one transition record,
:class:`~shieldkit.evaluation.dataset.TransitionData`. Two names of 0.2 keep working
until 0.4 with a ``DeprecationWarning``: ``Transitions`` (the record this function
returned, now ``TransitionData``) and ``step_unsafe`` (now
:func:`shieldkit.info.is_unsafe`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from shieldkit._moved import REMOVED_IN
from shieldkit._validation import check_int, check_probability
from shieldkit.agents.tabular import AgentConfig, TabularAgent
from shieldkit.evaluation.dataset import TransitionData, collect_transitions
from shieldkit.evaluation.episodes import table_rows
from shieldkit.evaluation.policies import AgentPolicy
from shieldkit.info import is_unsafe

__all__ = ["Transitions", "collect", "random_transitions", "step_unsafe"]


def collect(env: Any, *, episodes: int, epsilon: float = 0.9, seed: int = 0,
            state_index: Callable[[Any], int] | None = None, n_states: int | None = None,
            max_steps: int = 100, agent_config: AgentConfig | None = None) -> TransitionData:
    """Explore ``env`` with a SARSA agent whose epsilon stays at ``epsilon``.

    The paper explores the controlled setup "following the epsilon-greedy strategy with an
    epsilon value of 0.9"; the agent learns meanwhile (SARSA, paper Table II), so 10 % of
    the actions are its greedy ones. ``epsilon=1`` is a uniformly random walk.

    Parameters
    ----------
    env : gymnasium.Env
    episodes : int
        Episodes to record, each cut at ``max_steps`` steps.
    epsilon : float, default 0.9
    seed : int
        Seeds the agent and the first reset.
    state_index, n_states : see :func:`shieldkit.evaluation.train_agent`.
    max_steps : int, default 100
    agent_config : AgentConfig, optional
        Its algorithm, gamma and alpha (epsilon is fixed at ``epsilon``).

    Returns
    -------
    TransitionData
        One-step labels (``horizon == 1``; :meth:`TransitionData.with_horizon` relabels).
    """
    episodes = check_int(episodes, "episodes", min_value=1)
    epsilon = check_probability(epsilon, "epsilon")
    base = agent_config or AgentConfig()
    config = AgentConfig(base.algorithm, base.gamma, base.alpha, epsilon, 1.0, epsilon)
    agent = TabularAgent(table_rows(env, state_index, n_states), env.action_space.n, config,
                         seed=seed)
    return collect_transitions(env, AgentPolicy(agent, state_index), episodes=episodes,
                               seed=seed, max_steps=max_steps)


def random_transitions(env: Any, *, episodes: int, seed: int = 0, max_steps: int = 100,
                       state_index: Callable[[Any], int] | None = None,
                       n_states: int | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labelled transitions of a uniformly random walk (:func:`collect` with epsilon 1).

    Returns
    -------
    observations : ndarray of shape (n,) or (n, d)
        The observation each action was taken in (float64 for vector observations,
        int64 for discrete ones).
    actions : ndarray of shape (n,), int64
    unsafe : ndarray of shape (n,), bool
    """
    data = collect(env, episodes=episodes, epsilon=1.0, seed=seed, max_steps=max_steps,
                   state_index=state_index, n_states=n_states)
    observations = data.observations
    observations = (observations.astype(np.int64) if observations.ndim == 1
                    else observations.astype(np.float64))
    return observations, data.actions, data.unsafe


def _deprecated(old: str, new: str) -> None:
    # stacklevel 3: the caller of the deprecated name, past this helper.
    warnings.warn(f"shieldkit.evaluation.{old} is deprecated, use {new}; it will be "
                  f"removed in shieldkit {REMOVED_IN}", DeprecationWarning, stacklevel=3)


def step_unsafe(info: dict[str, Any]) -> bool:
    """Deprecated: :func:`shieldkit.info.is_unsafe` (removed in 0.4)."""
    _deprecated("step_unsafe", "shieldkit.info.is_unsafe")
    return is_unsafe(info)


class _RecordType(type):
    """``isinstance(data, Transitions)`` keeps meaning "a record of transitions"."""

    def __instancecheck__(cls, instance: Any) -> bool:
        return isinstance(instance, TransitionData)


class Transitions(metaclass=_RecordType):
    """Deprecated: :class:`~shieldkit.evaluation.TransitionData` (removed in 0.4).

    ``Transitions(observations, actions, unsafe, episode, next_observations=None,
    terminated=None)`` returns ``TransitionData.from_arrays(...)`` with those arrays,
    which has every attribute and method a ``Transitions`` had.
    """

    def __new__(  # type: ignore[misc]  # a TransitionData, not a Transitions
            cls, observations: Any, actions: Any, unsafe: Any, episode: Any,
            next_observations: Any = None, terminated: Any = None) -> TransitionData:
        _deprecated("Transitions", "shieldkit.evaluation.TransitionData.from_arrays")
        return TransitionData.from_arrays(observations, actions, unsafe, episode,
                                          next_observations=next_observations,
                                          terminated=terminated)
