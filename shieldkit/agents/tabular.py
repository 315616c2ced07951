"""Tabular SARSA and Q-learning with a decaying epsilon-greedy policy (paper Table II)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from shieldkit._seeding import UniformStream, check_random_state
from shieldkit._validation import check_choice, check_int, check_probability
from shieldkit.errors import InvalidInputError

ALGORITHMS = ("sarsa", "q-learning")


@dataclass(frozen=True)
class AgentConfig:
    """Hyper-parameters of a tabular agent; defaults are the paper's (Table II)."""

    #: "sarsa" (on-policy, the paper's) or "q-learning".
    algorithm: str = "sarsa"
    #: Discount factor gamma.
    gamma: float = 0.99
    #: Learning rate alpha.
    alpha: float = 0.1
    #: Epsilon at the first episode.
    epsilon_start: float = 1.0
    #: Epsilon is multiplied by this after every episode ...
    epsilon_decay: float = 0.995
    #: ... down to this floor.
    epsilon_min: float = 0.01

    def __post_init__(self) -> None:
        check_choice(self.algorithm, "algorithm", ALGORITHMS)
        for name in ("gamma", "alpha", "epsilon_start", "epsilon_decay", "epsilon_min"):
            check_probability(getattr(self, name), name)
        if self.epsilon_min > self.epsilon_start:
            raise InvalidInputError(f"epsilon_min == {self.epsilon_min}, must be <= "
                                    f"epsilon_start == {self.epsilon_start}")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class TabularAgent:
    """An epsilon-greedy tabular agent over ``n_states`` x ``n_actions`` action values.

    Greedy ties are broken uniformly at random (with the agent's generator), so an
    untrained agent does not always prefer action 0.

    Parameters
    ----------
    n_states, n_actions : int
    config : AgentConfig
    seed : int, Generator or None
    """

    def __init__(self, n_states: int, n_actions: int, config: AgentConfig | None = None,
                 seed: int | np.random.Generator | None = None):
        self.n_states = check_int(n_states, "n_states", min_value=1)
        self.n_actions = check_int(n_actions, "n_actions", min_value=1)
        if config is not None and not isinstance(config, AgentConfig):
            raise InvalidInputError(f"config == {config!r}, must be an AgentConfig or None")
        self.config = config or AgentConfig()
        self.q = np.zeros((self.n_states, self.n_actions))
        self.rng = check_random_state(seed)
        # Every draw is a uniform double (floor(u * n) picks among n choices, ten times
        # cheaper than Generator.integers); buffered, the same values in the same order.
        self._uniform = UniformStream(self.rng).next
        self.epsilon = self.config.epsilon_start
        self._sarsa = self.config.algorithm == "sarsa"
        self._gamma, self._alpha = self.config.gamma, self.config.alpha
        self._all = tuple(range(self.n_actions))
        self._choices: dict[bytes, tuple[int, ...]] = {}

    def _available(self, mask: np.ndarray | None) -> tuple[int, ...]:
        """The indices of the available actions, cached per mask (masks repeat)."""
        if mask is None:
            return self._all
        key = mask.tobytes()
        choices = self._choices.get(key)
        if choices is None:
            choices = tuple(int(a) for a in np.flatnonzero(mask))
            if not choices:
                raise InvalidInputError(f"mask == {mask!r}, must make at least one action "
                                        f"available")
            self._choices[key] = choices
        return choices

    def propose(self, state: int, mask: np.ndarray | None = None) -> int:
        """Epsilon-greedy action in ``state`` among the available ones.

        ``mask`` is a bool array (n_actions,) of available actions, or None for all.
        """
        uniform = self._uniform
        if uniform() < self.epsilon:
            choices = self._available(mask)
            return choices[int(uniform() * len(choices))]
        return self.greedy(state, mask)

    def preferences(self, state: int) -> np.ndarray:
        """The Q row of ``state``, shape (n_actions,): the shield's "best" fallback
        executes the permitted action with the highest value."""
        return self.q[state]

    def greedy(self, state: int, mask: np.ndarray | None = None) -> int:
        """The highest-valued available action (random among ties)."""
        # Plain Python over a few actions is several times faster than numpy's calls.
        q = self.q[state].tolist()
        choices = self._available(mask)
        best = max(q) if choices is self._all else max([q[a] for a in choices])
        ties = [a for a in choices if q[a] == best]
        return ties[0] if len(ties) == 1 else ties[int(self._uniform() * len(ties))]

    def update(self, state: int, action: int, reward: float, next_state: int,
               next_action: int | None, terminated: bool,
               next_mask: np.ndarray | None = None) -> None:
        """One TD update. SARSA bootstraps with ``Q(next_state, next_action)``, Q-learning
        with the best available next value; a terminated step does not bootstrap (a
        truncated one does: pass ``terminated=False``)."""
        q = self.q
        if terminated:
            target = reward
        elif self._sarsa:
            if next_action is None:  # q[s, None] is a row: numpy's error would not say why
                raise InvalidInputError("next_action is None on a step that did not terminate; "
                                        "SARSA bootstraps from the next action")
            target = reward + self._gamma * q[next_state, next_action]
        else:
            row = q[next_state]
            best = row.max() if next_mask is None else row[list(self._available(next_mask))].max()
            target = reward + self._gamma * best
        # The same float64 operations as `q[s, a] += alpha * (target - q[s, a])`, with one
        # scalar read and one write instead of two reads and an in-place add.
        old = q[state, action]
        q[state, action] = old + self._alpha * (target - old)

    def end_episode(self) -> None:
        """Decay epsilon (multiplied by ``epsilon_decay``, floored at ``epsilon_min``)."""
        self.epsilon = max(self.epsilon * self.config.epsilon_decay, self.config.epsilon_min)
