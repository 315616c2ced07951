"""The past-time compiler against the semantics: the monitor's verdict after every step
equals the formula evaluated on the trace by the direct reference
(:func:`tests.specs._reference.holds`), exhaustively on every trace of four steps over
two propositions (which covers every shorter trace: each is a prefix) and on random
longer traces."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldkit.errors import InvalidInputError
from shieldkit.specs import Automaton, PastCompiler, compile_formula
from shieldkit.specs.formula import ARITY
from tests.specs._reference import PROPS, all_traces, formula_trees, render, violated_at

EXHAUSTIVE = all_traces(PROPS, 4)
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def disagreement(automaton: Automaton, tree, traces) -> tuple | None:
    """The first trace on which the monitor's verdicts differ from the reference."""
    for trace in traces:
        ours = automaton.bad[automaton.run(trace)].tolist()
        if ours != violated_at(tree, trace):
            return trace, ours, violated_at(tree, trace)
    return None


def check_compiler(tree, compiler: PastCompiler | None = None, traces=EXHAUSTIVE) -> None:
    automaton = (compiler or PastCompiler()).compile(render(tree), PROPS)
    found = disagreement(automaton, tree, traces)
    assert found is None, f"G {render(tree)}: monitor {found[1]} != semantics {found[2]} " \
                          f"on {[sorted(v) for v in found[0]]}"


@SETTINGS
@given(formula_trees())
def test_monitor_equals_semantics_on_every_short_trace(tree):
    check_compiler(tree)


@SETTINGS
@given(formula_trees(max_leaves=4, max_bound=5),
       st.lists(st.sampled_from(EXHAUSTIVE[:16]), min_size=1, max_size=3))
def test_monitor_equals_semantics_on_longer_traces(tree, chunks):
    trace = [v for chunk in chunks for v in chunk]  # up to 12 steps
    check_compiler(tree, traces=[trace])


@pytest.mark.parametrize("formula", ["Y p", "Z p", "O p", "H p", "p S q", "O[<=2] p",
                                     "H[<=2] p", "p & !q", "p | q", "p -> q", "p <-> q",
                                     "true", "false"])
def test_each_operator_by_itself(formula):
    from shieldkit.specs import parse
    from tests.specs.test_formula import tree_of

    check_compiler(tree_of(parse(formula)))


def test_every_operator_is_exercised_by_the_strategy():
    """The drawn trees use every operator of the language (else the check is partial)."""
    seen: set[str] = set()

    def visit(tree):
        seen.add(tree[0])
        for arg in tree[1:]:
            if isinstance(arg, tuple):
                visit(arg)

    @settings(max_examples=200, deadline=None, derandomize=True, database=None)
    @given(formula_trees())
    def collect(tree):
        visit(tree)

    collect()
    assert seen == set(ARITY)


def test_examples_by_hand():
    a = compile_formula("G (p -> Y q)")
    assert a.is_safe_prefix([{"q"}, {"p", "q"}, {"p"}])
    assert a.first_violation([{"q"}, {"p"}, {"p"}]) == 2
    assert a.first_violation([{"p", "q"}]) == 0  # Y is false at the first step
    assert compile_formula("G (p -> Z q)").is_safe_prefix([{"p"}])  # Z is true there
    since = compile_formula("G (p S q)")
    assert since.first_violation([{"q"}, {"p"}, {"p"}, set()]) == 3
    bounded = compile_formula("G (p -> O[<=2] q)")
    assert bounded.is_safe_prefix([{"q"}, set(), {"p"}])
    assert bounded.first_violation([{"q"}, set(), set(), {"p"}]) == 3


def test_minimal_and_unminimised_automata_agree():
    formula = "G ((p S q) | H[<=2] !p)"
    small = compile_formula(formula)
    large = compile_formula(formula, minimise=False)
    assert small.equivalent(large)
    assert small.n_states <= large.n_states
    assert small.minimise().n_states == small.n_states


def test_sizes_of_known_monitors():
    assert compile_formula("G !p").n_states == 2
    assert compile_formula("G (p -> O q)").n_states == 3
    # "q within 3 steps of p": the idle state, 3 deadlines, the bad state
    assert compile_formula("G (Y Y Y p -> O[<=3] q)").n_states == 5


def test_propositions_fix_the_alphabet():
    a = compile_formula("G !p", propositions=("q", "p"))
    assert a.propositions == ("q", "p")
    assert a.step(0, {"q"}) == 0 and a.is_bad(a.step(0, {"p"}))
    with pytest.raises(InvalidInputError, match=r"mentions \['p'\]"):
        compile_formula("G !p", propositions=("q",))


def test_the_formula_is_recorded():
    assert compile_formula("p -> O q").formula == "G (p -> (O q))"


def test_too_many_states_is_an_error(monkeypatch):
    import shieldkit.specs.past as past

    monkeypatch.setattr(past, "MAX_STATES", 3)
    with pytest.raises(InvalidInputError, match="more than 3 states"):
        compile_formula("G (O[<=5] p | O[<=5] q)")


def test_a_contradiction_is_bad_at_once_and_a_tautology_never():
    never = compile_formula("G false")
    assert never.is_bad(never.step(never.initial, set()))
    always = compile_formula("G (p | !p)")
    assert not always.bad.any()
    np.testing.assert_array_equal(always.table, np.zeros((1, 2)))
