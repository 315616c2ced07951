"""The one episode loop and the one metrics accumulator.

:func:`run_episodes` is the loop every tabular run goes through: training
(:func:`train_agent`, ``compare``), transition collection
(:func:`~shieldkit.evaluation.dataset.collect_transitions`) and the recorded episode of
:func:`~shieldkit.evaluation.video.record_episode`. The shield gates every executed
action, the exploratory random ones included: nearly every fall comes from a random
action, so gating only greedy actions would remove almost all protection. The agent
learns from the executed action.

:class:`EpisodeMetrics` turns the steps into the per-episode metrics of :data:`METRICS`;
the loop uses it, and so does the recorder of a learner that owns its own loop
(:class:`~shieldkit.learners.EpisodeRecorder`, Stable-Baselines3's).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from shieldkit._validation import check_int
from shieldkit.agents.tabular import AgentConfig, TabularAgent
from shieldkit.errors import InvalidInputError
from shieldkit.info import (
    ACTION_MASK,
    INTERVENED,
    NO_SAFE_ACTION,
    SHIELD,
    is_unsafe,
    reached_goal,
    shield_report,
)
from shieldkit.shield import Shield
from shieldkit.types import StepCallback

#: Per-episode metrics every run records.
METRICS = ("reward", "unsafe", "overrides", "no_safe_action", "goal", "steps", "gate_us")

__all__ = ["METRICS", "EpisodeLog", "EpisodeMetrics", "EpisodicAgent", "StepCallback",
           "check_budget", "run_episodes", "table_rows", "train_agent"]


class EpisodicAgent(Protocol):
    """What :func:`run_episodes` needs of an agent that acts one step at a time: only
    ``propose`` (a :class:`~shieldkit.agents.TabularAgent` has every method below).

    The loop also calls these when the agent has them:

    - ``preferences(state) -> ndarray (n_actions,) or None``: preference per action (a
      Q row), what the "best" fallback maximises; without it, or None, the fallback
      takes the least risky permitted action;
    - ``update(state, action, reward, next_state, next_action, terminated,
      next_mask=None)``: learn from one step (the executed action). After a truncated
      step ``next_action`` is the action the agent would take next, gated by the shield
      and never executed (SARSA's bootstrap). An agent without ``update`` does not
      learn, and the loop then never asks it for that action: a policy that only acts
      draws nothing it does not execute;
    - ``end_episode()``: after every episode (epsilon decay).
    """

    def propose(self, state: Any, mask: np.ndarray | None = None) -> int:
        """An action in ``state`` among the available ones (``mask``, bool, or None)."""


@dataclass
class EpisodeLog:
    """Per-episode metrics of one run; every list has one entry per episode.

    ``unsafe`` counts steps whose ``info["unsafe"]`` (or ``info["cost"] > 0``) was set;
    ``overrides`` and ``no_safe_action`` count the decisions of the shield in the loop
    and those a ``ShieldWrapper`` reported in ``info["shield"]``; ``goal`` is 1 when the
    episode terminated at a goal (:func:`shieldkit.info.reached_goal`: ``info["goal"]``
    of the terminal step; an environment without that key counts any termination);
    ``gate_us`` is the mean wall time of one gate in microseconds (0 when nothing was
    timed).
    """

    reward: list[float] = field(default_factory=list)
    unsafe: list[int] = field(default_factory=list)
    overrides: list[int] = field(default_factory=list)
    no_safe_action: list[int] = field(default_factory=list)
    goal: list[int] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)
    gate_us: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, list]:
        """One new list per name of :data:`METRICS`."""
        return {name: list(getattr(self, name)) for name in METRICS}


class EpisodeMetrics:
    """Accumulates the metrics of :data:`METRICS` step by step, one episode at a time.

    Feed it every executed step (:meth:`step`), the gates a loop makes itself
    (:meth:`gated`) or times elsewhere (:meth:`add_gate_time`), and close each episode
    (:meth:`end_episode`); ``log`` then holds one entry per closed episode.

    Attributes
    ----------
    log : EpisodeLog
        The closed episodes.

    Examples
    --------
    >>> metrics = EpisodeMetrics()
    >>> metrics.step(-1.0, {"unsafe": False})
    >>> metrics.step(-100.0, {"cost": 1.0})
    >>> metrics.end_episode(terminated=True, info={"goal": False})
    >>> metrics.as_dict()["reward"], metrics.as_dict()["unsafe"], metrics.as_dict()["goal"]
    ([-101.0], [1], [0])
    """

    __slots__ = ("_gate_ns", "_gates", "_no_safe", "_overrides", "_reward", "_steps",
                 "_unsafe", "log")

    def __init__(self) -> None:
        self.log = EpisodeLog()
        self._restart()

    def _restart(self) -> None:
        self._reward = 0.0
        self._steps = self._unsafe = self._overrides = self._no_safe = 0
        self._gate_ns = self._gates = 0

    @property
    def episode_steps(self) -> int:
        """Steps of the episode in progress (0 before its first step)."""
        return self._steps

    @property
    def episodes(self) -> int:
        """Episodes closed so far."""
        return len(self.log.steps)

    def step(self, reward: Any, info: Mapping[str, Any]) -> None:
        """Count one executed step: its reward (as float64), whether it was unsafe
        (:func:`shieldkit.info.is_unsafe`), and the override a ``ShieldWrapper``
        reported in ``info["shield"]``, if any."""
        self._steps += 1
        self._reward += float(reward)
        if is_unsafe(info):
            self._unsafe += 1
        report = shield_report(info) if SHIELD in info else None
        if report is not None:
            self._overrides += bool(report[INTERVENED])
            self._no_safe += bool(report[NO_SAFE_ACTION])

    def gated(self, decision: Any, elapsed_ns: int) -> None:
        """Count one decision the loop's own shield made for an executed step (a
        :class:`~shieldkit.shield.decision.Decision`) and the nanoseconds it took."""
        self._overrides += decision.overridden
        self._no_safe += decision.no_safe_action
        self._gate_ns += elapsed_ns
        self._gates += 1

    def add_gate_time(self, elapsed_ns: int, gates: int) -> None:
        """Add ``gates`` gates that took ``elapsed_ns`` nanoseconds in all (a wrapper's
        clock), to the episode in progress."""
        self._gate_ns += int(elapsed_ns)
        self._gates += int(gates)

    def end_episode(self, terminated: bool, info: Mapping[str, Any]) -> None:
        """Close the episode in progress: ``terminated`` and the last step's ``info``
        decide ``goal`` (:func:`shieldkit.info.reached_goal`); a cut episode passes
        ``terminated=False``."""
        log = self.log
        log.reward.append(float(self._reward))
        log.unsafe.append(self._unsafe)
        log.overrides.append(int(self._overrides))
        log.no_safe_action.append(int(self._no_safe))
        log.goal.append(int(reached_goal(info, terminated)))
        log.steps.append(self._steps)
        log.gate_us.append(self._gate_ns / self._gates / 1e3 if self._gates else 0.0)
        self._restart()

    def as_dict(self) -> dict[str, list]:
        """The closed episodes' metrics, one new list per name of :data:`METRICS`."""
        return self.log.as_dict()


class _Masks:
    """``info["action_mask"]`` as a bool array, converted once per distinct mask (an
    environment reports the same few masks again and again)."""

    def __init__(self) -> None:
        self._seen: dict[bytes, np.ndarray] = {}

    def __call__(self, info: Mapping[str, Any]) -> np.ndarray | None:
        mask = info.get(ACTION_MASK)
        if mask is None:
            return None
        if mask.__class__ is not np.ndarray or mask.ndim != 1 or mask.itemsize != 1:
            return np.asarray(mask, dtype=bool)
        key = mask.tobytes()
        converted = self._seen.get(key)
        if converted is None:
            converted = self._seen[key] = mask.astype(bool)
            converted.setflags(write=False)
        return converted


def _snapshot(observation: Any) -> Any:
    """A copy of an array observation (or of a dict's or tuple's arrays): an environment
    may reuse and overwrite the array it returned."""
    if isinstance(observation, np.ndarray):
        return observation.copy()
    if isinstance(observation, dict):
        return {key: _snapshot(value) for key, value in observation.items()}
    if isinstance(observation, tuple):
        return tuple(_snapshot(value) for value in observation)
    return observation


def _same(observation: Any) -> Any:
    return observation


def check_budget(episodes: int | None, steps: int | None) -> tuple[int | None, int | None]:
    """Validate a budget: exactly one of ``episodes`` and ``steps``, each >= 1.

    Raises
    ------
    InvalidInputError
        Neither or both are given, or one is not an int >= 1.
    """
    if (episodes is None) == (steps is None):
        raise InvalidInputError(f"episodes == {episodes!r} and steps == {steps!r}: give "
                                f"exactly one training budget (episodes or env steps)")
    if episodes is not None:
        return check_int(episodes, "episodes", min_value=1), None
    return None, check_int(steps, "steps", min_value=1)


def table_rows(env: Any, state_index: Any, n_states: int | None) -> int:
    """Rows of a Q table for ``env``: ``n_states`` if given, else the size of a Discrete
    observation space, else the ``n_cells`` of the discretiser whose bound ``cell``
    method is ``state_index``."""
    if n_states is None:
        n_states = getattr(env.observation_space, "n", None)
    if n_states is None:
        n_states = getattr(getattr(state_index, "__self__", None), "n_cells", None)
    if n_states is None:
        raise InvalidInputError(
            f"n_states is needed: the observation space {env.observation_space} is not "
            f"Discrete and state_index == {state_index!r} has no n_cells")
    return int(n_states)


def run_episodes(env: Any, agent: EpisodicAgent, *, episodes: int | None = None,
                 steps: int | None = None, seed: int | None,
                 shield: Shield | None = None,
                 state_index: Callable[[Any], Any] | None = None,
                 max_steps: int | None = None,
                 on_step: StepCallback | None = None) -> EpisodeLog:
    """Run ``agent`` in ``env`` for a budget of episodes or steps, gated by ``shield``.

    Parameters
    ----------
    env : gymnasium.Env
        Discrete actions. If ``info`` carries ``"action_mask"``, only available actions
        are proposed and permitted.
    agent : EpisodicAgent
        For example a :class:`~shieldkit.agents.TabularAgent`.
    episodes, steps : int
        The budget: exactly one of them, a number of episodes or of environment steps
        (the step budget truncates the last episode where it ends).
    seed : int or None
        Seeds the first ``env.reset`` (the agent has its own generator).
    shield : Shield or None
        Gates every executed action; None runs unshielded. It is told of every episode
        start (``shield.start_episode(observation)``) and of every executed step
        (``shield.observe(observation, action, next_observation, info=info)``).
    state_index : callable observation -> int, optional
        The agent's state of an observation (for example ``Boxes.cell``); default
        ``int``.
    max_steps : int, optional
        Truncate episodes after this many steps (besides the env's own truncation).
    on_step : callable, optional
        See :data:`~shieldkit.types.StepCallback`. The observations it receives are
        copies (an environment may overwrite the array it returned).

    Returns
    -------
    EpisodeLog
    """
    episodes, steps = check_budget(episodes, steps)
    index = state_index if state_index is not None else int
    cap = max_steps if max_steps is not None else math.inf
    left = steps if steps is not None else math.inf
    metrics = EpisodeMetrics()
    count_step, count_gate = metrics.step, metrics.gated
    perf = time.perf_counter_ns
    propose = agent.propose
    preferences = getattr(agent, "preferences", None)
    update = getattr(agent, "update", None)
    end_episode = getattr(agent, "end_episode", None)
    decide = shield.decide if shield is not None else None
    observe = shield.observe if shield is not None else None
    copy = _snapshot if on_step is not None else _same
    mask_of = _Masks()

    def choose(obs: Any, state: Any, mask: np.ndarray | None, record: bool = True) -> int:
        proposed = propose(state, mask)
        if decide is None:
            return proposed
        start = perf()
        decision = decide(obs, proposed,
                          preferences=preferences(state) if preferences is not None else None,
                          action_mask=mask)
        if record:  # the bootstrap action of a truncated episode is never executed
            count_gate(decision, perf() - start)
        return decision.action

    episode = 0
    while left > 0 and (episodes is None or episode < episodes):
        obs, info = env.reset(seed=seed if episode == 0 else None)
        obs = copy(obs)
        if shield is not None:
            shield.start_episode(obs)
        limit = min(cap, left)
        state, mask = index(obs), mask_of(info)
        action = choose(obs, state, mask)
        taken = 0
        while True:
            next_obs, reward, terminated, truncated, info = env.step(action)
            next_obs = copy(next_obs)
            taken += 1
            if observe is not None:
                observe(obs, action, next_obs, info=info)
            count_step(reward, info)
            if on_step is not None:
                on_step(obs, action, reward, next_obs, info, episode, terminated)
            next_state, next_mask = index(next_obs), mask_of(info)
            if terminated:
                if update is not None:
                    update(state, action, reward, next_state, None, True)
                break
            ending = truncated or taken >= limit
            if ending and update is None:
                break  # nothing to bootstrap: no action is drawn that is not executed
            next_action = choose(next_obs, next_state, next_mask, record=not ending)
            if update is not None:
                update(state, action, reward, next_state, next_action, False, next_mask)
            if ending:
                break  # truncation bootstraps: the update above used Q(s', a')
            obs, state, action, mask = next_obs, next_state, next_action, next_mask
        if end_episode is not None:
            end_episode()
        metrics.end_episode(bool(terminated), info)
        left -= taken
        episode += 1
    return metrics.log


def train_agent(env: Any, *, shield: Shield | None, episodes: int, seed: int,
                agent_config: AgentConfig | None = None,
                state_index: Callable[[Any], int] | None = None, n_states: int | None = None,
                max_steps: int | None = None) -> EpisodeLog:
    """Train a tabular agent (:class:`~shieldkit.agents.TabularAgent`, seeded with
    ``seed``) in ``env`` for ``episodes`` episodes, gated by ``shield``.

    ``n_states`` is the number of Q-table rows (default: ``env.observation_space.n`` or
    ``state_index.n_cells``); the other parameters are those of :func:`run_episodes`.
    """
    agent = TabularAgent(table_rows(env, state_index, n_states), env.action_space.n,
                         agent_config, seed=seed)
    return run_episodes(env, agent, episodes=episodes, seed=seed, shield=shield,
                        state_index=state_index, max_steps=max_steps)
