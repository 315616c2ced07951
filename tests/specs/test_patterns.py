"""The patterns against their definitions, on every trace of six steps over (p, q), and
against the compiler on their recorded formulas."""

from __future__ import annotations

import pytest

from shieldkit.errors import InvalidInputError
from shieldkit.specs import (
    absence,
    absence_after,
    bounded_consecutive,
    bounded_existence,
    bounded_response,
    compile_formula,
    precedence,
    universality,
)
from tests.specs._reference import all_letter_traces, rejections

LENGTH = 6
TRACES = all_letter_traces(2, LENGTH)  # bit 0: p, bit 1: q


def _p(trace, i) -> bool:
    return bool(trace[i] & 1)


def _q(trace, i) -> bool:
    return bool(trace[i] & 2)


# Each definition: is the property violated by the prefix trace[: t + 1]?
DEFINITIONS = {
    "absence": lambda tr, t: any(_p(tr, i) for i in range(t + 1)),
    "universality": lambda tr, t: any(not _p(tr, i) for i in range(t + 1)),
    "precedence": lambda tr, t: any(_p(tr, i) and not any(_q(tr, j) for j in range(i + 1))
                                    for i in range(t + 1)),
    "precedence-strict": lambda tr, t: any(_p(tr, i) and not any(_q(tr, j) for j in range(i))
                                           for i in range(t + 1)),
    "absence-after": lambda tr, t: any(_p(tr, i) and _q(tr, j)
                                       for i in range(t + 1) for j in range(i, t + 1)),
    "absence-after-strict": lambda tr, t: any(_p(tr, i) and _q(tr, j) for i in range(t + 1)
                                              for j in range(i + 1, t + 1)),
}
for k in range(4):
    DEFINITIONS[f"response-{k}"] = lambda tr, t, k=k: any(
        _p(tr, i) and not any(_q(tr, j) for j in range(i, i + k + 1))
        for i in range(t - k + 1))
    DEFINITIONS[f"existence-{k}"] = lambda tr, t, k=k: sum(
        _p(tr, i) for i in range(t + 1)) > k
    DEFINITIONS[f"consecutive-{k}"] = lambda tr, t, k=k: any(
        all(_p(tr, j) for j in range(i, i + k + 1)) for i in range(t - k + 1))

PATTERNS = {
    "absence": lambda: absence("p"),
    "universality": lambda: universality("p"),
    "precedence": lambda: precedence("p", "q"),
    "precedence-strict": lambda: precedence("p", "q", strict=True),
    "absence-after": lambda: absence_after("p", "q"),
    "absence-after-strict": lambda: absence_after("p", "q", strict=True),
    **{f"response-{k}": (lambda k=k: bounded_response("p", "q", k)) for k in range(4)},
    **{f"existence-{k}": (lambda k=k: bounded_existence("p", k)) for k in range(4)},
    **{f"consecutive-{k}": (lambda k=k: bounded_consecutive("p", k)) for k in range(4)},
}


@pytest.mark.parametrize("name", list(PATTERNS))
def test_pattern_matches_its_definition_on_every_short_trace(name):
    automaton = PATTERNS[name]()
    # the propositions are those of the pattern's arguments; pad with q for one alphabet
    full = compile_formula(automaton.formula, ("p", "q"))
    ours = rejections(full, TRACES)
    definition = DEFINITIONS[name]
    for row, trace in enumerate(TRACES.tolist()):
        expected = [definition(trace, t) for t in range(LENGTH)]
        assert ours[row].tolist() == expected, (name, trace)
    # the directly built automaton is the compiled one, and already minimal
    assert automaton.equivalent(compile_formula(automaton.formula, automaton.propositions))
    assert automaton.minimise().n_states == automaton.n_states


def test_the_definitions_are_not_trivial():
    """Every definition is violated by some and satisfied by other traces of six steps."""
    for name, definition in DEFINITIONS.items():
        verdicts = {definition(trace, LENGTH - 1) for trace in TRACES.tolist()}
        assert verdicts == {True, False}, name


def test_pattern_sizes_and_names():
    assert bounded_response("p", "q", 3).n_states == 5
    assert bounded_existence("p", 2).names == ("0 seen", "1 seen", "2 seen", "bad")
    assert precedence("p", "q").names == ("waiting", "released", "bad")
    assert bounded_consecutive("p", 1).formula == "G !(p & Y p)"
    assert bounded_response("p", "q", 2).formula == "G (Y Y p -> O[<=2] q)"


@pytest.mark.parametrize("call", [
    lambda: precedence("p", "p"),
    lambda: absence_after("p", "p"),
    lambda: bounded_response("p", "p", 1),
])
def test_two_propositions_must_differ(call):
    with pytest.raises(InvalidInputError, match="must differ"):
        call()


def test_bad_arguments():
    with pytest.raises(InvalidInputError, match=r"k == -1, must be >= 0"):
        bounded_existence("p", -1)
    with pytest.raises(InvalidInputError, match="reserved"):
        absence("G")
