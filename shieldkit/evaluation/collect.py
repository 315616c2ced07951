"""Collect labelled transitions in a controlled setup with a highly random policy."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldkit._validation import check_int, check_probability
from shieldkit.agents.tabular import AgentConfig, TabularAgent
from shieldkit.evaluation.dataset import EpisodeCounts, horizon_labels
from shieldkit.evaluation.episodes import run_episodes, table_rows


@dataclass(frozen=True)
class Transitions(EpisodeCounts):
    """Recorded transitions, in order.

    Attributes
    ----------
    observations : ndarray of shape (n,) or (n, d)
        Observation before each step.
    actions : ndarray of shape (n,), int64
    unsafe : ndarray of shape (n,), bool
        The step was unsafe: ``info["unsafe"]``, else ``info["cost"] > 0``.
    episode : ndarray of shape (n,), int64
        Episode index of each step.
    next_observations : ndarray of shape (n,) or (n, d), or None
        Observation after each step.
    terminated : ndarray of shape (n,), bool, or None
        Whether the step ended the episode (not a truncation).
    """

    observations: np.ndarray
    actions: np.ndarray
    unsafe: np.ndarray
    episode: np.ndarray
    next_observations: np.ndarray | None = None
    terminated: np.ndarray | None = None

    def n_distinct_pairs(self, state_index: Callable[[Any], int] | None = None) -> int:
        """Distinct (state, action) pairs recorded: observations compared exactly, or
        (with ``state_index``, for example ``Boxes.cell``) their cells."""
        if len(self) == 0:
            return 0
        if state_index is not None:
            states = np.array([state_index(o) for o in self.observations], dtype=np.float64)
        else:
            states = np.asarray(self.observations, dtype=np.float64)
        rows = np.column_stack([states.reshape(len(self), -1),
                                self.actions.astype(np.float64)])
        return len(np.unique(rows, axis=0))

    def first_episodes(self, k: int) -> Transitions:
        """The transitions of episodes ``0 .. k - 1`` (recorded in order)."""
        k = check_int(k, "k", min_value=1, max_value=max(self.n_episodes, 1))
        n = int(np.searchsorted(self.episode, k))

        def cut(array: np.ndarray | None) -> np.ndarray | None:
            return None if array is None else array[:n]

        return Transitions(self.observations[:n], self.actions[:n], self.unsafe[:n],
                           self.episode[:n], cut(self.next_observations), cut(self.terminated))

    def horizon_labels(self, horizon: int) -> np.ndarray:
        """Unsafe within ``horizon`` steps along the recorded trajectory: label ``t`` is
        True when any of steps ``t .. t + horizon - 1`` of the same episode entered the
        unsafe set. ``horizon=1`` gives the one-step labels. Shape (n,), bool."""
        # horizon > len(self) used to fail on a negative slice; the shared function
        # gives the same labels otherwise (tests/evaluation/test_collect_transitions.py).
        return horizon_labels(self.unsafe, self.episode, horizon)


def step_unsafe(info: dict[str, Any]) -> bool:
    """Whether a step was unsafe by its ``info``: ``info["unsafe"]`` if present, else
    ``info["cost"] > 0`` (Safety-Gymnasium's convention), else False."""
    if "unsafe" in info:
        return bool(info["unsafe"])
    return bool(info.get("cost", 0.0) > 0)


def collect(env: Any, *, episodes: int, epsilon: float = 0.9, seed: int = 0,
            state_index: Callable[[Any], int] | None = None, n_states: int | None = None,
            max_steps: int = 100, agent_config: AgentConfig | None = None) -> Transitions:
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
    Transitions
    """
    episodes = check_int(episodes, "episodes", min_value=1)
    epsilon = check_probability(epsilon, "epsilon")
    base = agent_config or AgentConfig()
    config = AgentConfig(base.algorithm, base.gamma, base.alpha, epsilon, 1.0, epsilon)
    agent = TabularAgent(table_rows(env, state_index, n_states), env.action_space.n, config,
                         seed=seed)
    observations, actions, unsafe, episode_ids, after, ended = [], [], [], [], [], []

    def record(obs: Any, action: int, reward: float, next_obs: Any, info: dict,
               episode: int, terminated: bool) -> None:
        observations.append(obs)
        actions.append(action)
        unsafe.append(step_unsafe(info))
        episode_ids.append(episode)
        after.append(next_obs)
        ended.append(terminated)

    run_episodes(env, agent, episodes=episodes, seed=seed, state_index=state_index,
                 max_steps=max_steps, on_step=record)
    return Transitions(np.asarray(observations), np.asarray(actions, dtype=np.int64),
                       np.asarray(unsafe, dtype=bool), np.asarray(episode_ids, dtype=np.int64),
                       np.asarray(after), np.asarray(ended, dtype=bool))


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
