"""Automata: validation, running, minimising, comparing, saving, printing, drawing."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from shieldkit.errors import InvalidInputError
from shieldkit.specs import Automaton, absence, compile_formula, precedence
from tests.specs._reference import all_letter_traces, automata, rejections

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
#: Every trace of 5 steps over two propositions; the verdicts after each step cover every
#: shorter trace (a prefix).
TRACES = all_letter_traces(2, 5)


def never_p() -> Automaton:
    return Automaton(["p"], [[0, 1], [1, 1]], 0, [1])


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize(("args", "kwargs", "message"), [
    ((["p"], [[0, 1], [1, 2]]), {}, r"state 1 has no transition on \{p\}: table\[1, 1\] == 2"),
    ((["p"], [[0, -1]]), {}, r"state 0 has no transition on \{p\}"),
    ((["p"], [[0, 1, 0], [1, 1, 1]]), {}, r"shape \(2, 3\), expected \(n_states >= 1, 2\)"),
    ((["p"], [[0.0, 1.0], [1.0, 1.0]]), {}, "dtype float64, expected int"),
    ((["p"], [[0, 1], [0, 1]]), {"bad": [1]}, r"bad state 1 moves to the good state 0 on"
                                               r" \{\} \(nothing true\)"),
    ((["p"], [[0, 0]]), {"initial": 1}, r"initial == 1, expected a state in \[0, 1\)"),
    ((["p"], [[0, 0]]), {"bad": [3]}, r"bad == 3, expected a state in \[0, 1\)"),
    ((["p", "p"], np.zeros((1, 4), int)), {}, "names 'p' twice"),
    ((["G"], [[0, 0]]), {}, "reserved words"),
    ((["p q"], [[0, 0]]), {}, "expected identifiers"),
    (("p", [[0, 0]]), {}, "expected a sequence of proposition names"),
    ((["p"], [[0, 0]]), {"names": ["a", "b"]}, "names has 2 entries, expected 1"),
])
def test_invalid_automata_name_the_problem(args, kwargs, message):
    with pytest.raises(InvalidInputError, match=message):
        Automaton(*args, **kwargs)


def test_too_many_propositions():
    with pytest.raises(InvalidInputError, match="at most 16"):
        Automaton([f"p{i}" for i in range(17)], np.zeros((1, 1), dtype=int))


def test_from_edges():
    a = Automaton.from_edges(["p", "q"], {0: [("!p | q", 0), ("p & !q", 1)]}, bad=[1])
    assert a.n_states == 2 and a.table.tolist() == [[0, 1, 0, 0], [1, 1, 1, 1]]
    # overlapping guards to one target are fine
    b = Automaton.from_edges(["p"], {0: [("p", 0), ("true", 0)]})
    assert b.table.tolist() == [[0, 0]]


def test_from_edges_names_the_state_and_label_of_a_gap_or_a_clash():
    with pytest.raises(InvalidInputError, match=r"state 0 has no transition on \{p, q\}"):
        Automaton.from_edges(["p", "q"], {0: [("!p", 0), ("p & !q", 1)], 1: [("true", 1)]})
    with pytest.raises(InvalidInputError, match=r"state 0 is not deterministic on \{p\}: "
                                                r"edges 'p' -> 0 and 'true' -> 1"):
        Automaton.from_edges(["p"], {0: [("p", 0), ("true", 1)], 1: [("true", 1)]})
    with pytest.raises(InvalidInputError, match="temporal operator"):
        Automaton.from_edges(["p"], {0: [("Y p", 0)]})
    with pytest.raises(InvalidInputError, match="expected a state in"):
        Automaton.from_edges(["p"], {0: [("true", 5)]}, n_states=2)
    with pytest.raises(InvalidInputError, match=r"expected \(guard, target\)"):
        Automaton.from_edges(["p"], {0: ["true"]})


def test_from_function():
    a = Automaton.from_function(["p"], 3, lambda q, v: min(q + ("p" in v), 2), bad=[2])
    assert a.table.tolist() == [[0, 1], [1, 2], [2, 2]]
    with pytest.raises(InvalidInputError, match=r"transition\(0, \{p\}\) == 7"):
        Automaton.from_function(["p"], 2, lambda q, v: 7 if v else 0)


# ---------------------------------------------------------------------- running
def test_step_run_and_prefixes():
    a = never_p()
    assert a.step(0, set()) == 0 and a.step(0, {"p"}) == 1 and a.step(0, 1) == 1
    np.testing.assert_array_equal(a.run([set(), {"p"}, set()]), [0, 1, 1])
    assert a.run([]).shape == (0,)
    assert a.is_safe_prefix([set(), set()]) and not a.is_safe_prefix([{"p"}])
    assert a.first_violation([set(), {"p"}]) == 1 and a.first_violation([]) is None
    assert a.letter({"p"}) == 1 and a.valuation(1) == {"p"} and a.valuation(0) == set()
    with pytest.raises(InvalidInputError, match=r"holds 'r', which is not one of"):
        a.step(0, {"r"})
    with pytest.raises(InvalidInputError, match=r"expected the set of true propositions"):
        a.step(0, "p")  # a string is not a set of names
    with pytest.raises(InvalidInputError, match=r"valuation == 2, expected a bitmask"):
        a.step(0, 2)
    with pytest.raises(InvalidInputError, match=r"state == 5"):
        a.step(5, set())


# ---------------------------------------------------------------------- structure
def rejects(a: Automaton, trace) -> bool:
    return not a.is_safe_prefix(trace)


@SETTINGS
@given(automata(max_states=5))
def test_minimise_keeps_the_language_and_is_minimal(a):
    small = a.minimise()
    np.testing.assert_array_equal(rejections(small, TRACES), rejections(a, TRACES))
    assert small.n_states <= a.n_states and small.initial == 0
    assert small.reachable().all()
    # minimal: no two of its states are equivalent (one is bad and the other not, or
    # some trace from them tells them apart)
    for q, r in itertools.combinations(range(small.n_states), 2):
        left = Automaton(small.propositions, small.table, q, small.bad)
        right = Automaton(small.propositions, small.table, r, small.bad)
        assert small.bad[q] != small.bad[r] or not left.equivalent(right), (q, r)


@SETTINGS
@given(automata(), automata())
def test_counterexample_is_a_shortest_distinguishing_trace(a, b):
    found = a.counterexample(b)
    differ = (rejections(a, TRACES) != rejections(b, TRACES)).any(axis=0)
    if found is None:
        assert not differ.any()  # equivalent: no trace of <= 5 steps tells them apart
    else:
        assert rejects(a, found) != rejects(b, found)
        # shortest: no shorter trace differs
        assert not differ[:len(found) - 1].any()
        assert len(found) > len(differ) or differ[len(found) - 1]


def test_counterexample_needs_the_same_propositions():
    with pytest.raises(InvalidInputError, match="expected the same"):
        absence("p").counterexample(absence("q"))


def test_reachable():
    a = Automaton(["p"], [[0, 0], [1, 2], [2, 2]], 0, [2])
    assert a.reachable().tolist() == [True, False, False]
    assert a.minimise().n_states == 1


# ---------------------------------------------------------------------- saving, printing
@SETTINGS
@given(automata())
def test_to_dict_round_trips_through_json(a):
    back = Automaton.from_dict(json.loads(json.dumps(a.to_dict())))
    np.testing.assert_array_equal(back.table, a.table)
    np.testing.assert_array_equal(back.bad, a.bad)
    assert (back.propositions, back.initial) == (a.propositions, a.initial)


def test_from_dict_validates():
    with pytest.raises(InvalidInputError, match=r"lacks \['table'\]"):
        Automaton.from_dict({"propositions": ["p"], "initial": 0, "bad": []})
    data = never_p().to_dict()
    data["table"][1] = [1, 0]
    with pytest.raises(InvalidInputError, match="bad state 1 moves to the good state 0"):
        Automaton.from_dict(data)


def test_to_dot():
    dot = precedence("p", "q").to_dot()
    assert dot.startswith("digraph automaton {") and dot.rstrip().endswith("}")
    assert "init -> q0;" in dot
    assert 'q2 [shape=doublecircle, color=red, fontcolor=red, label="bad"];' in dot
    assert 'q0 -> q2 [label="p & !q"];' in dot
    assert 'q0 -> q1 [label="q"];' in dot
    assert 'q1 -> q1 [label="true"];' in dot


def test_draw_makes_a_figure_without_touching_the_backend():
    import matplotlib

    backend = matplotlib.get_backend()
    figure = compile_formula("G (p -> O[<=2] q)").draw()
    assert len(figure.axes) == 1 and figure.axes[0].patches
    assert figure.axes[0].get_title() == "G (p -> (O[<=2] q))"
    figure.canvas.draw()  # renders on Agg
    assert matplotlib.get_backend() == backend


def test_repr():
    assert repr(never_p()) == "Automaton(propositions=('p',), n_states=2, initial=0, bad=[1])"
