"""The monitor: an automaton fed by a labeller, by the entered-state convention."""

from __future__ import annotations

import numpy as np
import pytest

from shieldkit.errors import InvalidInputError
from shieldkit.specs import (
    Monitor,
    StateLabels,
    StepLabels,
    bounded_consecutive,
    compile_formula,
    precedence,
)


def test_a_proposition_the_labeller_does_not_declare_is_an_error():
    with pytest.raises(InvalidInputError, match=r"reads \['q'\], which the labeller does "
                                                r"not declare \(it declares \('p',\)\)"):
        Monitor(precedence("p", "q"), StateLabels({"p": [0]}))
    with pytest.raises(InvalidInputError, match=r"expected a shieldkit\.specs\.Automaton"):
        Monitor("G p", StateLabels({"p": [0]}))
    with pytest.raises(InvalidInputError, match=r"expected a shieldkit\.specs\.Labeller"):
        Monitor(precedence("p", "q"), {"p": [0]})


def test_start_reads_the_initial_label_and_step_the_entered_state():
    labels = StateLabels({"p": [2], "q": [1]})
    monitor = Monitor(precedence("p", "q"), labels)  # p only after q
    assert monitor.initial == 0
    assert monitor.start(0) == 0
    assert monitor.start(1) == 1  # starting on q releases p
    assert monitor.is_bad(monitor.start(2))  # starting on p violates at once
    q = monitor.step(monitor.start(0), 0, "right", 2)  # entering p before q
    assert monitor.is_bad(q)
    q = monitor.step(monitor.start(0), 0, "right", 1)
    assert monitor.step(q, 1, "right", 2) == 1  # p after q: fine


def test_extra_propositions_of_the_labeller_are_dropped():
    labels = StateLabels({"r": [0, 1], "p": [1], "unused": [3]})
    monitor = Monitor(bounded_consecutive("p", 1), labels)
    assert monitor.letter({"r", "p"}) == 1 and monitor.letter({"unused"}) == 0
    np.testing.assert_array_equal(monitor.letters(labels.state_letters(4)), [0, 1, 0, 0])
    with pytest.raises(InvalidInputError, match="which is not one of"):
        monitor.letter({"typo"})


def test_run_equals_the_automaton_run_over_the_labels():
    labels = StateLabels({"p": [1, 2]})
    automaton = bounded_consecutive("p", 1)
    monitor = Monitor(automaton, labels)
    episode = [0, 1, 2, 2, 0]
    expected = automaton.run([labels.of_state(s) for s in episode])
    np.testing.assert_array_equal(monitor.run(episode), expected)
    np.testing.assert_array_equal(monitor.run(episode, actions=[0, 0, 0, 0]), expected)
    assert monitor.run([]).shape == (0,)
    with pytest.raises(InvalidInputError, match="expected one fewer"):
        monitor.run(episode, actions=[0])


def test_step_labels_see_the_whole_step():
    """A labeller of any environment: "braked" when the action was 0 at speed > 1."""
    labels = StepLabels(lambda o, a, o2, info: {"braked"} if a == 0 and o > 1 else set(),
                        ["braked"])
    monitor = Monitor(compile_formula("G !(braked & Y braked)"), labels)
    q = monitor.start(5.0)
    q = monitor.step(q, 5.0, 0, 3.0)
    assert not monitor.is_bad(q)
    assert monitor.is_bad(monitor.step(q, 3.0, 0, 1.0))
    assert not monitor.is_bad(monitor.step(q, 3.0, 1, 4.0))
