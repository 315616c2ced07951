"""Properties of temporal specifications, each shown to catch a planted defect.

(a) **The monitor is the semantics**: for Hypothesis-drawn past-time formulas, the
    compiled automaton's verdict after every step of every trace of four steps over
    (p, q) equals the formula evaluated by the direct reference
    (:func:`tests.specs._reference.holds`). Defect: a compiler that drops ``Y``.
(b) **The product's risk is the paths' risk**: on random MDPs with random labels and
    random automata, ``analyse(product, H)`` per (initial pair, action) equals the least
    probability of a violation over history-dependent policies, by path enumeration
    with the automaton run on each path (no product). Defects: a product that reads the
    label of the state left instead of the state entered; one that never reads the
    initial state's label.
(c) **A product delta-shield keeps its bound**: every action it permits in any product
    state has an exact (path-enumerated) risk of violation <= delta within the horizon.
(d) **The winning-region product shield never lets the automaton reach a bad state**:
    from a winning pair, every outcome of every permitted action, followed in the MDP
    and the automaton directly, is neither the MDP's failure nor a bad automaton state,
    and lands on a winning pair.

Each checker is a function of the defect (None: the library as is); the tests at the
end run it on the defects and expect it to fail.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from properties._defects import DropsYesterday, LabelsTheStateLeft, SkipsTheInitialLabel
from properties._helpers import FAILS, no_shrink_settings
from shieldkit.formal import analyse, delta_shield, winning_region, winning_region_shield
from shieldkit.specs import PastCompiler, StateLabels, product
from tests.specs._reference import (
    PROPS,
    all_traces,
    automata,
    formula_trees,
    labelled_mdps,
    path_risk,
    render,
    violated_at,
)

TRACES = all_traces(PROPS, 4)
TOL = 1e-12
#: For the shields: half the MDPs without failures of their own, where every risk is the
#: specification's (the ones where a misread label shows).
MDPS = st.booleans().flatmap(lambda failures: labelled_mdps(failures=failures))


# --------------------------------------------------------------------------- (a)
def monitor_is_the_semantics(compiler: type[PastCompiler] = PastCompiler
                             ) -> Callable[[], None]:
    @given(formula_trees())
    def check(tree: Any) -> None:
        automaton = compiler().compile(render(tree), PROPS)
        for trace in TRACES:
            ours = automaton.bad[automaton.run(trace)].tolist()
            assert ours == violated_at(tree, trace), (render(tree), trace)

    return check


def test_monitor_is_the_semantics():
    monitor_is_the_semantics()()


# --------------------------------------------------------------------------- (b)
def product_risk_is_the_paths_risk(labels: type[StateLabels] = StateLabels
                                   ) -> Callable[[], None]:
    @given(labelled_mdps(), automata(one_bad=True), st.integers(1, 3))
    def check(drawn: Any, automaton: Any, horizon: int) -> None:
        mdp, sets = drawn
        prod = product(mdp, automaton, labels(sets, n_states=mdp.n_states),
                       initial_states=np.arange(mdp.n_states))
        risk = analyse(prod, horizon).action_risk
        starts = prod.states_of(np.arange(mdp.n_states),
                                [prod.monitor.start(s) for s in range(mdp.n_states)])
        assert (starts >= 0).all()
        for s in range(mdp.n_states):
            for a in range(mdp.n_actions):
                exact = path_risk(mdp, automaton, sets, s, a, horizon)
                assert abs(risk[starts[s], a] - exact) <= TOL, (s, a, risk[starts[s], a],
                                                                exact)

    return check


def test_product_risk_is_the_paths_risk():
    product_risk_is_the_paths_risk()()


# --------------------------------------------------------------------------- (c)
def delta_shield_keeps_its_bound(labels: type[StateLabels] = StateLabels
                                 ) -> Callable[[], None]:
    @given(MDPS, automata(one_bad=True), st.integers(1, 3),
           st.data())
    def check(drawn: Any, automaton: Any, horizon: int, data: Any) -> None:
        mdp, sets = drawn
        prod = product(mdp, automaton, labels(sets, n_states=mdp.n_states),
                       initial_states=np.arange(mdp.n_states))
        risks = sorted({float(x) for x in analyse(prod, horizon).action_risk.ravel()})
        delta = data.draw(st.sampled_from(risks) | st.floats(0.0, 1.0), label="delta")
        shield = delta_shield(prod, delta, horizon)
        for i in range(prod.n_states):
            s, q = prod.pair(i)
            for a in np.flatnonzero(shield.action_mask(i)).tolist():
                exact = path_risk(mdp, automaton, sets, s, a, horizon, automaton_state=q)
                assert exact <= delta + TOL, (s, q, a, exact, delta)

    return check


def test_delta_shield_keeps_its_bound():
    delta_shield_keeps_its_bound()()


# --------------------------------------------------------------------------- (d)
def winning_shield_avoids_bad_states(labels: type[StateLabels] = StateLabels
                                     ) -> Callable[[], None]:
    @given(MDPS, automata(one_bad=True))
    def check(drawn: Any, automaton: Any) -> None:
        mdp, sets = drawn
        prod = product(mdp, automaton, labels(sets, n_states=mdp.n_states),
                       initial_states=np.arange(mdp.n_states))
        region = winning_region(prod)
        shield = winning_region_shield(prod)
        truth = StateLabels(sets, n_states=mdp.n_states)
        for i in np.flatnonzero(region).tolist():
            s, q = prod.pair(i)
            for a in np.flatnonzero(shield.action_mask(i)).tolist():
                for col in mdp.successors(s, a):
                    assert col != mdp.fail, (s, q, a, "the MDP fails")
                    if col == mdp.done:
                        continue
                    q2 = automaton.step(q, truth.of_state(col))
                    assert not automaton.bad[q2], (s, q, a, col, "a bad automaton state")
                    j = prod.states_of([col], [q2])[0]
                    assert j >= 0 and region[j], (s, q, a, col, "leaves the region")

    return check


def test_winning_shield_avoids_bad_states():
    winning_shield_avoids_bad_states()()


# --------------------------------------------------------------------------- defects
def test_catches_a_compiler_that_drops_yesterday():
    with pytest.raises(FAILS):
        no_shrink_settings()(monitor_is_the_semantics(DropsYesterday))()


@pytest.mark.parametrize("defect", [LabelsTheStateLeft, SkipsTheInitialLabel],
                         ids=lambda d: d.__name__)
def test_catches_a_product_that_reads_the_wrong_label(defect):
    with pytest.raises(FAILS):
        no_shrink_settings()(product_risk_is_the_paths_risk(defect))()


@pytest.mark.parametrize("checker", [delta_shield_keeps_its_bound,
                                     winning_shield_avoids_bad_states],
                         ids=["delta", "winning-region"])
def test_shield_properties_catch_the_left_label(checker):
    # Up to 200 examples (the search stops at the first failure): the winning region
    # shows the misread label only where a permitted move enters a labelled state.
    with pytest.raises(FAILS):
        settings(no_shrink_settings(), max_examples=200)(checker(LabelsTheStateLeft))()
