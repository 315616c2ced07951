"""Past-time LTL formulas: the syntax tree and its parser.

A specification is ``G phi``: the *past* formula ``phi`` holds at every step. ``phi`` is
built from propositions and

=====================  ============================================================
``true``, ``false``    the constants
``!a``, ``not a``      negation
``a & b``              conjunction (also ``and``, ``&&``)
``a | b``              disjunction (also ``or``, ``||``)
``a -> b``             implication (also ``=>``, ``implies``), right-associative
``a <-> b``            equivalence (also ``<=>``, ``iff``)
``Y a``                yesterday: ``a`` held at the previous step (false at the first)
``Z a``                weak yesterday: as ``Y``, but true at the first step
``O a``                once: ``a`` held at some step so far (now included)
``H a``                historically: ``a`` held at every step so far (now included)
``a S b``              since: ``b`` held at some step so far, and ``a`` at every step
                       after it (right-associative: ``a S b S c`` is ``a S (b S c)``)
``O[<=k] a``           bounded once: ``a`` held within the last ``k`` steps (now
                       included)
``H[<=k] a``           bounded historically: ``a`` held at each of the last ``k``
                       steps and now (fewer at the start of a trace)
=====================  ============================================================

Binding, tightest first: the unary operators, ``S``, ``&``, ``|``, ``->``, ``<->``. A
leading ``G`` is optional (``"G (p -> O q)"`` and ``"p -> O q"`` are one specification);
it takes one operand, so a compound formula after it is parenthesised (``"G p & q"`` is
an error rather than a guess). ``G`` anywhere else, and the future operators ``F``,
``X``, ``U``, ``W``, ``R``, are errors. A malformed formula raises one
:class:`FormulaSyntaxError` that gives the position and what was expected there.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.specs._valuations import RESERVED

#: The operators of the tree: name -> number of arguments.
ARITY = {"atom": 0, "true": 0, "false": 0, "not": 1, "Y": 1, "Z": 1, "O": 1, "H": 1,
         "O<=": 1, "H<=": 1, "and": 2, "or": 2, "implies": 2, "iff": 2, "S": 2}
#: The operators whose value depends on earlier steps.
TEMPORAL = frozenset({"Y", "Z", "O", "H", "O<=", "H<=", "S"})
_FUTURE = {"F": "O (once)", "X": "Y (yesterday)", "U": "S (since)", "W": "S (since)",
           "R": "S (since)"}


class FormulaSyntaxError(InvalidInputError):
    """A malformed formula: ``position`` (0-based) and ``expected`` say where and what.

    Attributes
    ----------
    text : str
        The formula.
    position : int
        Index into ``text`` of the offending token (``len(text)`` at the end).
    expected : str
        What the parser expected there.
    """

    def __init__(self, text: str, position: int, expected: str, found: str) -> None:
        self.text, self.position, self.expected = text, position, expected
        caret = " " * position + "^"
        super().__init__(f"formula syntax error at position {position}: expected "
                         f"{expected}, found {found}\n  {text}\n  {caret}")


@dataclass(frozen=True)
class Formula:
    """A node of a past-time LTL syntax tree (immutable, hashable: equal subtrees are
    one monitor variable).

    Attributes
    ----------
    op : str
        One of :data:`ARITY`'s keys.
    args : tuple of Formula
    name : str or None
        The proposition of an ``"atom"``.
    bound : int or None
        ``k`` of ``"O<="`` and ``"H<="``.
    """

    op: str
    args: tuple[Formula, ...] = ()
    name: str | None = None
    bound: int | None = None

    def atoms(self) -> frozenset[str]:
        """The propositions the formula mentions."""
        if self.op == "atom":
            return frozenset({str(self.name)})
        return frozenset().union(*(a.atoms() for a in self.args))

    def is_temporal(self) -> bool:
        """Whether any operator refers to earlier steps."""
        return self.op in TEMPORAL or any(a.is_temporal() for a in self.args)

    def __str__(self) -> str:
        """Fully parenthesised; :func:`parse` reads it back to an equal tree."""
        if self.op == "atom":
            return str(self.name)
        if self.op in ("true", "false"):
            return self.op
        if self.op == "not":
            return f"!{_wrap(self.args[0])}"
        if self.op in ("Y", "Z", "O", "H"):
            return f"{self.op} {_wrap(self.args[0])}"
        if self.op in ("O<=", "H<="):
            return f"{self.op[0]}[<={self.bound}] {_wrap(self.args[0])}"
        symbol = {"and": "&", "or": "|", "implies": "->", "iff": "<->", "S": "S"}[self.op]
        return f"{_wrap(self.args[0])} {symbol} {_wrap(self.args[1])}"


def _wrap(node: Formula) -> str:
    return str(node) if ARITY[node.op] == 0 else f"({node})"


_TOKEN = re.compile(r"\s*(?:(?P<name>[A-Za-z_][A-Za-z0-9_]*)|(?P<int>[0-9]+)|"
                    r"(?P<sym><->|<=>|->|=>|<=|&&|\|\||[()\[\]!~&|<]))")
_WORDS = {"not": "!", "and": "&", "or": "|", "implies": "->", "iff": "<->"}
_SYMBOLS = {"~": "!", "&&": "&", "||": "|", "=>": "->", "<=>": "<->"}
_START = "a proposition, 'true', 'false', '(', '!' or one of Y, Z, O, H"


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens: list[tuple[str, str, int]] = []  # (kind, value, position)
        position = 0
        while True:
            match = _TOKEN.match(text, position)
            if match is None:
                rest = text[position:]
                if not rest.strip():
                    break
                at = position + len(rest) - len(rest.lstrip())
                raise FormulaSyntaxError(text, at, "an operator, a proposition or a "
                                         "parenthesis", repr(text[at]))
            kind = str(match.lastgroup)
            value = match.group(kind)
            if kind == "name" and value in _WORDS:
                kind, value = "sym", _WORDS[value]
            elif kind == "sym":
                value = _SYMBOLS.get(value, value)
            self.tokens.append((kind, value, match.start(kind)))
            position = match.end()
        self.i = 0

    def peek(self) -> tuple[str, str, int]:
        if self.i < len(self.tokens):
            return self.tokens[self.i]
        return ("end", "", len(self.text))

    def fail(self, expected: str) -> FormulaSyntaxError:
        kind, value, position = self.peek()
        return FormulaSyntaxError(self.text, position, expected,
                                  "the end of the formula" if kind == "end" else repr(value))

    def accept(self, value: str) -> bool:
        if self.peek()[1] == value and self.peek()[0] != "end":
            self.i += 1
            return True
        return False

    def expect(self, value: str, expected: str | None = None) -> None:
        if not self.accept(value):
            raise self.fail(expected or repr(value))

    def specification(self) -> Formula:
        if self.peek()[:2] == ("name", "G"):
            self.i += 1
            node = self.unary()  # G takes one operand: "G p & q" would be ambiguous
            if self.peek()[0] != "end":
                raise self.fail("the end of the formula (G covers one operand: write "
                                "G (p & q) for a compound formula)")
            return node
        node = self.iff()
        if self.peek()[0] != "end":
            raise self.fail("an operator (&, |, ->, <->, S) or the end of the formula")
        return node

    def iff(self) -> Formula:
        node = self.implies()
        while self.accept("<->"):
            node = Formula("iff", (node, self.implies()))
        return node

    def implies(self) -> Formula:
        node = self.disjunction()
        if self.accept("->"):
            return Formula("implies", (node, self.implies()))
        return node

    def disjunction(self) -> Formula:
        node = self.conjunction()
        while self.accept("|"):
            node = Formula("or", (node, self.conjunction()))
        return node

    def conjunction(self) -> Formula:
        node = self.since()
        while self.accept("&"):
            node = Formula("and", (node, self.since()))
        return node

    def since(self) -> Formula:
        node = self.unary()
        if self.peek()[:2] == ("name", "S"):
            self.i += 1
            return Formula("S", (node, self.since()))
        return node

    def unary(self) -> Formula:
        kind, value, _ = self.peek()
        if kind == "sym" and value == "!":
            self.i += 1
            return Formula("not", (self.unary(),))
        if kind == "name" and value in ("Y", "Z", "O", "H"):
            self.i += 1
            if self.peek()[1] == "[":
                if value not in ("O", "H"):
                    raise self.fail(f"the operand of {value} (only O and H take a bound)")
                self.i += 1
                self.expect("<=", "'<=' (a bound is written O[<=k])")
                kind, number, _ = self.peek()
                if kind != "int":
                    raise self.fail("a step bound k >= 0 (an integer)")
                self.i += 1
                self.expect("]")
                return Formula(value + "<=", (self.unary(),), bound=int(number))
            return Formula(value, (self.unary(),))
        return self.primary()

    def primary(self) -> Formula:
        kind, value, _ = self.peek()
        if kind == "sym" and value == "(":
            self.i += 1
            node = self.iff()
            self.expect(")", "')' or an operator (&, |, ->, <->, S)")
            return node
        if kind == "name":
            if value in ("true", "false"):
                self.i += 1
                return Formula(value)
            if value == "G":
                raise self.fail(f"{_START}: G may only be the outermost operator (a "
                                f"specification is G of a past formula)")
            if value in _FUTURE:
                raise self.fail(f"{_START}: {value} is a future operator, not supported "
                                f"(monitors read the past; try {_FUTURE[value]})")
            if value in RESERVED:
                raise self.fail(f"{_START}: {value} is a reserved word")
            self.i += 1
            return Formula("atom", name=value)
        raise self.fail(_START)


def parse(text: Any) -> Formula:
    """The syntax tree of a past-time formula (a leading ``G`` is dropped).

    Parameters
    ----------
    text : str or Formula
        A formula in the syntax of the module docstring; a Formula is returned as is.

    Raises
    ------
    FormulaSyntaxError
        With the position and the expected token.
    """
    if isinstance(text, Formula):
        return text
    if not isinstance(text, str):
        raise InvalidInputError(f"formula == {text!r}, expected a str such as "
                                f"'G (p -> O q)'")
    return _Parser(text).specification()


def boolean_letters(guard: Any, propositions: tuple[str, ...]) -> np.ndarray:
    """The letters (bitmasks over ``propositions``) that satisfy a Boolean formula.

    Parameters
    ----------
    guard : str or Formula
        No temporal operator; every proposition must be in ``propositions``.
    propositions : tuple of str

    Returns
    -------
    ndarray of int64, shape (n_satisfying,), ascending
    """
    node = parse(guard)
    if node.is_temporal():
        raise InvalidInputError(f"guard {guard!r} has a temporal operator; an edge's guard "
                                f"is a Boolean formula over the propositions")
    unknown = node.atoms() - set(propositions)
    if unknown:
        raise InvalidInputError(f"guard {guard!r} mentions {sorted(unknown)}, not among "
                                f"the propositions {propositions!r}")
    letters = np.arange(2 ** len(propositions), dtype=np.int64)
    return letters[_evaluate(node, letters, propositions)]


def _evaluate(node: Formula, letters: np.ndarray, propositions: tuple[str, ...]
              ) -> np.ndarray:
    """A Boolean formula's truth value on each letter, shape (len(letters),)."""
    op, args = node.op, node.args
    if op == "atom":
        return (letters >> propositions.index(str(node.name)) & 1).astype(bool)
    if op in ("true", "false"):
        return np.full(letters.shape, op == "true")
    values = [_evaluate(a, letters, propositions) for a in args]
    if op == "not":
        return ~values[0]
    a, b = values
    return {"and": a & b, "or": a | b, "implies": ~a | b, "iff": a == b}[op]
