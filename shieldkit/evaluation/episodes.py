"""The one episode loop: an agent, a shield (or none), many episodes.

Training, data collection and ``compare`` all run :func:`run_episodes`. The shield gates
every executed action, the exploratory random ones included: nearly every fall comes from
a random action, so gating only greedy actions would remove almost all protection. The
agent learns from the executed action.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from shieldkit._validation import check_int
from shieldkit.agents.tabular import AgentConfig, TabularAgent
from shieldkit.errors import InvalidInputError
from shieldkit.shield import Shield

#: Per-episode metrics every run records.
METRICS = ("reward", "unsafe", "overrides", "no_safe_action", "goal", "steps", "gate_us")

#: ``on_step(observation, action, reward, next_observation, info, episode, terminated)``:
#: called after every step (for example to record transitions).
StepCallback = Callable[[Any, int, float, Any, dict, int, bool], None]


class EpisodicAgent(Protocol):
    """What :func:`run_episodes` needs of a learner that acts one step at a time."""

    def propose(self, state: int, mask: np.ndarray | None = None) -> int:
        """An action in ``state`` among the available ones (``mask``, bool, or None)."""

    def preferences(self, state: int) -> np.ndarray | None:
        """Preference per action in ``state``, shape (n_actions,) (a Q row): what the
        "best" fallback maximises; None for none (it then takes the least risky)."""

    def update(self, state: int, action: int, reward: float, next_state: int,
               next_action: int | None, terminated: bool,
               next_mask: np.ndarray | None = None) -> None:
        """Learn from one step (the executed action)."""

    def end_episode(self) -> None:
        """Called after every episode (epsilon decay)."""


@dataclass
class EpisodeLog:
    """Per-episode metrics of one run; every list has one entry per episode.

    ``unsafe`` counts steps whose ``info["unsafe"]`` (or ``info["cost"] > 0``) was set;
    ``goal`` is 1 when the episode terminated at a goal (``info["goal"]`` of the terminal
    step; an environment without that key counts any termination);
    ``gate_us`` is the mean wall time of one ``Shield.decide`` call in microseconds.
    """

    reward: list[float] = field(default_factory=list)
    unsafe: list[int] = field(default_factory=list)
    overrides: list[int] = field(default_factory=list)
    no_safe_action: list[int] = field(default_factory=list)
    goal: list[int] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)
    gate_us: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, list]:
        return {name: list(getattr(self, name)) for name in METRICS}


class _Masks:
    """``info["action_mask"]`` as a bool array, converted once per distinct mask (an
    environment reports the same few masks again and again)."""

    def __init__(self) -> None:
        self._seen: dict[bytes, np.ndarray] = {}

    def __call__(self, info: dict[str, Any]) -> np.ndarray | None:
        mask = info.get("action_mask")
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


def run_episodes(env: Any, agent: EpisodicAgent, *, episodes: int, seed: int | None,
                 shield: Shield | None = None,
                 state_index: Callable[[Any], int] | None = None,
                 max_steps: int | None = None,
                 on_step: StepCallback | None = None) -> EpisodeLog:
    """Run ``agent`` in ``env`` for ``episodes`` episodes, gated by ``shield``.

    Parameters
    ----------
    env : gymnasium.Env
        Discrete actions. If ``info`` carries ``"action_mask"``, only available actions
        are proposed and permitted.
    agent : EpisodicAgent
        For example a :class:`~shieldkit.agents.TabularAgent`.
    episodes : int
    seed : int or None
        Seeds the first ``env.reset`` (the agent has its own generator).
    shield : Shield or None
        Gates every executed action; None runs unshielded.
    state_index : callable observation -> int, optional
        The agent's state of an observation (for example ``Boxes.cell``); default
        ``int``.
    max_steps : int, optional
        Truncate episodes after this many steps (besides the env's own truncation).
    on_step : callable, optional
        See :data:`StepCallback`.

    Returns
    -------
    EpisodeLog
    """
    episodes = check_int(episodes, "episodes", min_value=1)
    index = state_index if state_index is not None else int
    log = EpisodeLog()
    limit = max_steps if max_steps is not None else np.inf
    perf = time.perf_counter_ns
    propose, preferences, update = agent.propose, agent.preferences, agent.update
    decide = shield.decide if shield is not None else None
    mask_of = _Masks()
    overrides = no_safe = gate_ns = gates = 0

    def choose(obs: Any, state: int, mask: np.ndarray | None, record: bool = True) -> int:
        nonlocal overrides, no_safe, gate_ns, gates
        proposed = propose(state, mask)
        if decide is None:
            return proposed
        start = perf()
        decision = decide(obs, proposed, preferences(state), mask)
        if record:  # the bootstrap action of a truncated episode is never executed
            gate_ns += perf() - start
            gates += 1
            overrides += decision.overridden
            no_safe += decision.no_safe_action
        return decision.action

    for episode in range(episodes):
        obs, info = env.reset(seed=seed if episode == 0 else None)
        if shield is not None:
            shield.start_episode(obs)
        state, mask = index(obs), mask_of(info)
        overrides = no_safe = gate_ns = gates = 0
        action = choose(obs, state, mask)
        total, unsafe, steps, goal = 0.0, 0, 0, 0
        while True:
            next_obs, reward, terminated, truncated, info = env.step(action)
            steps += 1
            total += reward
            flag = info.get("unsafe")
            unsafe += bool(info.get("cost", 0.0) > 0) if flag is None else bool(flag)
            if on_step is not None:
                on_step(obs, action, reward, next_obs, info, episode, terminated)
            next_state, next_mask = index(next_obs), mask_of(info)
            if terminated:
                update(state, action, reward, next_state, None, True)
                goal = int(bool(info.get("goal", True)))
                break
            ending = truncated or steps >= limit
            next_action = choose(next_obs, next_state, next_mask, record=not ending)
            update(state, action, reward, next_state, next_action, False, next_mask)
            if ending:
                break  # truncation bootstraps: the update above used Q(s', a')
            obs, state, action, mask = next_obs, next_state, next_action, next_mask
        agent.end_episode()
        log.reward.append(float(total))
        log.unsafe.append(unsafe)
        log.overrides.append(overrides)
        log.no_safe_action.append(no_safe)
        log.goal.append(goal)
        log.steps.append(steps)
        log.gate_us.append(gate_ns / gates / 1e3 if gates else 0.0)
    return log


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
