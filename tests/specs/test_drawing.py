"""Guards, DOT and figures of automata."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldkit.specs import bounded_response, compile_formula
from shieldkit.specs.drawing import MAX_GUARD_PROPOSITIONS, edges, guard
from shieldkit.specs.formula import boolean_letters

PROPS = ("p", "q", "r")


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.sets(st.integers(0, 7)))
def test_a_guard_is_true_exactly_on_its_letters(letters):
    text = guard(sorted(letters), PROPS)
    np.testing.assert_array_equal(boolean_letters(text, PROPS), sorted(letters))


def test_guards_are_short():
    assert guard([1, 3], ("p", "q")) == "p"  # {p}, {p, q}
    assert guard([0, 1, 2, 3], ("p", "q")) == "true"
    assert guard([], ("p", "q")) == "false"
    assert guard([2], ("p", "q")) == "!p & q"
    assert guard([1, 2, 3], ("p", "q")) in ("p | q", "q | p")
    many = tuple(f"x{i}" for i in range(MAX_GUARD_PROPOSITIONS + 1))
    assert guard([0, 5], many) == "2 valuations"


def test_edges_cover_every_transition_once():
    automaton = compile_formula("G (p -> Y q)")
    found = edges(automaton)
    for q in range(automaton.n_states):
        out = [(target, text) for source, target, text in found if source == q]
        covered = np.concatenate([boolean_letters(text, automaton.propositions)
                                  for _, text in out])
        assert sorted(covered.tolist()) == list(range(automaton.n_letters))  # a partition
        for target, text in out:
            letters = boolean_letters(text, automaton.propositions)
            assert (automaton.table[q, letters] == target).all()


def test_dot_and_figure_name_the_states():
    automaton = bounded_response("alarm", "stop", 2)
    dot = automaton.to_dot()
    for name in automaton.names:
        assert f'label="{name}"' in dot
    figure = automaton.draw(title="response")
    texts = {t.get_text() for t in figure.axes[0].texts}
    assert set(automaton.names) <= texts and figure.axes[0].get_title() == "response"
