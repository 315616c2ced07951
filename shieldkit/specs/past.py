"""Compiling a past-time LTL specification ``G phi`` to a safety automaton.

The standard monitor construction (Havelund and Roşu, 2002): the truth value of ``phi``
at step ``t`` depends on the valuation at ``t`` and on a few values remembered from step
``t - 1``, one per temporal subformula:

=============  ==========================  ======================================
subformula     remembered                  now, from the memory ``m`` (initial)
=============  ==========================  ======================================
``Y a``        ``a`` at ``t - 1``          ``m`` (false)
``Z a``        ``a`` at ``t - 1``          ``m`` (true)
``O a``        ``O a`` at ``t - 1``        ``a or m`` (false)
``H a``        ``H a`` at ``t - 1``        ``a and m`` (true)
``a S b``      ``a S b`` at ``t - 1``      ``b or (a and m)`` (false)
``O[<=k] a``   steps since ``a``, capped   ``0`` if ``a`` else ``min(k + 1, m + 1)``;
               at ``k + 1``                true iff ``<= k`` (``k + 1``)
``H[<=k] a``   steps since ``not a``       as ``O[<=k] not a``, negated
=============  ==========================  ======================================

A state of the automaton is one vector of memories (the initial vector is the initial
state); reading a letter evaluates every subformula bottom-up for all letters at once
and either moves to the next memory vector or, where ``phi`` is false, to the one bad
state. Only the memory vectors reachable from the initial one are built, and the result
is minimised (:meth:`~shieldkit.specs.Automaton.minimise`) unless asked otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.specs._valuations import check_propositions
from shieldkit.specs.automaton import Automaton
from shieldkit.specs.formula import TEMPORAL, Formula, parse

#: Refuse to build more monitor states than this (a formula with many large bounds).
MAX_STATES = 100_000


class PastCompiler:
    """The monitor construction of the module docstring, one operator per method (so a
    variant can override one). :func:`compile_formula` is the entry point."""

    def compile(self, formula: Any, propositions: Sequence[str] | None = None, *,
                minimise: bool = True) -> Automaton:
        """See :func:`compile_formula`."""
        tree = parse(formula)
        atoms = tree.atoms()
        props = (tuple(sorted(atoms)) if propositions is None
                 else check_propositions(propositions))
        unknown = atoms - set(props)
        if unknown:
            raise InvalidInputError(f"the formula mentions {sorted(unknown)}, which are not "
                                    f"among propositions == {props!r}")
        nodes = _postorder(tree)
        temporal = [node for node in nodes if node.op in TEMPORAL]
        letters = np.arange(2 ** len(props), dtype=np.int64)
        start = tuple(self.initial_memory(node) for node in temporal)
        index: dict[tuple[int, ...], int] = {start: 0}
        order = [start]
        rows: list[np.ndarray] = []
        for memory in order:  # grows while iterating: breadth-first over memories
            values = self.evaluate(nodes, dict(zip(temporal, memory, strict=True)),
                                   letters, props)
            updates = np.zeros((len(letters), len(temporal)), dtype=np.int64)
            for j, node in enumerate(temporal):
                updates[:, j] = self.next_memory(node, memory[j], values)
            row = np.empty(len(letters), dtype=np.int64)
            for letter in range(len(letters)):
                if not values[tree][letter]:
                    row[letter] = -1  # the bad state, numbered last
                    continue
                nxt = tuple(updates[letter].tolist())
                if nxt not in index:
                    if len(order) >= MAX_STATES:
                        raise InvalidInputError(f"the monitor of {formula!r} has more than "
                                                f"{MAX_STATES} states; use smaller bounds")
                    index[nxt] = len(order)
                    order.append(nxt)
                row[letter] = index[nxt]
            rows.append(row)
        bad = len(order)
        table = np.vstack([*rows, np.full(len(letters), bad)])
        table[table == -1] = bad
        automaton = Automaton(props, table, 0, [bad], formula=f"G ({tree})")
        return automaton.minimise() if minimise else automaton

    # ------------------------------------------------------------------ per operator
    def initial_memory(self, node: Formula) -> int:
        """The memory of a temporal subformula before the first step."""
        if node.op in ("Z", "H"):
            return 1
        if node.op in ("O<=", "H<="):
            return int(node.bound or 0) + 1  # "longer ago than the window"
        return 0

    def evaluate(self, nodes: list[Formula], memory: dict[Formula, int],
                 letters: np.ndarray, props: tuple[str, ...]) -> dict[Formula, np.ndarray]:
        """Every subformula's value now, for each letter: ``{node: bool array of shape
        (n_letters,)}``, children before parents (``nodes`` in post-order)."""
        values: dict[Formula, np.ndarray] = {}
        for node in nodes:
            args = [values[a] for a in node.args]
            if node.op in TEMPORAL:
                values[node] = self.temporal(node, memory[node], args)
            else:
                values[node] = self.boolean(node, args, letters, props)
        return values

    def boolean(self, node: Formula, args: list[np.ndarray], letters: np.ndarray,
                props: tuple[str, ...]) -> np.ndarray:
        op = node.op
        if op == "atom":
            return (letters >> props.index(str(node.name)) & 1).astype(bool)
        if op in ("true", "false"):
            return np.full(len(letters), op == "true")
        if op == "not":
            return ~args[0]
        a, b = args
        return {"and": a & b, "or": a | b, "implies": ~a | b, "iff": a == b}[op]

    def temporal(self, node: Formula, memory: int, args: list[np.ndarray]) -> np.ndarray:
        """A temporal subformula's value now from its memory and its arguments' values."""
        op, a = node.op, args[0]
        if op in ("Y", "Z"):
            return self.yesterday(memory, a)
        if op == "O":
            return a | bool(memory)
        if op == "H":
            return a & bool(memory)
        if op == "S":
            return args[1] | (a & bool(memory))
        within = self._steps(node, memory, a) <= int(node.bound or 0)
        return within if op == "O<=" else ~within

    def yesterday(self, memory: int, now: np.ndarray) -> np.ndarray:
        """``Y a`` and ``Z a``: the remembered value of ``a``, whatever ``a`` is now."""
        return np.full(now.shape, bool(memory))

    def next_memory(self, node: Formula, memory: int, values: dict[Formula, np.ndarray]
                    ) -> np.ndarray:
        """The memory of ``node`` for the next step, per letter, shape (n_letters,)."""
        if node.op in ("Y", "Z"):
            return values[node.args[0]].astype(np.int64)
        if node.op in ("O<=", "H<="):
            return self._steps(node, memory, values[node.args[0]])
        return values[node].astype(np.int64)

    def _steps(self, node: Formula, memory: int, a: np.ndarray) -> np.ndarray:
        """Steps since the bounded operator's event (``a`` for O, ``not a`` for H) last
        happened, capped at ``k + 1``, per letter."""
        event = a if node.op == "O<=" else ~a
        cap = int(node.bound or 0) + 1
        return np.where(event, 0, min(cap, memory + 1)).astype(np.int64)


def _postorder(tree: Formula) -> list[Formula]:
    """Distinct subformulas, each after its arguments."""
    seen: dict[Formula, None] = {}

    def visit(node: Formula) -> None:
        for arg in node.args:
            visit(arg)
        seen.setdefault(node, None)

    visit(tree)
    return list(seen)


def compile_formula(formula: Any, propositions: Sequence[str] | None = None, *,
                    minimise: bool = True) -> Automaton:
    """The safety automaton of ``G formula`` (a past-time LTL formula).

    Parameters
    ----------
    formula : str or Formula
        In the syntax of :mod:`shieldkit.specs.formula`; a leading ``G`` is optional.
    propositions : sequence of str, optional
        The automaton's alphabet, a superset of the formula's propositions, in letter-bit
        order (default: the formula's propositions, sorted).
    minimise : bool, default True
        Return the minimal automaton (else one state per reachable memory vector, plus
        the bad state, numbered last).

    Returns
    -------
    Automaton
        Its bad states are exactly the runs on which ``formula`` was false at some step;
        ``formula`` holds the canonical text of the specification.

    Examples
    --------
    >>> from shieldkit.specs import compile_formula
    >>> a = compile_formula("G (pickup -> O at_station)")
    >>> a.is_safe_prefix([{"at_station"}, set(), {"pickup"}])
    True
    >>> a.is_safe_prefix([set(), {"pickup"}])
    False
    """
    return PastCompiler().compile(formula, propositions, minimise=minimise)
