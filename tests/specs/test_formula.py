"""The past-time formula parser: the tree it builds, its synonyms and binding, its errors."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from shieldkit.errors import InvalidInputError
from shieldkit.specs import Formula, FormulaSyntaxError, parse
from shieldkit.specs.formula import boolean_letters
from tests.specs._reference import formula_trees, render

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def atom(name: str) -> Formula:
    return Formula("atom", name=name)


P, Q, R = atom("p"), atom("q"), atom("r")


def tree_of(node: Formula) -> tuple:
    """The library's tree as the reference's tuples."""
    if node.op == "atom":
        return ("atom", node.name)
    if node.op in ("O<=", "H<="):
        return (node.op, node.bound, tree_of(node.args[0]))
    return (node.op, *(tree_of(a) for a in node.args))


@pytest.mark.parametrize(("text", "expected"), [
    ("p & q | r", Formula("or", (Formula("and", (P, Q)), R))),
    ("p | q & r", Formula("or", (P, Formula("and", (Q, R))))),
    ("p -> q -> r", Formula("implies", (P, Formula("implies", (Q, R))))),
    ("p <-> q <-> r", Formula("iff", (Formula("iff", (P, Q)), R))),
    ("p S q S r", Formula("S", (P, Formula("S", (Q, R))))),
    ("p & q S r", Formula("and", (P, Formula("S", (Q, R))))),
    ("!p S q", Formula("S", (Formula("not", (P,)), Q))),
    ("Y O p", Formula("Y", (Formula("O", (P,)),))),
    ("O[<=3] p -> H[<= 0]q", Formula("implies", (Formula("O<=", (P,), bound=3),
                                                 Formula("H<=", (Q,), bound=0)))),
    ("G (p -> O q)", Formula("implies", (P, Formula("O", (Q,))))),
    ("G p", P),
    ("not p and q or r implies p iff q",
     Formula("iff", (Formula("implies", (Formula("or", (Formula("and", (
         Formula("not", (P,)), Q)), R)), P)), Q))),
    ("~p && q || r => p <=> q", parse("!p & q | r -> p <-> q")),
    ("true & !false", Formula("and", (Formula("true"), Formula("not", (Formula("false"),))))),
    ("  p_1 &\tq2 ", Formula("and", (atom("p_1"), atom("q2")))),
])
def test_binding_and_synonyms(text, expected):
    assert parse(text) == expected


@SETTINGS
@given(formula_trees(("p", "q", "r")))
def test_the_rendered_tree_parses_back(tree):
    node = parse(render(tree))
    assert tree_of(node) == tree
    assert parse(str(node)) == node  # the canonical text reads back too


@pytest.mark.parametrize(("text", "position", "expected"), [
    ("p & ", 4, "a proposition"),
    ("p q", 2, "an operator"),
    ("(p | q", 6, "')'"),
    ("p & )", 4, "a proposition"),
    ("O[<3] p", 2, "'<='"),
    ("O[<=x] p", 4, "a step bound"),
    ("O[<=2 p", 6, "']'"),
    ("Y[<=2] p", 1, "only O and H take a bound"),
    ("p & G q", 4, "G may only be the outermost"),
    ("G p & q", 4, "G covers one operand"),
    ("F p", 0, "future operator"),
    ("p U q", 2, "an operator"),
    ("p # q", 2, "an operator, a proposition or a parenthesis"),
    ("", 0, "a proposition"),
    ("S", 0, "reserved"),
])
def test_syntax_errors_give_position_and_expectation(text, position, expected):
    with pytest.raises(FormulaSyntaxError, match=re.escape(expected)) as error:
        parse(text)
    assert error.value.position == position
    assert isinstance(error.value, InvalidInputError)
    assert str(error.value).splitlines()[-1] == "  " + " " * position + "^"


def test_error_message_shows_the_formula_and_a_caret():
    with pytest.raises(FormulaSyntaxError) as error:
        parse("p & (q | )")
    message = str(error.value)
    assert "position 9" in message and "found ')'" in message
    assert message.splitlines()[1:] == ["  p & (q | )", "           ^"]


def test_not_a_string():
    with pytest.raises(InvalidInputError, match=r"formula == 3, expected a str"):
        parse(3)


def test_atoms_and_temporality():
    node = parse("p S (q & O[<=2] r)")
    assert node.atoms() == {"p", "q", "r"}
    assert node.is_temporal() and not parse("p -> !q").is_temporal()


def test_boolean_letters():
    props = ("p", "q")
    np.testing.assert_array_equal(boolean_letters("p & !q", props), [1])
    np.testing.assert_array_equal(boolean_letters("p | q", props), [1, 2, 3])
    np.testing.assert_array_equal(boolean_letters("true", props), [0, 1, 2, 3])
    np.testing.assert_array_equal(boolean_letters("p -> q", props), [0, 2, 3])
    with pytest.raises(InvalidInputError, match="temporal operator"):
        boolean_letters("Y p", props)
    with pytest.raises(InvalidInputError, match=r"mentions \['r'\]"):
        boolean_letters("p & r", props)
