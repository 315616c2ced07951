"""Propositions, valuations and letters: the alphabet every specification reads.

A *valuation* is the set of atomic propositions true at one step. Over an ordered tuple
of propositions ``(p_0, ..., p_{m-1})`` it is also a *letter*, the int bitmask with bit
``i`` set iff ``p_i`` is true, so ``{"p", "r"}`` over ``("p", "q", "r")`` is
``0b101 == 5`` and the alphabet is ``range(2 ** m)``. The helpers here convert between
the two forms, check names, and re-express letters over another tuple of propositions
(:func:`project`, vectorised: a labeller's letters become an automaton's).
"""

from __future__ import annotations

import numbers
import re
from collections.abc import Iterable
from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError

#: A valuation: the names of the true propositions, or their bitmask.
Valuation = Iterable[str] | int
#: At most this many propositions (the table has 2 ** m columns).
MAX_PROPOSITIONS = 16
#: Words the formula language reserves; no proposition may be named so.
RESERVED = frozenset({"true", "false", "not", "and", "or", "implies", "iff",
                      "Y", "Z", "O", "H", "S", "G", "F", "X", "U", "W", "R"})
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def check_propositions(propositions: Any, name: str = "propositions") -> tuple[str, ...]:
    """``propositions`` as a tuple of distinct names usable in a formula, or raise."""
    if isinstance(propositions, str) or not isinstance(propositions, Iterable):
        raise InvalidInputError(f"{name} == {propositions!r}, expected a sequence of "
                                f"proposition names such as ('p', 'q')")
    names = tuple(propositions)
    for prop in names:
        if not isinstance(prop, str) or not _NAME.match(prop) or prop in RESERVED:
            raise InvalidInputError(
                f"{name} holds {prop!r}, expected identifiers ([A-Za-z_][A-Za-z0-9_]*) "
                f"other than the reserved words {sorted(RESERVED)}")
    if len(set(names)) != len(names):
        twice = next(p for p in names if names.count(p) > 1)
        raise InvalidInputError(f"{name} == {names!r} names {twice!r} twice")
    if len(names) > MAX_PROPOSITIONS:
        raise InvalidInputError(f"{name} has {len(names)} names, at most "
                                f"{MAX_PROPOSITIONS} are supported (2 ** m letters)")
    return names


def letter_of(valuation: Any, propositions: tuple[str, ...], name: str = "valuation") -> int:
    """The bitmask of ``valuation`` over ``propositions`` (bit i: ``propositions[i]``)."""
    m = len(propositions)
    if isinstance(valuation, numbers.Integral) and not isinstance(valuation, bool):
        letter = int(valuation)
        if not 0 <= letter < 2 ** m:
            raise InvalidInputError(f"{name} == {letter}, expected a bitmask in [0, {2 ** m})"
                                    f" over the {m} propositions {propositions!r}")
        return letter
    if isinstance(valuation, str) or not isinstance(valuation, Iterable):
        raise InvalidInputError(f"{name} == {valuation!r}, expected the set of true "
                                f"propositions (such as {{'p'}}) or its int bitmask")
    letter = 0
    for prop in valuation:
        try:
            letter |= 1 << propositions.index(prop)
        except ValueError:
            raise InvalidInputError(f"{name} holds {prop!r}, which is not one of the "
                                    f"propositions {propositions!r}") from None
    return letter


def valuation_of(letter: int, propositions: tuple[str, ...]) -> frozenset[str]:
    """The set of true propositions of a bitmask."""
    return frozenset(p for i, p in enumerate(propositions) if letter >> i & 1)


def show_valuation(valuation: frozenset[str]) -> str:
    """A valuation for messages: ``{p, q}``, or ``{} (nothing true)``."""
    return "{" + ", ".join(sorted(valuation)) + "}" if valuation else "{} (nothing true)"


def project(letters: np.ndarray, source: tuple[str, ...], target: tuple[str, ...]
            ) -> np.ndarray:
    """Letters over ``source`` re-expressed over ``target`` (every name of ``target`` must
    be in ``source``; the other names of ``source`` are dropped).

    Parameters
    ----------
    letters : ndarray of int, any shape
    source, target : tuple of str

    Returns
    -------
    ndarray of int64, the shape of ``letters``
    """
    letters = np.asarray(letters, dtype=np.int64)
    out = np.zeros(letters.shape, dtype=np.int64)
    for i, prop in enumerate(target):
        out |= ((letters >> source.index(prop)) & 1) << i
    return out
