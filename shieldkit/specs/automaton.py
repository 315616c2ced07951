"""Deterministic safety automata over atomic propositions.

A :class:`Automaton` reads one *valuation* per step: the set of atomic propositions true
at that step. Its alphabet is every valuation of its ``propositions`` (``2 ** m`` letters
for ``m`` propositions); a letter is the bitmask of a valuation, bit ``i`` standing for
``propositions[i]`` (``{"p", "r"}`` over ``("p", "q", "r")`` is ``0b101 == 5``). Every
method that takes a valuation accepts either form: a set (or any iterable) of names, or
the int bitmask.

The transition function is total and deterministic (a table of shape ``(n_states,
2 ** m)``), and the *bad* states are the violations: a run that enters one has violated
the specification, for good (the bad states are absorbing: every transition from a bad
state stays among the bad states, which the constructor checks). A trace is a *safe
prefix* while its run avoids the bad states.

The automaton starts in ``initial`` *before* the first valuation: the first letter read
is the label of the first step (for a product with an MDP, the label of the initial state;
:mod:`shieldkit.specs.product`).
"""

from __future__ import annotations

import numbers
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.specs._valuations import (
    Valuation,
    check_propositions,
    letter_of,
    show_valuation,
    valuation_of,
)


def _state(value: Any, n: int, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidInputError(f"{name} == {value!r}, expected a state in [0, {n})")
    if not 0 <= int(value) < n:
        raise InvalidInputError(f"{name} == {int(value)}, expected a state in [0, {n})")
    return int(value)


def _bad_mask(bad: Any, n: int) -> np.ndarray:
    array = np.asarray(list(bad) if isinstance(bad, set | frozenset) else bad)
    if array.dtype == np.bool_:
        if array.shape != (n,):
            raise InvalidInputError(f"bad is a bool mask of shape {array.shape}, "
                                    f"expected ({n},)")
        return array.copy()
    if array.size == 0:
        return np.zeros(n, dtype=bool)
    if array.ndim != 1 or array.dtype.kind not in "iu":
        raise InvalidInputError(f"bad == {bad!r}, expected state indices or a bool mask "
                                f"of shape ({n},)")
    mask = np.zeros(n, dtype=bool)
    for q in array.tolist():
        mask[_state(q, n, "bad")] = True
    return mask


class Automaton:
    """A deterministic safety automaton: a total transition table and absorbing bad states.

    Parameters
    ----------
    propositions : sequence of str, length m <= 16
        The atomic propositions; letter bit ``i`` is ``propositions[i]``.
    table : array-like of int, shape (n_states, 2 ** m)
        ``table[q, letter]``: the state after reading ``letter`` in ``q``.
    initial : int, default 0
        The state before the first letter.
    bad : int state indices or bool mask of shape (n_states,), default none
        The violating states; every transition from one must stay among them.
    names : sequence of str of length n_states, optional
        State names, for printing and drawing.
    formula : str, optional
        A past-time formula the automaton monitors (set by the compiler and the
        patterns), for printing.

    Attributes
    ----------
    n_states, n_letters : int
    table : ndarray of int64, shape (n_states, n_letters), read-only
    bad : ndarray of bool, shape (n_states,), read-only
    """

    def __init__(self, propositions: Sequence[str], table: Any, initial: int = 0,
                 bad: Any = (), *, names: Sequence[str] | None = None,
                 formula: str | None = None) -> None:
        self.propositions = check_propositions(propositions)
        array = np.asarray(table)
        letters = 2 ** len(self.propositions)
        if array.ndim != 2 or array.shape[1] != letters or array.shape[0] == 0:
            raise InvalidInputError(f"table has shape {array.shape}, expected (n_states >= 1,"
                                    f" {letters}): one column per valuation of "
                                    f"{self.propositions!r}")
        if array.dtype.kind not in "iu":
            raise InvalidInputError(f"table has dtype {array.dtype}, expected int states")
        n = array.shape[0]
        outside = np.argwhere((array < 0) | (array >= n))
        if len(outside):
            q, letter = (int(x) for x in outside[0])
            raise InvalidInputError(
                f"state {q} has no transition on {self._show(letter)}: table[{q}, {letter}]"
                f" == {int(array[q, letter])}, expected a state in [0, {n}) (the transition"
                f" function must be total)")
        self.table = array.astype(np.int64)
        self.initial = _state(initial, n, "initial")
        self.bad = _bad_mask(bad, n)
        leaving = np.argwhere(self.bad[:, None] & ~self.bad[self.table])
        if len(leaving):
            q, letter = (int(x) for x in leaving[0])
            raise InvalidInputError(
                f"bad state {q} moves to the good state {int(self.table[q, letter])} on "
                f"{self._show(letter)}: a violation is final, bad states must be absorbing")
        if names is not None:
            names = tuple(str(x) for x in names)
            if len(names) != n:
                raise InvalidInputError(f"names has {len(names)} entries, expected {n}")
        self.names = names
        self.formula = formula
        self.table.setflags(write=False)
        self.bad.setflags(write=False)

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_function(cls, propositions: Sequence[str], n_states: int,
                      transition: Callable[[int, frozenset[str]], int], *, initial: int = 0,
                      bad: Any = (), names: Sequence[str] | None = None) -> Automaton:
        """From ``transition(q, valuation) -> q'``, called once per state and valuation
        (``valuation`` a frozenset of the true propositions)."""
        props = check_propositions(propositions)
        if isinstance(n_states, bool) or not isinstance(n_states, numbers.Integral) \
                or n_states < 1:
            raise InvalidInputError(f"n_states == {n_states!r}, expected an int >= 1")
        table = np.empty((int(n_states), 2 ** len(props)), dtype=np.int64)
        for q in range(int(n_states)):
            for letter in range(2 ** len(props)):
                valuation = valuation_of(letter, props)
                target = transition(q, valuation)
                if isinstance(target, bool) or not isinstance(target, numbers.Integral) \
                        or not 0 <= int(target) < n_states:
                    raise InvalidInputError(
                        f"transition({q}, {show_valuation(valuation)}) == {target!r}, expected a "
                        f"state in [0, {n_states})")
                table[q, letter] = int(target)
        return cls(props, table, initial, bad, names=names)

    @classmethod
    def from_edges(cls, propositions: Sequence[str], edges: Mapping[int, Any], *,
                   n_states: int | None = None, initial: int = 0, bad: Any = (),
                   names: Sequence[str] | None = None) -> Automaton:
        """From guarded edges: ``edges[q] = [(guard, q'), ...]``, each guard a Boolean
        formula over the propositions (``"p & !q"``, ``"true"``; no temporal operator).

        Every valuation must satisfy the guard of exactly one target per state (edges to
        one target may overlap); a bad state without edges loops on itself.

        Raises
        ------
        InvalidInputError
            A state with no edge for some valuation (not total), or two targets for one
            (not deterministic): the message names the state and the valuation.
        """
        from shieldkit.specs.formula import boolean_letters

        props = check_propositions(propositions)
        if not isinstance(edges, Mapping):
            raise InvalidInputError(f"edges == {edges!r}, expected a dict state -> "
                                    f"[(guard, target), ...]")
        checked: dict[int, list[tuple[Any, Any]]] = {}
        for q, out in edges.items():
            if isinstance(q, bool) or not isinstance(q, numbers.Integral) or q < 0:
                raise InvalidInputError(f"edges has state {q!r}, expected int states >= 0")
            checked[int(q)] = []
            for entry in out:
                if not isinstance(entry, tuple | list) or len(entry) != 2:
                    raise InvalidInputError(f"edges[{q}] holds {entry!r}, expected "
                                            f"(guard, target)")
                checked[int(q)].append((entry[0], entry[1]))
        if n_states is None:
            mentioned = [*checked, *(t for out in checked.values() for _, t in out
                                     if isinstance(t, numbers.Integral))]
            n = max(int(q) for q in mentioned) + 1 if mentioned else 1
        elif isinstance(n_states, bool) or not isinstance(n_states, numbers.Integral) \
                or n_states < 1:
            raise InvalidInputError(f"n_states == {n_states!r}, expected an int >= 1")
        else:
            n = int(n_states)
        outside = [q for q in checked if q >= n]
        if outside:
            raise InvalidInputError(f"edges has state {outside[0]}, expected states in "
                                    f"[0, {n})")
        bad_mask = _bad_mask(bad, n)
        table = np.full((n, 2 ** len(props)), -1, dtype=np.int64)
        source = np.empty((n, 2 ** len(props)), dtype=object)
        for q in range(n):
            out = checked.get(q, [])
            if not out and bad_mask[q]:
                table[q] = q
                continue
            for guard, target in out:
                target = _state(target, n, f"the target of edge {guard!r} of state {q}")
                for letter in boolean_letters(guard, props).tolist():
                    if table[q, letter] not in (-1, target):
                        shown = show_valuation(valuation_of(letter, props))
                        raise InvalidInputError(
                            f"state {q} is not deterministic on {shown}: edges "
                            f"{source[q, letter]!r} -> {table[q, letter]} and {guard!r} -> "
                            f"{target}")
                    table[q, letter], source[q, letter] = target, guard
        return cls(props, table, initial, bad_mask, names=names)

    # ------------------------------------------------------------------ reading
    @property
    def n_states(self) -> int:
        return int(self.table.shape[0])

    @property
    def n_letters(self) -> int:
        return int(self.table.shape[1])

    def letter(self, valuation: Valuation) -> int:
        """The bitmask of a valuation (a set of true propositions, or the bitmask)."""
        return letter_of(valuation, self.propositions)

    def valuation(self, letter: int) -> frozenset[str]:
        """The true propositions of a letter."""
        return valuation_of(letter_of(letter, self.propositions, "letter"), self.propositions)

    def step(self, state: int, valuation: Valuation) -> int:
        """The state after reading ``valuation`` in ``state``."""
        q = _state(state, self.n_states, "state")
        return int(self.table[q, letter_of(valuation, self.propositions)])

    def run(self, trace: Iterable[Valuation], start: int | None = None) -> np.ndarray:
        """The states after each valuation of ``trace``, shape (len(trace),), from
        ``start`` (default: the initial state, which is not included)."""
        q = self.initial if start is None else _state(start, self.n_states, "start")
        states = []
        for i, valuation in enumerate(trace):
            q = int(self.table[q, letter_of(valuation, self.propositions, f"trace[{i}]")])
            states.append(q)
        return np.asarray(states, dtype=np.int64)

    def first_violation(self, trace: Iterable[Valuation]) -> int | None:
        """The index of the first valuation after which the run is in a bad state, or
        None if the trace is a safe prefix."""
        bad = np.flatnonzero(self.bad[self.run(trace)])
        return int(bad[0]) if len(bad) else None

    def is_safe_prefix(self, trace: Iterable[Valuation]) -> bool:
        """Whether the run of ``trace`` from the initial state avoids the bad states."""
        return self.first_violation(trace) is None

    def is_bad(self, state: int) -> bool:
        return bool(self.bad[_state(state, self.n_states, "state")])

    # ------------------------------------------------------------------ structure
    def reachable(self) -> np.ndarray:
        """The states reachable from the initial state, shape (n_states,), bool."""
        seen = np.zeros(self.n_states, dtype=bool)
        seen[self.initial] = True
        frontier = np.array([self.initial])
        while len(frontier):
            successors = np.unique(self.table[frontier])
            frontier = successors[~seen[successors]]
            seen[frontier] = True
        return seen

    def minimise(self) -> Automaton:
        """The minimal equivalent automaton (unreachable states removed, equivalent
        states merged by partition refinement); states are numbered in breadth-first
        order from the initial state, which becomes state 0."""
        keep = np.flatnonzero(self.reachable())
        renumber = np.full(self.n_states, -1)
        renumber[keep] = np.arange(len(keep))
        table = renumber[self.table[keep]]
        classes = np.unique(self.bad[keep], return_inverse=True)[1].ravel()  # 0..c-1
        while True:
            signature = np.concatenate([classes[:, None], classes[table]], axis=1)
            _, refined = np.unique(signature, axis=0, return_inverse=True)
            refined = refined.ravel()
            if len(np.unique(refined)) == len(np.unique(classes)):
                break
            classes = refined
        n_classes = int(classes.max()) + 1
        quotient = np.zeros((n_classes, self.n_letters), dtype=np.int64)
        quotient[classes] = classes[table]
        bad = np.zeros(n_classes, dtype=bool)
        bad[classes] = self.bad[keep]
        start = int(classes[renumber[self.initial]])
        order = _bfs_order(quotient, start)
        rank = np.empty(n_classes, dtype=np.int64)
        rank[order] = np.arange(n_classes)
        return Automaton(self.propositions, rank[quotient[order]], 0, bad[order],
                         formula=self.formula)

    def counterexample(self, other: Automaton) -> list[frozenset[str]] | None:
        """A shortest (non-empty) trace that one automaton accepts as a safe prefix and
        the other rejects, or None if they agree on every trace. Both must have the same
        propositions (in the same order)."""
        if other.propositions != self.propositions:
            raise InvalidInputError(f"the other automaton reads {other.propositions!r}, "
                                    f"this one {self.propositions!r}; expected the same")
        # breadth first over pairs of states, from the pairs after one letter (the empty
        # trace has no verdict: nothing has been read)
        Pair = tuple[int, int]
        parent: dict[Pair, tuple[Pair | None, int]] = {}
        queue: deque[Pair] = deque()

        def visit(pair: Pair | None, q: int, r: int) -> None:
            for letter in range(self.n_letters):
                nxt = (int(self.table[q, letter]), int(other.table[r, letter]))
                if nxt not in parent:
                    parent[nxt] = (pair, letter)
                    queue.append(nxt)

        visit(None, self.initial, other.initial)
        while queue:
            pair = queue.popleft()
            if self.bad[pair[0]] != other.bad[pair[1]]:
                letters = []
                node: Pair | None = pair
                while node is not None:
                    node, letter = parent[node]
                    letters.append(letter)
                return [valuation_of(x, self.propositions) for x in reversed(letters)]
            visit(pair, *pair)
        return None

    def equivalent(self, other: Automaton) -> bool:
        """Whether both automata reject exactly the same traces."""
        return self.counterexample(other) is None

    # ------------------------------------------------------------------ saving
    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable description; :meth:`from_dict` rebuilds the automaton."""
        return {"propositions": list(self.propositions), "table": self.table.tolist(),
                "initial": self.initial, "bad": np.flatnonzero(self.bad).tolist(),
                "names": None if self.names is None else list(self.names),
                "formula": self.formula}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Automaton:
        """The automaton :meth:`to_dict` described (validated as by the constructor)."""
        missing = {"propositions", "table", "initial", "bad"} - set(data)
        if missing:
            raise InvalidInputError(f"the automaton description lacks {sorted(missing)}")
        table = np.asarray(data["table"], dtype=np.int64)
        if table.ndim == 1:  # no letters survive JSON for an empty list: keep the shape
            table = table.reshape(len(table), -1)
        return cls(data["propositions"], table, data["initial"],
                   np.asarray(data["bad"], dtype=np.int64), names=data.get("names"),
                   formula=data.get("formula"))

    def to_dot(self) -> str:
        """The automaton in Graphviz's DOT language (bad states double-circled and red;
        edges labelled with simplified guards). See :mod:`shieldkit.specs.drawing`."""
        from shieldkit.specs.drawing import to_dot

        return to_dot(self)

    def draw(self, ax: Any = None, *, title: str | None = None) -> Any:
        """Draw the automaton on a matplotlib Figure (Agg canvas); returns the Figure.
        See :func:`shieldkit.specs.drawing.draw`."""
        from shieldkit.specs.drawing import draw

        return draw(self, ax, title=title)

    def _show(self, letter: int) -> str:
        return show_valuation(valuation_of(letter, self.propositions))

    def __repr__(self) -> str:
        about = f", formula={self.formula!r}" if self.formula else ""
        return (f"Automaton(propositions={self.propositions!r}, n_states={self.n_states}, "
                f"initial={self.initial}, bad={np.flatnonzero(self.bad).tolist()}{about})")


def _bfs_order(table: np.ndarray, start: int) -> np.ndarray:
    """The states of ``table`` (all reachable from ``start``) in breadth-first order."""
    seen = {start}
    order = [start]
    for q in order:
        for target in table[q].tolist():
            if target not in seen:
                seen.add(target)
                order.append(target)
    return np.asarray(order, dtype=np.int64)
