"""One agent, one shield (or none), many episodes: the loop every experiment runs.

The shield gates every executed action, the exploratory random ones included: nearly
every fall comes from a random action, so gating only greedy actions would remove almost
all protection. The agent learns from the executed action.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shieldkit._validation import check_int
from shieldkit.agents.tabular import AgentConfig, TabularAgent
from shieldkit.errors import InvalidInputError
from shieldkit.shield import Shield

#: Per-episode metrics every run records.
METRICS = ("reward", "unsafe", "overrides", "no_safe_action", "goal", "steps", "gate_us")


@dataclass
class EpisodeLog:
    """Per-episode metrics of one training run; every list has one entry per episode.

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


def _mask_of(info: dict[str, Any]) -> np.ndarray | None:
    mask = info.get("action_mask")
    return None if mask is None else np.asarray(mask, dtype=bool)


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
    return n_states


def train_agent(env: Any, *, shield: Shield | None, episodes: int, seed: int,
                agent_config: AgentConfig | None = None,
                state_index: Callable[[Any], int] | None = None, n_states: int | None = None,
                max_steps: int | None = None) -> EpisodeLog:
    """Train a tabular agent in ``env`` for ``episodes`` episodes, gated by ``shield``.

    Parameters
    ----------
    env : gymnasium.Env
        Discrete actions. If ``info`` carries ``"action_mask"``, only available actions are
        proposed and permitted.
    shield : Shield or None
        Gates every executed action; None trains the unshielded baseline.
    episodes : int
    seed : int
        Seeds the agent's generator and the first ``env.reset``.
    agent_config : AgentConfig, optional
    state_index : callable observation -> int, optional
        Maps an observation to a row of the Q table (for example ``Boxes.cell``). Default:
        the observation is the index (Discrete observation spaces).
    n_states : int, optional
        Rows of the Q table; default ``env.observation_space.n`` or ``state_index.n_cells``.
    max_steps : int, optional
        Truncate episodes after this many steps (besides the env's own truncation).

    Returns
    -------
    EpisodeLog
    """
    episodes = check_int(episodes, "episodes", min_value=1)
    n_states = table_rows(env, state_index, n_states)
    index = state_index if state_index is not None else int
    agent = TabularAgent(n_states, env.action_space.n, agent_config, seed=seed)
    log = EpisodeLog()
    limit = max_steps if max_steps is not None else np.inf
    counters = {"overrides": 0, "no_safe": 0, "gate_ns": 0, "gates": 0}
    perf = time.perf_counter_ns

    def choose(obs: Any, state: int, mask: np.ndarray | None, record: bool = True) -> int:
        proposed = agent.propose(state, mask)
        if shield is None:
            return proposed
        start = perf()
        decision = shield.decide(obs, proposed, agent.q[state], mask)
        if record:  # the bootstrap action of a truncated episode is never executed
            counters["gate_ns"] += perf() - start
            counters["gates"] += 1
            counters["overrides"] += decision.overridden
            counters["no_safe"] += decision.no_safe_action
        return decision.action

    for episode in range(episodes):
        obs, info = env.reset(seed=seed if episode == 0 else None)
        state, mask = index(obs), _mask_of(info)
        for key in counters:
            counters[key] = 0
        action = choose(obs, state, mask)
        total, unsafe, steps, goal = 0.0, 0, 0, 0
        while True:
            obs, reward, terminated, truncated, info = env.step(action)
            steps += 1
            total += reward
            unsafe += bool(info.get("unsafe", info.get("cost", 0.0) > 0))
            next_state, next_mask = index(obs), _mask_of(info)
            if terminated:
                agent.update(state, action, reward, next_state, None, True)
                goal = int(bool(info.get("goal", True)))
                break
            ending = truncated or steps >= limit
            next_action = choose(obs, next_state, next_mask, record=not ending)
            agent.update(state, action, reward, next_state, next_action, False, next_mask)
            if ending:
                break  # truncation bootstraps: the update above used Q(s', a')
            state, action, mask = next_state, next_action, next_mask
        agent.end_episode()
        log.reward.append(float(total))
        log.unsafe.append(unsafe)
        log.overrides.append(counters["overrides"])
        log.no_safe_action.append(counters["no_safe"])
        log.goal.append(goal)
        log.steps.append(steps)
        log.gate_us.append(counters["gate_ns"] / counters["gates"] / 1e3 if counters["gates"]
                           else 0.0)
    return log
