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

The table is read in one place, :class:`TransitionTable` (checked, one array entry per
outcome); :class:`TransitionTableModel` and
:meth:`shieldkit.formal.FiniteMDP.from_gymnasium` both build on it.

Example
-------
>>> import gymnasium as gym
>>> from shieldkit.envs.transition_table import TransitionTableModel, cliff_fall
>>> model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
>>> model.unsafe_actions([36.0])  # the start cell: "right" steps into the cliff
array([False,  True, False, False])
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldkit._validation import check_probability
from shieldkit.errors import InvalidInputError
from shieldkit.types import OutcomePredicate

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


def _shown(value: Any) -> str:
    """A short repr of a value, for messages."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass(frozen=True, eq=False)
class TransitionTable:
    """A Gymnasium toy-text table ``P[state][action] = [(probability, next_state,
    reward, terminated), ...]``, checked and flattened: one array entry per outcome,
    in the table's order (state, then action, then outcome).

    Build one with :meth:`read` (a table) or :meth:`from_env` (an environment). Every
    malformed entry raises :class:`~shieldkit.errors.InvalidInputError` naming it: a
    table without states or actions, states with different numbers of actions, a
    missing entry, an outcome that is not a 4-tuple, a next state outside ``[0,
    n_states)``, a probability that is not finite and >= 0, a reward that is not a
    number. An action may have no outcomes (an empty list).

    Every array is read-only.

    Attributes
    ----------
    n_states, n_actions : int
        ``len(P)`` and ``len(P[0])``, both >= 1.
    state, action : ndarray of int64, shape (m,)
        The (state, action) of each outcome.
    probability : ndarray of float64, shape (m,)
    next_state : ndarray of int64, shape (m,)
        In ``[0, n_states)``.
    reward : ndarray of float64, shape (m,)
    terminated : ndarray of bool, shape (m,)
    initial : ndarray of float64, shape (n_states,), or None
        The initial state distribution (``env.unwrapped.initial_state_distrib``,
        normalised to sum 1) when :meth:`from_env` found one.

    Examples
    --------
    >>> table = TransitionTable.read({0: {0: [(1.0, 1, 0.0, False)]},
    ...                               1: {0: [(0.5, 0, -1.0, False), (0.5, 1, 0.0, True)]}})
    >>> table.n_states, table.n_actions, table.next_state.tolist()
    (2, 1, [1, 0, 1])
    """

    n_states: int
    n_actions: int
    state: np.ndarray
    action: np.ndarray
    probability: np.ndarray
    next_state: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    initial: np.ndarray | None = None

    def __post_init__(self) -> None:
        for array in (self.state, self.action, self.probability, self.next_state,
                      self.reward, self.terminated, self.initial):
            if array is not None:
                array.setflags(write=False)

    @classmethod
    def from_env(cls, env: Any) -> TransitionTable:
        """The table ``env.unwrapped.P`` of a (possibly wrapped) toy-text environment,
        with its ``initial_state_distrib`` if it has one."""
        table = _table_of(env)
        initial = getattr(getattr(env, "unwrapped", env), "initial_state_distrib", None)
        if initial is not None:
            initial = np.asarray(initial, dtype=np.float64)
            initial = initial / initial.sum()
        return cls.read(table, name="env.unwrapped.P", initial=initial)

    @classmethod
    def read(cls, table: Mapping[int, Any] | Sequence[Any], *, name: str = "P",
             initial: np.ndarray | None = None) -> TransitionTable:
        """Check and flatten ``table`` (``P[state][action]``, states ``0 .. n - 1`` and
        the same actions ``0 .. k - 1`` in each); ``name`` is its name in messages."""
        try:
            n = len(table)
            k = len(table[0]) if n else 0
        except (TypeError, KeyError, IndexError):
            n = k = 0
        if n == 0 or k == 0:
            raise InvalidInputError(f"{name} == {_shown(table)}, expected a table "
                                    f"P[state][action] = [(prob, next_state, reward, "
                                    f"terminated), ...] with at least one state and action")
        rows: list[tuple[int, int, float, int, float, bool]] = []
        for s in range(n):
            try:
                actions = table[s]
            except (KeyError, IndexError):
                raise InvalidInputError(f"{name} must have the states 0 .. {n - 1} as keys "
                                        f"(Gymnasium's env.unwrapped.P)") from None
            if len(actions) != k:
                raise InvalidInputError(f"{name}[{s}] has {len(actions)} actions, "
                                        f"{name}[0] has {k}")
            for a in range(k):
                rows.extend((s, a, *outcome) for outcome in _outcomes(table, s, a, n, name))
        state, action, prob, next_state, reward, terminated = (
            list(zip(*rows, strict=True)) or [()] * 6)
        return cls(n, k, np.array(state, dtype=np.int64), np.array(action, dtype=np.int64),
                   np.array(prob, dtype=np.float64), np.array(next_state, dtype=np.int64),
                   np.array(reward, dtype=np.float64), np.array(terminated, dtype=bool),
                   initial)

    def __len__(self) -> int:
        """The number of outcomes, m."""
        return len(self.state)

    def __repr__(self) -> str:
        return (f"TransitionTable(n_states={self.n_states}, n_actions={self.n_actions}, "
                f"outcomes={len(self)})")

    def outcomes_where(self, predicate: OutcomePredicate) -> np.ndarray:
        """``predicate(state, action, next_state, reward)`` of every outcome, in order
        (Python ints and floats), as a bool array of shape (m,)."""
        return np.fromiter(
            (bool(predicate(s, a, s2, r)) for s, a, s2, r in zip(
                self.state.tolist(), self.action.tolist(), self.next_state.tolist(),
                self.reward.tolist(), strict=True)),
            dtype=bool, count=len(self))


def _table_of(env: Any) -> Any:
    """``env.unwrapped.P``, the raw table, or InvalidInputError naming ``env``."""
    table = getattr(getattr(env, "unwrapped", env), "P", None)
    if table is None:
        raise InvalidInputError(f"env == {env!r} has no transition table "
                                f"(env.unwrapped.P): expected a toy-text environment")
    return table


def _outcomes(table: Any, s: int, a: int, n: int, name: str
              ) -> list[tuple[float, int, float, bool]]:
    """The checked outcomes ``(prob, next_state, reward, terminated)`` of ``table[s][a]``."""
    where = f"{name}[{s}][{a}]"
    try:
        outcomes = list(table[s][a])
    except (TypeError, KeyError, IndexError) as exc:
        raise InvalidInputError(f"{where} is missing or not a list of outcomes: "
                                f"{type(exc).__name__}: {exc}") from None
    checked = []
    for outcome in outcomes:
        try:
            prob, s2, reward, terminated = outcome
        except (TypeError, ValueError):
            raise InvalidInputError(f"{where} holds {_shown(outcome)}, expected (prob, "
                                    f"next_state, reward, terminated)") from None
        if (not isinstance(s2, numbers.Integral) or isinstance(s2, bool | np.bool_)
                or not 0 <= int(s2) < n):
            raise InvalidInputError(f"{where} holds next_state == {s2!r}, expected a state "
                                    f"in [0, {n})")
        if (not isinstance(prob, numbers.Real) or isinstance(prob, bool | np.bool_)
                or not (math.isfinite(float(prob)) and float(prob) >= 0)):
            raise InvalidInputError(f"{where} holds prob == {prob!r}, expected a finite "
                                    f"probability >= 0")
        if not isinstance(reward, numbers.Real):
            raise InvalidInputError(f"{where} holds reward == {reward!r}, expected a number")
        checked.append((float(prob), int(s2), float(reward), bool(terminated)))
    return checked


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
        table = TransitionTable.read(transitions, name="transitions")
        probability = np.zeros((table.n_states, table.n_actions), dtype=np.float64)
        flagged = table.outcomes_where(unsafe)
        # unbuffered, in the table's order: the same sums as adding outcome by outcome
        np.add.at(probability, (table.state[flagged], table.action[flagged]),
                  table.probability[flagged])
        self.n_states = table.n_states
        self.n_actions = table.n_actions
        self.unsafe_probability = probability
        self.unsafe_table = probability > self.tolerance
        probability.setflags(write=False)
        self.unsafe_table.setflags(write=False)

    @classmethod
    def from_env(cls, env: Any, unsafe: OutcomePredicate, *,
                 tolerance: float = 0.0) -> TransitionTableModel:
        """The model of a (possibly wrapped) toy-text environment's table ``unwrapped.P``."""
        return cls(_table_of(env), unsafe, tolerance=tolerance)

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
