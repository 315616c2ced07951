"""The common safety patterns (Dwyer, Avrunin and Corbett, ICSE 1999), one line each.

Each function builds its :class:`~shieldkit.specs.Automaton` directly (small, already
minimal) and records the equivalent past-time formula in ``automaton.formula`` (the
tests check that :func:`~shieldkit.specs.compile_formula` of it gives the same automaton
and that both agree with the pattern's definition on every short trace). ``p`` and ``q``
are proposition names; "step" means one valuation of the trace.

=============================  ======================================  ======================
pattern                        violated when                           past formula
=============================  ======================================  ======================
``absence(p)``                 ``p`` holds at some step                ``G !p``
``universality(p)``            ``p`` fails at some step                ``G p``
``precedence(p, q)``           ``p`` holds before any ``q`` has        ``G (p -> O q)``
                               (``strict``: before the step of ``p``)  (``Y O q``)
``absence_after(p, q)``        ``q`` holds once ``p`` has held         ``G (O p -> !q)``
                               (``strict``: after the step of ``p``)   (``Y O p``)
``bounded_response(p, q, k)``  ``p`` holds at ``i`` and ``q`` at none  ``G (Y^k p ->
                               of the steps ``i .. i + k``             O[<=k] q)``
``bounded_existence(p, k)``    ``p`` holds at more than ``k`` steps    nested ``Y O``
``bounded_consecutive(p, k)``  ``p`` holds at more than ``k``          ``G !(p & ... &
                               consecutive steps                       Y^k p)``
=============================  ======================================  ======================

The state numbers: 0 is initial; the bad state is the last. The counters (response,
existence, consecutive) have ``k + 2`` states.
"""

from __future__ import annotations

import numpy as np

from shieldkit._validation import check_int
from shieldkit.errors import InvalidInputError
from shieldkit.specs._valuations import check_propositions
from shieldkit.specs.automaton import Automaton


def _names(*props: str) -> tuple[str, ...]:
    """Each argument checked as a proposition name (their distinctness is checked by
    the pattern, which names itself in the message)."""
    return tuple(check_propositions((p,), "a proposition")[0] for p in props)


def _letters(m: int) -> np.ndarray:
    return np.arange(2 ** m, dtype=np.int64)


def _bit(letters: np.ndarray, i: int) -> np.ndarray:
    return (letters >> i & 1).astype(bool)


def _yesterdays(p: str, k: int) -> str:
    return "Y " * k + p


def absence(p: str) -> Automaton:
    """Never ``p``: ``G !p`` (2 states)."""
    (p,) = _names(p)
    table = np.array([[0, 1], [1, 1]])
    return Automaton((p,), table, 0, [1], names=("ok", "bad"), formula=f"G !{p}")


def universality(p: str) -> Automaton:
    """Always ``p``: ``G p`` (2 states)."""
    (p,) = _names(p)
    table = np.array([[1, 0], [1, 1]])
    return Automaton((p,), table, 0, [1], names=("ok", "bad"), formula=f"G {p}")


def precedence(p: str, q: str, *, strict: bool = False) -> Automaton:
    """``p`` only after ``q``: every step where ``p`` holds is preceded by one where ``q``
    held (the same step counts unless ``strict``). ``G (p -> O q)`` (3 states: before
    ``q``, after ``q``, bad)."""
    p, q = _names(p, q)
    if p == q:
        raise InvalidInputError(f"precedence({p!r}, {q!r}): p and q must differ")
    letters = _letters(2)
    has_p, has_q = _bit(letters, 0), _bit(letters, 1)
    violates = has_p & ~has_q if not strict else has_p
    before = np.where(violates, 2, np.where(has_q, 1, 0))
    table = np.stack([before, np.ones(4, dtype=np.int64), np.full(4, 2)])
    once = "Y O" if strict else "O"
    return Automaton((p, q), table, 0, [2], names=("waiting", "released", "bad"),
                     formula=f"G ({p} -> {once} {q})")


def absence_after(p: str, q: str, *, strict: bool = False) -> Automaton:
    """After ``p``, never ``q``: no step where ``q`` holds once ``p`` has held (the step of
    ``p`` itself included unless ``strict``). ``G (O p -> !q)`` (3 states)."""
    p, q = _names(p, q)
    if p == q:
        raise InvalidInputError(f"absence_after({p!r}, {q!r}): p and q must differ")
    letters = _letters(2)
    has_p, has_q = _bit(letters, 0), _bit(letters, 1)
    before = np.where(has_p & has_q & (not strict), 2, np.where(has_p, 1, 0))
    after = np.where(has_q, 2, 1)
    table = np.stack([before, after, np.full(4, 2)])
    once = "Y O" if strict else "O"
    return Automaton((p, q), table, 0, [2], names=("before", "after", "bad"),
                     formula=f"G ({once} {p} -> !{q})")


def bounded_response(p: str, q: str, k: int) -> Automaton:
    """Every ``p`` is answered by ``q`` within ``k`` steps: if ``p`` holds at step ``i``,
    ``q`` holds at one of the steps ``i, ..., i + k``. ``G (Y^k p -> O[<=k] q)``.

    States: 0 (no pending ``p``), ``r`` in 1..k (the oldest pending ``p`` has ``r`` more
    steps for its ``q``), ``k + 1`` bad. A trace that ends while a ``p`` is pending has
    not violated the property (yet)."""
    p, q = _names(p, q)
    if p == q:
        raise InvalidInputError(f"bounded_response({p!r}, {q!r}, k): p and q must differ")
    k = check_int(k, "k", min_value=0)
    bad = k + 1
    letters = _letters(2)
    has_p, has_q = _bit(letters, 0), _bit(letters, 1)
    table = np.empty((k + 2, 4), dtype=np.int64)
    table[0] = np.where(has_q | ~has_p, 0, k if k else bad)
    for r in range(1, k + 1):
        table[r] = np.where(has_q, 0, r - 1 if r > 1 else bad)
    table[bad] = bad
    names = ("idle", *(f"{r} left" for r in range(1, k + 1)), "bad")
    return Automaton((p, q), table, 0, [bad], names=names,
                     formula=f"G ({_yesterdays(p, k)} -> O[<={k}] {q})")


def bounded_existence(p: str, k: int) -> Automaton:
    """``p`` at most ``k`` times: it holds at no more than ``k`` steps. States ``0..k``
    count the steps so far, ``k + 1`` is bad."""
    (p,) = _names(p)
    k = check_int(k, "k", min_value=0)
    counts = np.arange(k + 2)
    table = np.stack([counts, np.minimum(counts + 1, k + 1)], axis=1)
    formula = p
    for _ in range(k):
        formula = f"{p} & Y O ({formula})"
    names = (*(f"{c} seen" for c in range(k + 1)), "bad")
    return Automaton((p,), table, 0, [k + 1], names=names, formula=f"G !({formula})")


def bounded_consecutive(p: str, k: int) -> Automaton:
    """``p`` at most ``k`` steps in a row. States ``0..k`` count the current run of ``p``,
    ``k + 1`` is bad."""
    (p,) = _names(p)
    k = check_int(k, "k", min_value=0)
    runs = np.arange(k + 2)
    table = np.stack([np.where(runs > k, k + 1, 0), np.minimum(runs + 1, k + 1)], axis=1)
    formula = " & ".join(_yesterdays(p, j) for j in range(k + 1))
    names = (*(f"run {c}" for c in range(k + 1)), "bad")
    return Automaton((p,), table, 0, [k + 1], names=names, formula=f"G !({formula})")
