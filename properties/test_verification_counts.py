"""Verification and calibration count what they claim to count.

:func:`~shieldkit.verification.verify` — for drawn shields (scripted risks over a few
states: valid probabilities, NaN, values outside [0, 1], rows whose predictor raises; any
threshold; precomputed or live) and drawn oracles (a callable, a safety model, a shield,
a predictor) over small finite state sets (states repeated, in any order, none at all),
with every form of ``actions`` (all, a list, a per-state bool array, a callable):

- ``n_states``, ``n_pairs``, ``n_unsafe``, ``false_permits`` and ``false_blocks`` equal
  counts computed here by a plain loop over the permission rule applied to the script
  and the oracle's truth table (and ``shield.action_mask`` agrees with that rule);
- ``errors`` holds exactly the positions with a mistake, in order, each with its
  state, label, truth, mask, risk (None where NaN) and offending actions; ``ok``,
  ``exact``, the pair lists and the JSON agree;
- ``predictor_failures`` is 0 without failures and at least the failing visits.

:mod:`~shieldkit.calibration` — for drawn risks (NaN included) and labels:

- ``calibration_report``'s tp / fn / fp / tn, ``n_unsafe``, ``false_permit_rate``,
  ``false_block_rate`` and Brier score equal counts computed here (a NaN risk is
  blocked, and scored as 1.0), and so does :func:`false_permit_rate`;
- :func:`choose_threshold` keeps its guarantee: the false-permit rate at the answer is
  within the bound, the next float above the answer exceeds it (unless the answer is
  1.0), and it raises ``NoThresholdError`` exactly when threshold 0 already exceeds it.

The planted defects at the end: a verify that drops the last state, one that swaps false
permits and false blocks, a calibration that counts a NaN risk as permitted, and a
threshold chooser that returns the first excessive risk itself.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from properties._helpers import FAILS, RAISE, ScriptedRisk, no_shrink_settings, record
from shieldkit import DiscreteIndex, EffectPredictor, Shield
from shieldkit.calibration import (
    NoThresholdError,
    calibration_report,
    choose_threshold,
    false_permit_rate,
)
from shieldkit.verification import verify


# --------------------------------------------------------------------------- verify cases
@dataclasses.dataclass
class VerifyCase:
    """One drawn verification problem and everything needed to count it by hand."""

    risks: np.ndarray  # (n_cells, k): the script (any float)
    raises: np.ndarray  # (n_cells,): rows whose predictor raises
    threshold: float
    scoring: str  # "table" (precomputed if it can be), "live" or "raw" (no feature map)
    truth: np.ndarray  # (n_cells, k) of bool: the oracle
    oracle_kind: str  # "callable", "model", "shield" or "predictor"
    states: list[int]  # positions -> cells
    actions_kind: str  # "all", "list", "array" or "callable"
    action_list: list[int]
    action_array: np.ndarray  # (len(states), k) of bool
    labels: list[str] | None

    @property
    def k(self) -> int:
        return self.risks.shape[1]

    def shield(self) -> Shield:
        script = np.where(self.raises[:, None], RAISE, self.risks)
        n_cells = len(script)
        return Shield(ScriptedRisk(script), threshold=self.threshold,
                      features=None if self.scoring == "raw" else DiscreteIndex(n_cells),
                      precompute=self.scoring == "table")

    def oracle(self) -> Any:
        truth = self.truth
        if self.oracle_kind == "callable":
            return lambda cell: truth[int(cell)]
        if self.oracle_kind == "model":
            return _TruthModel(truth)
        if self.oracle_kind == "shield":  # unsafe = not permitted; risks 0 or 1
            return Shield(ScriptedRisk(truth.astype(np.float64)), threshold=0.5,
                          features=DiscreteIndex(len(truth)))
        return ScriptedRisk(truth.astype(np.float64))  # unsafe when risk > 0.5

    def actions(self) -> Any:
        if self.actions_kind == "all":
            return None
        if self.actions_kind == "list":
            return list(self.action_list)
        if self.actions_kind == "array":
            return self.action_array
        array = self.action_array
        return lambda i: array[i]

    def checked(self, position: int) -> np.ndarray:
        """The actions checked at ``position``, computed here."""
        if self.actions_kind == "all":
            return np.ones(self.k, bool)
        if self.actions_kind == "list":
            mask = np.zeros(self.k, bool)
            mask[self.action_list] = True
            return mask
        return self.action_array[position]

    def valid(self) -> np.ndarray:
        """(n_cells, k): the script's answers the shield can use (a probability, and
        the row's predictor does not raise)."""
        return (self.risks >= 0) & (self.risks <= 1) & ~self.raises[:, None]

    def permitted(self) -> np.ndarray:
        """(n_cells, k): the permission rule, by hand."""
        return self.valid() & (self.risks <= self.threshold)


class _TruthModel:
    """A SafetyModel-like oracle: ``unsafe_actions(state)`` on index states ``[c]``."""

    n_features = 1

    def __init__(self, truth: np.ndarray) -> None:
        self.truth = truth
        self.n_actions = truth.shape[1]

    def unsafe_actions(self, state: np.ndarray) -> np.ndarray:
        return self.truth[int(state[0])]


risk_entries = (st.floats(0.0, 1.0) | st.sampled_from([0.0, 0.5, 1.0])
                | st.sampled_from([np.nan, -0.1, 1.5]))


@st.composite
def verify_cases(draw: Any) -> VerifyCase:
    n_cells = draw(st.integers(1, 5))
    k = draw(st.integers(1, 4))
    risks = draw(arrays(np.float64, (n_cells, k), elements=risk_entries))
    # a raising row one time in four
    raises = draw(arrays(np.bool_, n_cells, elements=st.sampled_from([False, False, False,
                                                                      True])))
    states = draw(st.lists(st.integers(0, n_cells - 1), max_size=8))
    return VerifyCase(
        risks=risks, raises=raises,
        threshold=draw(st.sampled_from([0.0, 0.5, 1.0]) | st.floats(0.0, 1.0)),
        scoring=draw(st.sampled_from(["table", "live", "raw"])),
        truth=draw(arrays(np.bool_, (n_cells, k))),
        oracle_kind=draw(st.sampled_from(["callable", "model", "shield", "predictor"])),
        states=states,
        actions_kind=draw(st.sampled_from(["all", "list", "array", "callable"])),
        action_list=draw(st.lists(st.integers(0, k - 1), min_size=1, max_size=k + 1)),
        action_array=draw(arrays(np.bool_, (len(states), k))),
        labels=draw(st.none() | st.just([f"cell {c}" for c in states])))


def _case(risks, truth, states, **changes) -> VerifyCase:
    risks = np.asarray(risks, dtype=np.float64)
    fields = {"risks": risks, "raises": np.zeros(len(risks), bool), "threshold": 0.5,
              "scoring": "table", "truth": np.asarray(truth, bool), "oracle_kind": "callable",
              "states": list(states), "actions_kind": "all", "action_list": [0],
              "action_array": np.ones((len(states), risks.shape[1]), bool), "labels": None}
    return VerifyCase(**{**fields, **changes})


#: Pinned: one false permit in the LAST state (what dropping it hides), and one false
#: block elsewhere (what swapping the kinds shows).
LAST_STATE_PERMIT = _case([[0.2, 0.9], [0.1, 0.0]], [[False, False], [True, False]], [0, 1])
#: Pinned: a NaN row, a raising row, and a value above 1, on the live path.
BROKEN_ROWS = _case([[np.nan, 0.1], [0.3, 0.3], [1.5, 0.0]],
                    [[False, False], [False, True], [False, False]], [0, 1, 2, 0],
                    raises=np.array([False, True, False]), scoring="live",
                    threshold=1.0, oracle_kind="model")


def verification_counts(verify_fn: Callable[..., Any] = verify) -> Callable[[], None]:
    """The property test of ``verify_fn`` (``verify``'s signature)."""
    @given(verify_cases())
    @example(LAST_STATE_PERMIT)
    @example(BROKEN_ROWS)
    @example(_case([[0.0]], [[True]], []))  # no state at all
    def check(case: VerifyCase) -> None:
        shield = case.shield()
        permitted = case.permitted()
        valid = case.valid()
        n_pairs = n_unsafe = n_fp = n_fb = failing_visits = 0
        expected_errors = []
        for position, cell in enumerate(case.states):
            np.testing.assert_array_equal(shield.action_mask(cell), permitted[cell])
            checked = case.checked(position)
            unsafe = case.truth[cell]
            fp = np.flatnonzero(checked & unsafe & permitted[cell]).tolist()
            fb = np.flatnonzero(checked & ~unsafe & ~permitted[cell]).tolist()
            n_pairs += int(checked.sum())
            n_unsafe += int((checked & unsafe).sum())
            n_fp += len(fp)
            n_fb += len(fb)
            failing_visits += not valid[cell].all()
            if fp or fb:
                risk = [float(r) if ok else None for r, ok in zip(case.risks[cell],
                                                                  valid[cell], strict=True)]
                expected_errors.append((position, cell, fp, fb, risk))
        shield = case.shield()  # a new one: its counters start at zero
        report = verify_fn(shield, case.oracle(), case.states, actions=case.actions(),
                           labels=case.labels)
        counts = (report.n_states, report.n_pairs, report.n_unsafe, report.false_permits,
                  report.false_blocks)
        assert counts == (len(case.states), n_pairs, n_unsafe, n_fp, n_fb), (
            f"(n_states, n_pairs, n_unsafe, false_permits, false_blocks) = {counts}, "
            f"counted {(len(case.states), n_pairs, n_unsafe, n_fp, n_fb)}")
        got = [(e.index, e.state, e.false_permits, e.false_blocks, e.risk)
               for e in report.errors]
        assert got == expected_errors
        for error in report.errors:
            cell = case.states[error.index]
            assert error.unsafe == case.truth[cell].tolist()
            assert error.permitted == permitted[cell].tolist()
            assert error.label == (None if case.labels is None else case.labels[error.index])
        assert report.ok == (n_fp == 0) and report.exact == (n_fp == 0 and n_fb == 0)
        assert report.false_permit_pairs() == [(c, a) for _, c, fp, _, _ in expected_errors
                                               for a in fp]
        assert report.false_block_pairs() == [(c, a) for _, c, _, fb, _ in expected_errors
                                              for a in fb]
        data = json.loads(report.to_json())
        assert (data["false_permits"], data["false_blocks"], len(data["errors"])) == (
            n_fp, n_fb, len(expected_errors))
        # At least one failing scoring per failing visit; a state with a mistake is
        # scored again for its risk row, so it may count twice (see the report).
        assert failing_visits <= report.predictor_failures <= 2 * failing_visits
        record(f"{case.oracle_kind} oracle, actions {case.actions_kind}")
        record("false permits" if n_fp else "no false permit")
        record("false blocks" if n_fb else "no false block")
        if failing_visits:
            record("predictor failures")

    return check


#: Collected as it is, so that ``--hypothesis-show-statistics`` shows its events.
test_verification_counts = verification_counts()


def test_verify_with_an_empty_action_list_checks_nothing():
    """Regression: ``np.asarray([])`` is float64, and the empty list was rejected."""
    case = _case([[0.0, 1.0]], [[True, False]], [0, 0])
    report = verify(case.shield(), case.oracle(), case.states, actions=[])
    assert (report.n_states, report.n_pairs, report.false_permits) == (2, 0, 0)


# --------------------------------------------------------------------------- calibration
class EchoRisk(EffectPredictor):
    """Risk = the state's only feature: the drawn risks go in as states."""

    def __init__(self, n_actions: int = 1):
        self.n_actions = n_actions

    def _fit(self, states, actions, unsafe):
        pass

    def _predict_proba(self, states, actions):
        return states[:, 0].copy()


class RawRisk:
    """A duck-typed predictor that answers NaN as it is (an ``EffectPredictor`` refuses
    NaN outright; calibration's fail-closed rule is for backends that do not)."""

    def predict_proba(self, states: Any, actions: Any) -> np.ndarray:
        return np.asarray(states, dtype=np.float64)[:, 0].copy()


@dataclasses.dataclass
class LabelledRisks:
    risk: np.ndarray
    truth: np.ndarray
    threshold: float
    bound: float

    def predictor(self) -> Any:
        if np.isnan(self.risk).any():
            return RawRisk()
        return EchoRisk().fit([[0.0]], [0], [False])

    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.risk[:, None], np.zeros(len(self.risk), np.int64), self.truth


calibration_risks = (st.floats(0.0, 1.0) | st.sampled_from([0.0, 0.25, 0.5, 1.0])
                     | st.just(np.nan))


@st.composite
def labelled_risks(draw: Any) -> LabelledRisks:
    n = draw(st.integers(1, 12))
    risk = draw(arrays(np.float64, n, elements=calibration_risks))
    finite = [float(r) for r in risk if not math.isnan(r)]
    # thresholds and bounds on the data's own values, where off-by-ones show
    threshold = draw(st.sampled_from([0.0, 1.0, *finite]) | st.floats(0.0, 1.0))
    bound = draw(st.sampled_from([0.0, 1.0, *(j / n for j in range(n + 1))])
                 | st.floats(0.0, 1.0))
    return LabelledRisks(risk, draw(arrays(np.bool_, n)), threshold, bound)


def _rate(risk: np.ndarray, truth: np.ndarray, threshold: float) -> float:
    """The false-permit rate by hand: unsafe pairs with 0 <= risk <= threshold."""
    n_unsafe = int(truth.sum())
    permitted = [0.0 <= r <= threshold for r in risk.tolist()]  # False for NaN
    return sum(p and u for p, u in zip(permitted, truth.tolist(), strict=True)) / n_unsafe \
        if n_unsafe else 0.0


#: Pinned: an unsafe pair with NaN risk (blocked, never permitted) beside a permitted one.
NAN_UNSAFE = LabelledRisks(np.array([np.nan, 0.2, 0.9]), np.array([True, True, False]),
                           0.5, 0.5)
#: Pinned: unsafe risks 0.25, 0.5, 0.5 and a bound of 1/3: the answer is just below 0.5.
TIED_RISKS = LabelledRisks(np.array([0.25, 0.5, 0.5, 0.0]),
                           np.array([True, True, True, False]), 0.5, 1 / 3)


def calibration_counts(report_fn: Callable[..., Any] = calibration_report,
                       rate_fn: Callable[..., float] = false_permit_rate,
                       choose_fn: Callable[..., float] = choose_threshold
                       ) -> Callable[[], None]:
    """The property test of the calibration functions (their signatures)."""
    @given(labelled_risks())
    @example(NAN_UNSAFE)
    @example(TIED_RISKS)
    @example(LabelledRisks(np.array([0.0, 0.3]), np.array([True, True]), 0.0, 0.0))  # raises
    def check(case: LabelledRisks) -> None:
        risk, truth, t = case.risk, case.truth, case.threshold
        states, actions, _ = case.pairs()
        permitted = np.array([0.0 <= r <= t for r in risk.tolist()], dtype=bool)
        tp = int((~permitted & truth).sum())
        fn = int((permitted & truth).sum())
        fp = int((~permitted & ~truth).sum())
        tn = int((permitted & ~truth).sum())
        report = report_fn(case.predictor(), states, actions, truth, threshold=t)
        assert (report.tp, report.fn, report.fp, report.tn) == (tp, fn, fp, tn), (
            f"risk {risk.tolist()} truth {truth.tolist()} threshold {t}: (tp, fn, fp, tn) "
            f"= {(report.tp, report.fn, report.fp, report.tn)}, counted {(tp, fn, fp, tn)}")
        assert (report.n, report.n_unsafe) == (len(risk), int(truth.sum()))
        assert report.false_permit_rate == (fn / (fn + tp) if fn + tp else 0.0)
        assert report.false_block_rate == (fp / (fp + tn) if fp + tn else 0.0)
        scored = np.where(np.isnan(risk), 1.0, risk)
        assert report.brier == pytest.approx(float(np.mean((scored - truth) ** 2)))
        assert rate_fn(risk, truth, t) == pytest.approx(_rate(risk, truth, t))
        record("NaN risks" if np.isnan(risk).any() else "no NaN")
        record("false permits" if fn else "no false permit")

        bound = case.bound
        unsafe = int(truth.sum())
        try:
            chosen = choose_fn(case.predictor(), states, actions, truth, bound)
        except NoThresholdError:
            record("no threshold")
            assert unsafe and _rate(risk, truth, 0.0) > bound, (
                f"NoThresholdError, but threshold 0 permits {_rate(risk, truth, 0.0)} of "
                f"the unsafe pairs, within {bound}")
            return
        assert 0.0 <= chosen <= 1.0
        assert _rate(risk, truth, chosen) <= bound, (
            f"risk {risk.tolist()} truth {truth.tolist()} bound {bound}: at the chosen "
            f"{chosen!r} the false-permit rate is {_rate(risk, truth, chosen)}")
        if chosen < 1.0:
            above = float(np.nextafter(chosen, 2.0))
            record("threshold below 1")
            assert _rate(risk, truth, above) > bound, (
                f"risk {risk.tolist()} truth {truth.tolist()} bound {bound}: {chosen!r} is "
                f"not the largest: {above!r} is within the bound too")

    return check


#: Collected as it is, so that ``--hypothesis-show-statistics`` shows its events.
test_calibration_counts = calibration_counts()


# --------------------------------------------------------------------------- planted
def verify_dropping_the_last_state(shield, oracle, states, *, actions=None, labels=None,
                                   metadata=None):
    """Defect: the loop stops one state early (``range(len(states) - 1)``)."""
    states = list(states)
    if isinstance(actions, np.ndarray) and actions.dtype == np.bool_:
        actions = actions[:-1]
    report = verify(shield, oracle, states[:-1], actions=actions,
                    labels=None if labels is None else labels[:-1], metadata=metadata)
    return dataclasses.replace(report, n_states=len(states))


def verify_swapping_the_kinds(shield, oracle, states, **kwargs):
    """Defect: false permits and false blocks swapped, in the counts and per state."""
    report = verify(shield, oracle, states, **kwargs)
    errors = [dataclasses.replace(e, false_permits=e.false_blocks,
                                  false_blocks=e.false_permits) for e in report.errors]
    return dataclasses.replace(report, false_permits=report.false_blocks,
                               false_blocks=report.false_permits, errors=errors)


@pytest.mark.parametrize("defect", [verify_dropping_the_last_state, verify_swapping_the_kinds],
                         ids=lambda d: d.__name__)
def test_catches_a_broken_verify(defect):
    with pytest.raises(FAILS):
        no_shrink_settings()(verification_counts(defect))()


def test_catches_a_calibration_that_permits_nan(monkeypatch):
    """Defect: the permission rule of calibration as ``not risk > threshold`` (NaN
    permitted), in ``calibration_report`` and ``false_permit_rate``."""
    import shieldkit.calibration as calibration

    monkeypatch.setattr(calibration, "permitted_by_rule", lambda risk, t: ~(risk > t))
    with pytest.raises(FAILS):
        no_shrink_settings()(calibration_counts())()


def choose_the_first_excess(predictor, states, actions, unsafe_truth, max_false_permit_rate):
    """Defect: returns the first excessive risk ``r`` itself, not the float below it."""
    chosen = choose_threshold(predictor, states, actions, unsafe_truth, max_false_permit_rate)
    return chosen if chosen == 1.0 else float(np.nextafter(chosen, 2.0))


def test_catches_a_threshold_chooser_off_by_one_float():
    with pytest.raises(FAILS):
        no_shrink_settings()(calibration_counts(choose_fn=choose_the_first_excess))()


def test_predictor_failures_count_each_failing_visit_once():
    """Regression (verify scored a state with a mistake twice). The same predictor (NaN
    for action 0 of state 0) and two oracles that differ only
    in whether that action is unsafe: expected 1 failure in both reports."""
    for truth in ([[True, False], [False, False]], [[False, False], [False, False]]):
        case = _case([[np.nan, 0.1], [0.0, 0.0]], truth, [0, 1])
        assert verify(case.shield(), case.oracle(), case.states).predictor_failures == 1
