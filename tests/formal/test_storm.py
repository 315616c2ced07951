"""shieldkit's formal analysis against the Storm model checker (``shieldkit[storm]``).

Storm computes the same quantities by its own algorithms (:mod:`shieldkit.formal.storm`
says which property is which): per model and horizon, ``analyse(mdp, H).state_risk`` must
equal Storm's ``Pmin=? [F<=H "unsafe"]``, ``.action_risk`` Storm's ``Pmin=? [F<=H-1
"unsafe"]`` expanded by the action's step, the winning region Storm's prob0 set and
``certain_failure`` its prob1 set, to 1e-9 (finite horizons agree to rounding, about
1e-16; the unbounded analysis is an upper bound within its tolerance of 1e-10, Storm's
sound solver within 1e-12). Each assertion message records the largest difference.

Storm is not optional here: without stormpy every test of this module fails with the
install hint (CI installs the extra); none is skipped. (A failing fixture rather than an
import error: a collection error would stop the whole pytest session.)
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

try:
    import stormpy
except ImportError:
    stormpy = None

from shieldkit.formal import (
    FiniteMDP,
    SafetyAnalysis,
    analyse,
    certain_failure,
    winning_region,
)
from shieldkit.formal.storm import (
    storm_choices,
    storm_prob01,
    storm_reach_probability,
    storm_winning_region,
    to_stormpy,
)

# _taxi: read from here by tests/specs until it imports tests._support.storm.taxi.
from tests._support.storm import HORIZONS, MODELS, Analysis, disagreement, load_model
from tests._support.storm import taxi as _taxi  # noqa: F401

TOLERANCE = 1e-9


@pytest.fixture(autouse=True, scope="module")
def _storm_is_installed():
    if stormpy is None:
        pytest.fail("Storm's Python API is missing: pip install 'shieldkit[storm]' "
                    "(these tests fail rather than skip without it)", pytrace=False)


# ------------------------------------------------------------------ the check
def check_agreement(mdp: FiniteMDP, analysis: Analysis = analyse,
                    horizons: tuple[int | None, ...] = HORIZONS, model: Any = None,
                    name: str = "mdp") -> None:
    """Assert that ``analysis`` agrees with Storm on every horizon and region."""
    model = to_stormpy(mdp) if model is None else model
    for horizon in horizons:
        state, action = disagreement(mdp, horizon, analysis, model)
        assert max(state, action) <= TOLERANCE, (
            f"{name}, H={horizon}: max |shieldkit - Storm| = {state:.3g} (state risk), "
            f"{action:.3g} (action risk)")
    never, certain = storm_prob01(mdp, model=model)
    np.testing.assert_array_equal(winning_region(mdp), never, err_msg=f"{name}: winning")
    np.testing.assert_array_equal(certain_failure(mdp), certain, err_msg=f"{name}: certain")


# ------------------------------------------------------------------ the models
@pytest.mark.parametrize("horizon", HORIZONS, ids=lambda h: f"H={h}")
@pytest.mark.parametrize("name", list(MODELS))
def test_risk_equals_storm(name, horizon):
    mdp, model = load_model(name)
    state, action = disagreement(mdp, horizon, model=model)
    assert max(state, action) <= TOLERANCE, (
        f"{name}, H={horizon}: max |shieldkit - Storm| = {state:.3g} (state risk), "
        f"{action:.3g} (action risk)")


@pytest.mark.parametrize("name", list(MODELS))
def test_regions_equal_storm(name):
    mdp, model = load_model(name)
    never, certain = storm_prob01(mdp, model=model)
    np.testing.assert_array_equal(winning_region(mdp), never)
    np.testing.assert_array_equal(storm_winning_region(mdp, model=model), never)
    np.testing.assert_array_equal(certain_failure(mdp), certain)


def test_the_models_are_not_trivial():
    """The comparisons above see risks strictly between 0 and 1, and regions that are
    neither empty nor everything."""
    for name in ("cliff-walking-slippery", "frozen-lake-8x8-slippery",
                 "frozen-lake-custom-slippery"):
        mdp, _ = load_model(name)
        for horizon in (10, None):
            risk = analyse(mdp, horizon).action_risk
            assert ((risk > 1e-6) & (risk < 1 - 1e-6)).any(), (name, horizon)
    for name in ("frozen-lake-8x8-slippery", "frozen-lake-custom-slippery"):
        mdp, _ = load_model(name)
        region = winning_region(mdp)
        assert region.any() and not region.all(), name
        assert certain_failure(mdp).any() or mdp.unsafe_states.any(), name


# ------------------------------------------------------------------ the encoding
def test_encoding_shape_labels_and_choices():
    mdp, model = load_model("cliff-grid-6x4")  # "blocked" walls: unavailable actions
    n, k = mdp.n_states, mdp.n_actions
    choices = storm_choices(mdp)
    assert model.model_type == stormpy.models.ModelType.MDP
    assert model.nr_states == n + 2
    assert model.nr_choices == len(choices) == mdp.available.sum() + 2
    assert (choices[-2:] == -1).all()
    assert (~mdp.available).any()  # the case the encoding has to handle
    np.testing.assert_array_equal(np.sort(choices[:-2]), np.flatnonzero(mdp.available))
    labels = model.choice_labeling
    for c, row in enumerate(choices[:-2].tolist()):
        assert labels.get_labels_of_choice(c) == {f"a{row % k}"}
    unsafe = set(model.labeling.get_states("unsafe"))
    assert unsafe == {n} | set(np.flatnonzero(mdp.unsafe_states).tolist())
    assert list(model.labeling.get_states("init")) == np.flatnonzero(mdp.initial).tolist()
    # the sinks: FAIL and DONE each have one self-loop
    matrix = model.transition_matrix
    for sink in (n, n + 1):
        start = matrix.get_row_group_start(sink)
        assert matrix.get_row_group_end(sink) == start + 1
        row = matrix.get_row(start)
        assert [(e.column, e.value) for e in row] == [(sink, 1.0)]


def test_unavailable_rows_still_get_a_value():
    """A blocked move has a row (it stays put) but no Storm choice; both sides value it."""
    mdp, model = load_model("cliff-grid-12x4")
    unavailable = ~mdp.available
    ours = analyse(mdp, 10).action_risk
    theirs = storm_reach_probability(mdp, 10, model=model)
    np.testing.assert_allclose(ours[unavailable], theirs[unavailable], atol=TOLERANCE)
    down_only = np.zeros_like(mdp.available)
    down_only[:, 2] = True  # where "down" is available, only "down": fewer choices
    available = np.where(mdp.available[:, 2:3], down_only, mdp.available)
    restricted = FiniteMDP(mdp.n_states, mdp.n_actions, mdp.transitions, available,
                           mdp.unsafe_states, mdp.initial)
    assert not np.array_equal(analyse(restricted, 10).state_risk,
                              analyse(mdp, 10).state_risk)
    check_agreement(restricted, horizons=(1, 10, None), name="up only")


def test_missing_stormpy_raises_the_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "stormpy", None)  # "import stormpy" raises
    mdp, _ = load_model("frozen-lake-4x4")
    with pytest.raises(ImportError, match=r"pip install 'shieldkit\[storm\]'"):
        to_stormpy(mdp)


def test_explicit_zero_probabilities_are_no_outcomes():
    """A stored 0 to a failing state must not cost state 0 its winning region."""
    mdp = FiniteMDP.from_outcomes(3, 1, [0, 0, 1, 2], [1, 2, 1, 3], [1.0, 0.0, 1.0, 1.0])
    assert mdp.transitions.nnz == 4  # the 0 is stored
    check_agreement(mdp, name="explicit zero")
    assert winning_region(mdp).tolist() == [True, True, False]


def test_direct_constructor_mass_into_an_unsafe_state():
    matrix = sp.csr_matrix(np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]))
    mdp = FiniteMDP(2, 1, matrix, np.ones((2, 1), dtype=bool), np.array([False, True]))
    check_agreement(mdp, horizons=(3, None), name="unrouted")


# ------------------------------------------------------------------ random MDPs
@st.composite
def random_mdps(draw: st.DrawFn) -> FiniteMDP:
    """Small random MDPs: 1-12 states, 1-4 actions; per row up to 3 successors with
    integer weights (some stored as explicit zeros), optional FAIL and DONE mass, or no
    outcome at all; some unsafe states, some unavailable actions, maybe an initial
    distribution."""
    n = draw(st.integers(1, 12))  # the number of states
    k = draw(st.integers(1, 4))  # the number of actions
    weights = st.integers(0, 9)
    rows, cols, probs = [], [], []
    # the action of each state that surely has outcomes and is available
    keep = draw(st.lists(st.integers(0, k - 1), min_size=n, max_size=n))
    available = draw(arrays(np.bool_, (n, k)))
    for s in range(n):
        available[s, keep[s]] = True
        for a in range(k):
            if a != keep[s] and draw(st.integers(0, 9)) == 0:
                continue  # no outcomes: this action does not exist here
            targets = draw(st.lists(st.integers(0, n - 1), max_size=3, unique=True))
            fail, done = draw(weights), draw(weights)
            row_weights = [draw(weights) for _ in targets]
            outcomes = [*zip(targets, row_weights, strict=True), (n, fail), (n + 1, done)]
            total = sum(w for _, w in outcomes)
            if total == 0:
                outcomes, total = [(s, 1)], 1  # a self-loop
            for col, w in outcomes:
                if w or col < n:  # stored zeros only towards states
                    rows.append(s * k + a)
                    cols.append(col)
                    probs.append(w / total)
    unsafe = draw(arrays(np.int64, n, elements=st.integers(0, 5))) == 0
    initial = None
    if draw(st.booleans()):
        initial = draw(arrays(np.float64, n, elements=st.sampled_from([0.0, 1.0, 2.0, 3.0])))
        initial = initial / initial.sum() if initial.sum() else None
    return FiniteMDP.from_outcomes(n, k, rows, cols, probs,
                                   unsafe_states=unsafe,
                                   available=available, initial=initial)


RANDOM_HORIZONS = (1, 2, 3, 10, None)


# Explicit settings: the profiles of properties/conftest.py do not apply in tests/.
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(random_mdps())
def test_random_mdps_agree_with_storm(mdp):
    check_agreement(mdp, horizons=RANDOM_HORIZONS)


def _forgets_one_fail_row(mdp: FiniteMDP, horizon: int | None) -> SafetyAnalysis:
    """A defect: the analysis loses the FAIL mass of the first row that has some (to
    DONE), as a matrix slice that is off by one column would."""
    matrix = mdp.transitions.tolil()
    failing = np.flatnonzero(mdp.transitions[:, mdp.fail].toarray().ravel() > 0)
    if len(failing):
        r = failing[0]
        matrix[r, mdp.done] += matrix[r, mdp.fail]
        matrix[r, mdp.fail] = 0.0
    broken = FiniteMDP(mdp.n_states, mdp.n_actions, matrix.tocsr(), mdp.available,
                       mdp.unsafe_states, mdp.initial)
    return analyse(broken, horizon)


def _one_step_too_many(mdp: FiniteMDP, horizon: int | None) -> SafetyAnalysis:
    """A defect: horizon H + 1 (the action counted apart from the H steps)."""
    result = analyse(mdp, None if horizon is None else horizon + 1)
    return result._replace(horizon=horizon)


@pytest.mark.parametrize("defect", [_forgets_one_fail_row, _one_step_too_many],
                         ids=["forgets-one-fail-row", "horizon-plus-one"])
def test_planted_defect_fails_the_check(defect):
    """The same property over the same examples, on a broken analysis, must fail."""

    @settings(max_examples=60, deadline=None, derandomize=True, database=None,
              phases=[Phase.generate], report_multiple_bugs=False,
              suppress_health_check=[HealthCheck.too_slow])
    @given(random_mdps())
    def run(mdp):
        # the finite horizons only: both defects are invisible to some unbounded cases
        check_agreement(mdp, defect, horizons=(1, 2, 3, 10))

    with pytest.raises(AssertionError, match=r"max \|shieldkit - Storm\|"):
        run()
