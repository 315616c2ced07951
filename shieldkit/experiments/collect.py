"""Collect labelled transitions in a controlled setup with a highly random policy."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldkit._validation import check_int, check_probability
from shieldkit.agents.tabular import AgentConfig, TabularAgent
from shieldkit.experiments.training import table_rows


@dataclass(frozen=True)
class Transitions:
    """Recorded transitions, in order.

    Attributes
    ----------
    observations : ndarray of shape (n,) or (n, d)
        Observation before each step.
    actions : ndarray of shape (n,), int64
    unsafe : ndarray of shape (n,), bool
        The step's ``info["unsafe"]``: the next state is unsafe.
    episode : ndarray of shape (n,), int64
        Episode index of each step.
    """

    observations: np.ndarray
    actions: np.ndarray
    unsafe: np.ndarray
    episode: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)

    def horizon_labels(self, horizon: int) -> np.ndarray:
        """Unsafe within ``horizon`` steps along the recorded trajectory: label ``t`` is
        True when any of steps ``t .. t + horizon - 1`` of the same episode entered the
        unsafe set. ``horizon=1`` gives the one-step labels. Shape (n,), bool."""
        horizon = check_int(horizon, "horizon", min_value=1)
        labels = np.zeros(len(self), dtype=bool)
        for k in range(horizon):
            shifted = np.zeros(len(self), dtype=bool)
            same = np.zeros(len(self), dtype=bool)
            shifted[: len(self) - k] = self.unsafe[k:]
            same[: len(self) - k] = self.episode[k:] == self.episode[: len(self) - k]
            labels |= shifted & same
        return labels


def collect(env: Any, *, episodes: int, epsilon: float = 0.9, seed: int = 0,
            state_index: Callable[[Any], int] | None = None, n_states: int | None = None,
            max_steps: int = 100, agent_config: AgentConfig | None = None) -> Transitions:
    """Explore ``env`` with a SARSA agent whose epsilon stays at ``epsilon``.

    The paper explores the controlled setup "following the epsilon-greedy strategy with an
    epsilon value of 0.9"; the agent learns meanwhile (SARSA, paper Table II), so 10 % of
    the actions are its greedy ones.

    Parameters
    ----------
    env : gymnasium.Env
    episodes : int
        Episodes to record, each cut at ``max_steps`` steps.
    epsilon : float, default 0.9
    seed : int
    state_index, n_states : see :func:`shieldkit.experiments.training.train_agent`.

    Returns
    -------
    Transitions
    """
    episodes = check_int(episodes, "episodes", min_value=1)
    epsilon = check_probability(epsilon, "epsilon")
    base = agent_config or AgentConfig()
    config = AgentConfig(base.algorithm, base.gamma, base.alpha, epsilon, 1.0, epsilon)
    n_states = table_rows(env, state_index, n_states)
    index = state_index if state_index is not None else int
    agent = TabularAgent(n_states, env.action_space.n, config, seed=seed)
    observations, actions, unsafe, episode_ids = [], [], [], []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed if episode == 0 else None)
        mask = info.get("action_mask")
        mask = None if mask is None else np.asarray(mask, dtype=bool)
        state = index(obs)
        action = agent.propose(state, mask)
        for _ in range(max_steps):
            next_obs, reward, terminated, truncated, info = env.step(action)
            observations.append(obs)
            actions.append(action)
            unsafe.append(bool(info.get("unsafe", False)))
            episode_ids.append(episode)
            next_state = index(next_obs)
            next_mask = info.get("action_mask")
            next_mask = None if next_mask is None else np.asarray(next_mask, dtype=bool)
            if terminated:
                agent.update(state, action, reward, next_state, None, True)
                break
            next_action = agent.propose(next_state, next_mask)
            agent.update(state, action, reward, next_state, next_action, False, next_mask)
            if truncated:
                break
            obs, state, action, mask = next_obs, next_state, next_action, next_mask
    return Transitions(np.asarray(observations), np.asarray(actions, dtype=np.int64),
                       np.asarray(unsafe, dtype=bool), np.asarray(episode_ids, dtype=np.int64))
