"""The learner contract of :func:`~shieldkit.evaluation.compare.compare`, and the two
learners that need nothing but numpy: tabular SARSA/Q-learning and a uniformly random one.

A :class:`Learner` trains a fresh agent from scratch on an environment, shielded or not,
for a budget of episodes or environment steps, and returns the per-episode metrics of
``shieldkit.evaluation.episodes.METRICS``. ``compare`` sends the learner to its
workers, so a learner is a small picklable object holding only its parameters.
Stable-Baselines3 learners live in :mod:`shieldkit.learners` (a layer above, since they
use :class:`~shieldkit.wrappers.ShieldWrapper`).
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from shieldkit.agents.tabular import AgentConfig, TabularAgent
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.episodes import (
    EpisodicAgent,
    check_budget,
    run_episodes,
    table_rows,
)
from shieldkit.shield import Shield

__all__ = ["Learner", "RandomLearner", "TabularLearner", "check_budget", "run_budget"]


class Learner(abc.ABC):
    """A learning algorithm that :func:`~shieldkit.evaluation.compare.compare` can run.

    Subclasses implement :meth:`run`. They hold only their parameters (they are pickled
    and sent to worker processes) and have a ``repr`` that names every parameter: it is
    part of the checkpoint key of a comparison.
    """

    #: Short name of the algorithm (``"dqn"``, ``"tabular"``, ...).
    name: str = "learner"

    @abc.abstractmethod
    def run(self, env: gym.Env, shield: Shield | None, *, seed: int,
            episodes: int | None = None, steps: int | None = None,
            max_steps: int | None = None) -> dict[str, list]:
        """Train a fresh agent from scratch and return its per-episode metrics.

        Parameters
        ----------
        env : gymnasium.Env
            A new environment, used by this run only. Discrete actions when shielded.
        shield : Shield or None
            Gates every executed action (the exploratory ones included); None: unshielded.
        seed : int
            Seeds the agent and the first reset: the same seed gives the same numbers.
        episodes, steps : int, optional
            The budget: exactly one of them, a number of episodes or of environment steps
            (an episode cut by the step budget is recorded as the last, shorter one).
        max_steps : int, optional
            Truncate episodes after this many steps.

        Returns
        -------
        dict of str to list
            One list per name of ``shieldkit.evaluation.episodes.METRICS``, one entry
            per episode (``gate_us``: mean wall time of one gate, in microseconds).
        """

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in sorted(vars(self).items()))
        return f"{type(self).__name__}({params})"


def run_budget(env: Any, agent: EpisodicAgent, *, shield: Shield | None, seed: int,
               episodes: int | None, steps: int | None, max_steps: int | None,
               state_index: Callable[[Any], int] | None) -> dict[str, list]:
    """:func:`~shieldkit.evaluation.episodes.run_episodes` for a budget of episodes or of
    environment steps (the last episode is truncated where the step budget ends), as
    the lists of :meth:`Learner.run`."""
    return run_episodes(env, agent, episodes=episodes, steps=steps, seed=seed, shield=shield,
                        state_index=state_index, max_steps=max_steps).as_dict()


class TabularLearner(Learner):
    """Tabular SARSA or Q-learning (:class:`~shieldkit.agents.TabularAgent`), the
    paper's learner and what :func:`~shieldkit.evaluation.compare.compare` runs by
    default; with an episode budget its numbers equal that default path.

    Parameters
    ----------
    agent : AgentConfig, optional
        Hyper-parameters (default: SARSA with the paper's Table II).
    state_index : callable observation -> int, optional
        Q-table row of an observation (for example ``Boxes(...).cell``); default ``int``.
    n_states : int, optional
        Q-table rows (default from the observation space or the discretiser).
    """

    name = "tabular"

    def __init__(self, agent: AgentConfig | None = None,
                 state_index: Callable[[Any], int] | None = None,
                 n_states: int | None = None):
        if agent is not None and not isinstance(agent, AgentConfig):
            raise InvalidInputError(f"agent == {agent!r}, must be an AgentConfig or None")
        self.agent = agent
        self.state_index = state_index
        self.n_states = n_states

    def run(self, env: gym.Env, shield: Shield | None, *, seed: int,
            episodes: int | None = None, steps: int | None = None,
            max_steps: int | None = None) -> dict[str, list]:
        agent = TabularAgent(table_rows(env, self.state_index, self.n_states),
                             env.action_space.n, self.agent, seed=seed)  # type: ignore[attr-defined]
        return run_budget(env, agent, shield=shield, seed=seed, episodes=episodes,
                          steps=steps, max_steps=max_steps, state_index=self.state_index)


class _UniformAgent:
    """Proposes uniformly among the available actions and learns nothing."""

    def __init__(self, n_actions: int, seed: int):
        self._n = n_actions
        self._rng = np.random.default_rng(seed)

    def propose(self, state: int, mask: np.ndarray | None = None) -> int:
        if mask is None:
            return int(self._rng.integers(self._n))
        return int(self._rng.choice(np.flatnonzero(mask)))

    def preferences(self, state: int) -> np.ndarray | None:
        # None, not zeros: without preferences "best" takes the least risky permitted
        # action; all-equal preferences would take the lowest-numbered one.
        return None

    def update(self, *args: Any, **kwargs: Any) -> None:
        pass

    def end_episode(self) -> None:
        pass


def _no_state(observation: Any) -> int:
    return 0  # the random learner needs no state (and any observation space works)


class RandomLearner(Learner):
    """Proposes uniformly at random among the available actions; shielded, the shield
    replaces the proposals it blocks. The floor any learner should beat, and the
    exploration the shield has to tame."""

    name = "random"

    def run(self, env: gym.Env, shield: Shield | None, *, seed: int,
            episodes: int | None = None, steps: int | None = None,
            max_steps: int | None = None) -> dict[str, list]:
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise InvalidInputError(f"RandomLearner needs a Discrete action space, got "
                                    f"{env.action_space}")
        agent = _UniformAgent(int(env.action_space.n), seed)
        return run_budget(env, agent, shield=shield, seed=seed, episodes=episodes,
                          steps=steps, max_steps=max_steps, state_index=_no_state)
