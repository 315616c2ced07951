"""Labellers: which atomic propositions are true at a step.

**The convention** (one for the whole package): the valuation of a step is the label of
the step's *outcome*, the state *entered*; the automaton reads it after the step. At the
start of an episode it reads the label of the initial observation
(:meth:`Labeller.initial_label`). So for a :class:`~shieldkit.formal.FiniteMDP` a state
label ``"goal"`` on cell 15 is read when the agent steps into cell 15 (or starts there).

A labeller declares the ``propositions`` it can produce; producing another name is an
error, and a specification that reads a proposition the labeller does not declare is an
error when the two are combined (:class:`~shieldkit.specs.Monitor`), never a silent
"false".

- :class:`StateLabels`: per state of a finite MDP (a dict proposition -> states, or a
  function of the state); the runtime label of a step is that of ``next_observation``;
- :class:`TransitionLabels`: a function of (state, action, next state), for events of a
  step rather than of a state;
- :class:`StepLabels`: any function ``(observation, action, next_observation, info)``,
  for any Gymnasium environment (run time only: it cannot label an MDP's outcomes).

Grid helpers: :func:`grid_labels`, :func:`frozen_lake_labels`,
:func:`cliff_walking_labels`.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.formal._inputs import state_set
from shieldkit.specs._valuations import check_propositions, letter_of

if TYPE_CHECKING:
    from shieldkit.formal.mdp import FiniteMDP


class Labeller:
    """Base class: a map from a step to the set of its true propositions.

    Subclasses implement :meth:`label` (and :meth:`initial_label`); those that can label
    a finite MDP also implement :meth:`outcome_letters` and :meth:`initial_letters`.

    Attributes
    ----------
    propositions : tuple of str
        The names this labeller may produce, in letter-bit order.
    """

    propositions: tuple[str, ...] = ()

    def label(self, observation: Any, action: Any, next_observation: Any,
              info: Any = None) -> frozenset[str]:
        """The propositions true at the step ``observation --action--> next_observation``
        (the label of the state entered)."""
        raise NotImplementedError

    def initial_label(self, observation: Any, info: Any = None) -> frozenset[str]:
        """The propositions true at the first observation of an episode."""
        raise NotImplementedError

    def __call__(self, observation: Any, action: Any, next_observation: Any,
                 info: Any = None) -> frozenset[str]:
        return self.label(observation, action, next_observation, info)

    def outcome_letters(self, mdp: FiniteMDP) -> np.ndarray:
        """The letter (bitmask over ``propositions``) of every stored outcome of
        ``mdp.transitions`` that enters a state, in storage order; shape (nnz,), int64
        (entries of the FAIL and DONE columns are 0 and never read)."""
        raise InvalidInputError(f"{type(self).__name__} labels run-time steps only; a "
                                f"FiniteMDP product needs StateLabels or TransitionLabels")

    def initial_letters(self, mdp: FiniteMDP) -> np.ndarray:
        """The letter of every state as an initial state, shape (n_states,), int64."""
        raise InvalidInputError(f"{type(self).__name__} labels run-time steps only; a "
                                f"FiniteMDP product needs StateLabels or TransitionLabels")

    def _checked(self, names: Any, where: str) -> frozenset[str]:
        """``names`` as a frozenset of declared propositions, or raise."""
        if isinstance(names, str) or not isinstance(names, Iterable):
            raise InvalidInputError(f"{where} returned {names!r}, expected a set of "
                                    f"proposition names")
        out = frozenset(names)
        undeclared = out - set(self.propositions)
        if undeclared:
            raise InvalidInputError(f"{where} returned {sorted(undeclared)}, not declared "
                                    f"in propositions == {self.propositions!r}")
        return out


def _state_index(observation: Any, n_states: int | None, name: str) -> int:
    if isinstance(observation, np.ndarray) and observation.shape == ():
        observation = observation.item()
    bound = "" if n_states is None else f" in [0, {n_states})"
    if isinstance(observation, bool) or not isinstance(observation, numbers.Integral):
        raise InvalidInputError(f"{name} == {observation!r}, expected a state index{bound}")
    index = int(observation)
    if index < 0 or (n_states is not None and index >= n_states):
        raise InvalidInputError(f"{name} == {index}, expected a state index{bound}")
    return index


class StateLabels(Labeller):
    """Labels per state of a finite MDP.

    Parameters
    ----------
    labels : dict str -> states, or callable ``state -> iterable of str``
        Per proposition, its states: a bool mask of shape (n_states,) or int indices; or
        a function giving the true propositions of a state index.
    propositions : sequence of str, optional
        The declared propositions (default: the keys of ``labels``, in order; required
        for a function).
    n_states : int, optional
        Checked against the MDP (and the masks) if given.

    Attributes
    ----------
    propositions : tuple of str
    """

    def __init__(self, labels: Mapping[str, Any] | Callable[[int], Iterable[str]], *,
                 propositions: Iterable[str] | None = None, n_states: int | None = None
                 ) -> None:
        if callable(labels) and not isinstance(labels, Mapping):
            if propositions is None:
                raise InvalidInputError("StateLabels of a function needs propositions=... "
                                        "(the names it may return)")
            self._function: Callable[[int], Iterable[str]] | None = labels
            self._sets: dict[str, Any] = {}
        elif isinstance(labels, Mapping):
            self._function = None
            # sets become sorted index lists: state_set checks lists, not sets
            self._sets = {prop: sorted(v) if isinstance(v, set | frozenset) else v
                          for prop, v in labels.items()}
            extra = set(labels) - set(propositions if propositions is not None else labels)
            if extra:
                raise InvalidInputError(f"labels has {sorted(extra)}, not declared in "
                                        f"propositions == {tuple(propositions or ())!r}")
        else:
            raise InvalidInputError(f"labels == {labels!r}, expected a dict proposition -> "
                                    f"states or a function state -> propositions")
        self.propositions = check_propositions(
            tuple(self._sets) if propositions is None else propositions)
        self.n_states = n_states
        self._members = {prop: _members(states, prop) for prop, states in self._sets.items()}
        self._cache: dict[int, np.ndarray] = {}
        self._known: dict[int, frozenset[str]] = {}  # of_state's answers (sets only)

    def state_letters(self, n_states: int) -> np.ndarray:
        """The letter of every state, shape (n_states,), int64."""
        if self.n_states is not None and n_states != self.n_states:
            raise InvalidInputError(f"the MDP has {n_states} states, these labels are for "
                                    f"n_states == {self.n_states}")
        if n_states not in self._cache:
            letters = np.zeros(n_states, dtype=np.int64)
            if self._function is not None:
                for s in range(n_states):
                    names = self._checked(self._function(s), f"labels({s})")
                    letters[s] = letter_of(names, self.propositions)
            else:
                for prop, states in self._sets.items():
                    mask = state_set(states, n_states, f"labels[{prop!r}]")
                    letters[mask] |= 1 << self.propositions.index(prop)
            letters.setflags(write=False)
            self._cache[n_states] = letters
        return self._cache[n_states]

    def of_state(self, state: Any) -> frozenset[str]:
        """The propositions true in a state."""
        if state.__class__ is int and state in self._known:
            return self._known[state]  # the per-step path at run time
        s = _state_index(state, self.n_states, "state")
        if self._function is not None:
            return self._checked(self._function(s), f"labels({s})")
        self._known[s] = frozenset(p for p, members in self._members.items() if s in members)
        return self._known[s]

    def label(self, observation: Any, action: Any, next_observation: Any,
              info: Any = None) -> frozenset[str]:
        return self.of_state(next_observation)

    def initial_label(self, observation: Any, info: Any = None) -> frozenset[str]:
        return self.of_state(observation)

    def outcome_letters(self, mdp: FiniteMDP) -> np.ndarray:
        letters = self.state_letters(mdp.n_states)
        columns = mdp.transitions.indices
        return np.where(columns < mdp.n_states,
                        letters[np.minimum(columns, mdp.n_states - 1)], 0)

    def initial_letters(self, mdp: FiniteMDP) -> np.ndarray:
        return self.state_letters(mdp.n_states)


def _members(states: Any, prop: str) -> frozenset[int]:
    """The states of one proposition (a bool mask or int indices) as a set."""
    array = np.asarray(list(states) if isinstance(states, set | frozenset) else states)
    if array.dtype == np.bool_ and array.ndim == 1:
        return frozenset(np.flatnonzero(array).tolist())
    if array.size == 0:
        return frozenset()
    if array.ndim != 1 or array.dtype.kind not in "iu":
        raise InvalidInputError(f"labels[{prop!r}] == {states!r}, expected a bool mask or "
                                f"int state indices")
    return frozenset(array.tolist())


class TransitionLabels(Labeller):
    """Labels of a step from ``function(state, action, next_state) -> iterable of str``.

    Parameters
    ----------
    function : callable
        Called with int state indices (and the int action) per outcome of an MDP, and at
        run time with the observations.
    propositions : sequence of str
        The names it may return.
    initial : callable ``state -> iterable of str``, optional
        The label of an initial state (default: no proposition is true).
    """

    def __init__(self, function: Callable[[Any, Any, Any], Iterable[str]],
                 propositions: Iterable[str], *,
                 initial: Callable[[Any], Iterable[str]] | None = None) -> None:
        if not callable(function) or (initial is not None and not callable(initial)):
            raise InvalidInputError("TransitionLabels needs callables: function(state, "
                                    "action, next_state) and initial(state)")
        self.function, self.initial = function, initial
        self.propositions = check_propositions(propositions)

    def label(self, observation: Any, action: Any, next_observation: Any,
              info: Any = None) -> frozenset[str]:
        return self._checked(self.function(observation, action, next_observation),
                             "TransitionLabels.function")

    def initial_label(self, observation: Any, info: Any = None) -> frozenset[str]:
        if self.initial is None:
            return frozenset()
        return self._checked(self.initial(observation), "TransitionLabels.initial")

    def outcome_letters(self, mdp: FiniteMDP) -> np.ndarray:
        matrix, n, k = mdp.transitions, mdp.n_states, mdp.n_actions
        letters = np.zeros(matrix.nnz, dtype=np.int64)
        rows = np.repeat(np.arange(n * k), np.diff(matrix.indptr))
        for e in np.flatnonzero(matrix.indices < n).tolist():
            s, a = divmod(int(rows[e]), k)
            names = self.label(s, a, int(matrix.indices[e]))
            letters[e] = letter_of(names, self.propositions)
        return letters

    def initial_letters(self, mdp: FiniteMDP) -> np.ndarray:
        return np.array([letter_of(self.initial_label(s), self.propositions)
                         for s in range(mdp.n_states)], dtype=np.int64)


class StepLabels(Labeller):
    """Labels of a run-time step from ``function(observation, action, next_observation,
    info) -> iterable of str``, for any environment.

    Parameters
    ----------
    function : callable
    propositions : sequence of str
        The names it may return.
    initial : callable ``(observation, info) -> iterable of str``, optional
        The label of the first observation (default: no proposition is true).
    """

    def __init__(self, function: Callable[[Any, Any, Any, Any], Iterable[str]],
                 propositions: Iterable[str], *,
                 initial: Callable[[Any, Any], Iterable[str]] | None = None) -> None:
        if not callable(function) or (initial is not None and not callable(initial)):
            raise InvalidInputError("StepLabels needs callables: function(observation, "
                                    "action, next_observation, info) and initial("
                                    "observation, info)")
        self.function, self.initial = function, initial
        self.propositions = check_propositions(propositions)

    def label(self, observation: Any, action: Any, next_observation: Any,
              info: Any = None) -> frozenset[str]:
        return self._checked(self.function(observation, action, next_observation, info),
                             "StepLabels.function")

    def initial_label(self, observation: Any, info: Any = None) -> frozenset[str]:
        if self.initial is None:
            return frozenset()
        return self._checked(self.initial(observation, info), "StepLabels.initial")


# ---------------------------------------------------------------------- grids
def _cells(cells: Any, n_rows: int, n_cols: int, name: str) -> list[int]:
    out = []
    for cell in cells:
        if isinstance(cell, tuple | list) and len(cell) == 2:
            r, c = (int(x) for x in cell)
            if not (0 <= r < n_rows and 0 <= c < n_cols):
                raise InvalidInputError(f"{name} holds cell {tuple(cell)!r}, outside the "
                                        f"{n_rows} x {n_cols} grid")
            out.append(r * n_cols + c)
        else:
            out.append(_state_index(cell, n_rows * n_cols, f"a cell of {name}"))
    return out


def grid_labels(n_rows: int, n_cols: int, regions: Mapping[str, Iterable[Any]]
                ) -> StateLabels:
    """Labels of the cells of a grid world whose state is ``row * n_cols + col``.

    Parameters
    ----------
    n_rows, n_cols : int
    regions : dict str -> cells
        Per proposition, its cells as ``(row, col)`` pairs or state indices.
    """
    return StateLabels({prop: _cells(cells, n_rows, n_cols, f"regions[{prop!r}]")
                        for prop, cells in regions.items()}, n_states=n_rows * n_cols)


#: FrozenLake's map letters and the propositions they become.
FROZEN_LAKE_TILES = {"S": "start", "F": "frozen", "H": "hole", "G": "goal"}


def frozen_lake_labels(map_or_env: Any, regions: Mapping[str, Iterable[Any]] | None = None
                       ) -> StateLabels:
    """Labels of a FrozenLake map: ``"start"``, ``"frozen"``, ``"hole"``, ``"goal"`` by
    tile, plus named ``regions`` (``(row, col)`` pairs or state indices).

    Parameters
    ----------
    map_or_env : gymnasium.Env or sequence of str
        A FrozenLake environment (its ``unwrapped.desc``) or a map such as
        ``["SFFF", "FHFH", "FFFH", "HFFG"]``.
    regions : dict str -> cells, optional
    """
    desc = getattr(getattr(map_or_env, "unwrapped", map_or_env), "desc", map_or_env)
    tiles = np.asarray([[c.decode() if isinstance(c, bytes) else str(c) for c in row]
                        for row in desc])
    if tiles.ndim != 2:
        raise InvalidInputError(f"map == {map_or_env!r}, expected rows of equal length")
    n_rows, n_cols = tiles.shape
    sets: dict[str, Any] = {name: np.flatnonzero(tiles.ravel() == tile).tolist()
                            for tile, name in FROZEN_LAKE_TILES.items()}
    for prop, cells in (regions or {}).items():
        if prop in sets:
            raise InvalidInputError(f"regions has {prop!r}, which names a tile already")
        sets[prop] = _cells(cells, n_rows, n_cols, f"regions[{prop!r}]")
    return StateLabels(sets, n_states=n_rows * n_cols)


def cliff_walking_labels(regions: Mapping[str, Iterable[Any]] | None = None, *,
                         n_rows: int = 4, n_cols: int = 12) -> StateLabels:
    """Labels of Gymnasium's Cliff Walking grid: ``"start"`` (bottom left), ``"goal"``
    (bottom right), ``"edge"`` (the cells just above the cliff, from which a step down
    falls), plus named ``regions``. A fall itself is not a state (it returns to the start):
    make it the MDP's unsafe outcome (``cliff_fall``)."""
    start, goal = (n_rows - 1) * n_cols, n_rows * n_cols - 1
    sets: dict[str, Any] = {"start": [start], "goal": [goal],
                            "edge": list(range((n_rows - 2) * n_cols + 1,
                                               (n_rows - 1) * n_cols - 1))}
    for prop, cells in (regions or {}).items():
        if prop in sets:
            raise InvalidInputError(f"regions has {prop!r}, which is a built-in label")
        sets[prop] = _cells(cells, n_rows, n_cols, f"regions[{prop!r}]")
    return StateLabels(sets, n_states=n_rows * n_cols)

