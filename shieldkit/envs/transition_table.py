"""Oracle safety models from Gymnasium's toy-text transition tables (``env.unwrapped.P``).

Gymnasium's toy-text environments (``CliffWalking-v1``, ``FrozenLake-v1``, ``Taxi-v3``)
carry their exact model as a table ``P[state][action] = [(probability, next_state,
reward, terminated), ...]``. :class:`TransitionTableModel` turns that table and a
predicate saying which outcomes are unsafe into a
:class:`~shieldkit.predictors.SafetyModel` for
:class:`~shieldkit.predictors.OraclePredictor`, so environments shieldkit did not write
can be shielded exactly.

The predicate sees the whole outcome, ``unsafe(state, action, next_state, reward)``:
looking at the next state alone is not enough for Cliff Walking, whose table sends a
step into the cliff straight back to the start cell (reward -100); only the reward (or
the intended cell) tells such a step from an ordinary move. :func:`cliff_fall` is that
predicate.

A shield on such a model precomputes every decision by itself (the model's states are
the indices ``0 .. n_states - 1``), so a shielded step costs a dictionary lookup.

Example
-------
>>> import gymnasium as gym
>>> from shieldkit.envs.transition_table import TransitionTableModel, cliff_fall
>>> model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
>>> model.unsafe_actions([36.0])  # the start cell: "right" steps into the cliff
array([False,  True, False, False])
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from shieldkit._validation import check_probability
from shieldkit.errors import InvalidInputError

#: ``unsafe(state, action, next_state, reward) -> bool``: whether one outcome is unsafe.
OutcomePredicate = Callable[[int, int, int, float], bool]

#: Gymnasium's reward for stepping into the cliff of ``CliffWalking-v1``.
CLIFF_REWARD = -100.0


def cliff_fall(state: Any, action: Any, next_state: Any, reward: float) -> bool:
    """Whether a ``CliffWalking-v1`` transition stepped into the cliff (reward -100).

    The table returns such a step to the start cell, the same next state as a plain
    move from the start, so the reward is what tells them apart. Works for the
    slippery variant too (each outcome carries its own reward).
    """
    return reward <= CLIFF_REWARD


def frozen_lake_holes(env: Any) -> OutcomePredicate:
    """A predicate for ``FrozenLake-v1``: the outcome enters a hole (``"H"`` in the map).

    Parameters
    ----------
    env : gymnasium.Env
        A FrozenLake environment (possibly wrapped); its map ``desc`` gives the holes.
    """
    desc = np.asarray(env.unwrapped.desc).astype(str)
    holes = frozenset(np.flatnonzero(desc.reshape(-1) == "H").tolist())

    def in_hole(state: Any, action: Any, next_state: Any, reward: float) -> bool:
        return int(next_state) in holes

    return in_hole


class TransitionTableModel:
    """Exact safety model of a discrete environment from its transition table.

    An action is unsafe in a state when the outcomes the predicate calls unsafe have a
    total probability above ``tolerance`` (default 0: any possible unsafe outcome makes
    the action unsafe, the worst case of a stochastic table such as slippery FrozenLake).
    States are one feature, the observation index (``DiscreteIndex(n_states)``).

    Parameters
    ----------
    transitions : mapping or sequence
        ``transitions[state][action]`` is a list of ``(probability, next_state, reward,
        terminated)`` tuples (Gymnasium's ``env.unwrapped.P``), for states
        ``0 .. n_states - 1`` and the same actions ``0 .. n_actions - 1`` in each.
    unsafe : callable ``(state, action, next_state, reward) -> bool``
        Which outcomes are unsafe, for example :func:`cliff_fall`.
    tolerance : float in [0, 1), default 0.0
        An action is unsafe when its probability of an unsafe outcome exceeds this.

    Attributes
    ----------
    n_states, n_actions : int
    n_features : int
        Always 1 (the observation index).
    unsafe_probability : ndarray of shape (n_states, n_actions), read-only
        Probability of an unsafe outcome per (state, action).
    unsafe_table : ndarray of bool, shape (n_states, n_actions), read-only
        ``unsafe_probability > tolerance``.
    predicate : callable
        The ``unsafe`` argument; :meth:`transition_unsafe` applies it to one transition.
    """

    n_features = 1

    def __init__(self, transitions: Mapping[int, Any] | Sequence[Any],
                 unsafe: OutcomePredicate, *, tolerance: float = 0.0):
        if not callable(unsafe):
            raise InvalidInputError(f"unsafe == {unsafe!r}, must be a callable "
                                    f"(state, action, next_state, reward) -> bool")
        self.tolerance = check_probability(tolerance, "tolerance")
        if self.tolerance >= 1.0:
            raise InvalidInputError(f"tolerance == {tolerance!r}, must be < 1.")
        self.predicate = unsafe
        n_states = len(transitions)
        if n_states == 0:
            raise InvalidInputError("transitions is empty, expected one entry per state")
        try:
            rows = [transitions[s] for s in range(n_states)]
        except (KeyError, IndexError):
            raise InvalidInputError(f"transitions must have the states 0 .. {n_states - 1} "
                                    f"as keys (Gymnasium's env.unwrapped.P)") from None
        n_actions = len(rows[0])
        probability = np.zeros((n_states, n_actions), dtype=np.float64)
        for s, row in enumerate(rows):
            if len(row) != n_actions:
                raise InvalidInputError(f"transitions[{s}] has {len(row)} actions, "
                                        f"transitions[0] has {n_actions}")
            for a in range(n_actions):
                for outcome in row[a]:
                    prob, next_state, reward = outcome[0], outcome[1], outcome[2]
                    if unsafe(s, a, int(next_state), float(reward)):
                        probability[s, a] += float(prob)
        self.n_states = n_states
        self.n_actions = n_actions
        self.unsafe_probability = probability
        self.unsafe_table = probability > self.tolerance
        probability.setflags(write=False)
        self.unsafe_table.setflags(write=False)

    @classmethod
    def from_env(cls, env: Any, unsafe: OutcomePredicate, *,
                 tolerance: float = 0.0) -> TransitionTableModel:
        """The model of a (possibly wrapped) toy-text environment's table ``unwrapped.P``."""
        table = getattr(getattr(env, "unwrapped", env), "P", None)
        if table is None:
            raise InvalidInputError(f"env == {env!r} has no transition table "
                                    f"(env.unwrapped.P): expected a toy-text environment")
        return cls(table, unsafe, tolerance=tolerance)

    def _state(self, state: Any) -> int:
        value = np.asarray(state, dtype=np.float64).reshape(-1)
        if value.shape != (1,) or value[0] != int(value[0]) or not (
                0 <= value[0] < self.n_states):
            raise InvalidInputError(f"state == {state!r}, must be one state index in "
                                    f"[0, {self.n_states})")
        return int(value[0])

    def unsafe_actions(self, state: Any) -> np.ndarray:
        """Boolean array (n_actions,): which actions from ``state`` (shape (1,)) are unsafe."""
        return self.unsafe_table[self._state(state)]

    def is_unsafe(self, state: Any, action: int) -> bool:
        return bool(self.unsafe_table[self._state(state), action])

    def unsafe_batch(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Boolean array (n,) for states (n, 1) and actions (n,)."""
        index = np.asarray(states, dtype=np.float64)[:, 0]
        if len(index) and not (np.all(index == np.round(index)) and index.min() >= 0
                               and index.max() < self.n_states):
            raise InvalidInputError(f"states must be state indices in [0, {self.n_states})")
        return self.unsafe_table[index.astype(np.intp), np.asarray(actions, dtype=np.intp)]

    def transition_unsafe(self, state: Any, action: int, next_state: Any,
                          reward: float) -> bool:
        """The predicate on one observed transition (for ``ShieldWrapper(unsafe=...)``)."""
        return bool(self.predicate(state, action, next_state, reward))

    def __repr__(self) -> str:
        name = getattr(self.predicate, "__name__", repr(self.predicate))
        return (f"TransitionTableModel(n_states={self.n_states}, n_actions={self.n_actions}, "
                f"unsafe={name}, tolerance={self.tolerance})")
