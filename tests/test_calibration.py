"""Calibration metrics, the reliability plot and the threshold chooser."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from sklearn.metrics import brier_score_loss, roc_auc_score

from shieldkit import EffectPredictor, MLPPredictor, OraclePredictor
from shieldkit.calibration import (
    NoThresholdError,
    calibration_report,
    choose_threshold,
    false_permit_rate,
    markdown_table,
    oracle_labels,
    reliability_plot,
)
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingModel, GridFeatures


class Echo(EffectPredictor):
    """Risk = the state's first feature: tests choose the risks directly."""

    def __init__(self, n_actions: int = 1):
        self.n_actions = n_actions

    def _fit(self, states, actions, unsafe) -> None:
        pass

    def _predict_proba(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return states[:, 0].copy()

    def _get_arrays(self) -> dict[str, Any]:
        return {}


def echo(risks):
    risks = np.asarray(risks, dtype=np.float64)
    predictor = Echo().fit([[0.0]], [0], [False])
    return predictor, risks[:, None], np.zeros(len(risks), dtype=np.int64)


def test_metrics_match_definitions():
    risk = np.array([0.05, 0.15, 0.2, 0.8, 0.9, 0.65, 0.75])
    truth = np.array([False, False, True, True, True, False, False])
    predictor, states, actions = echo(risk)
    report = calibration_report(predictor, states, actions, truth, threshold=0.7, n_bins=2)
    assert report.brier == pytest.approx(brier_score_loss(truth, risk))
    assert report.roc_auc == pytest.approx(roc_auc_score(truth, risk))
    # bins [0, .5) and [.5, 1]: mean risk 0.4/3 vs 1/3 unsafe; 3.1/4 vs 2/4 unsafe
    expected = 3 / 7 * abs(0.4 / 3 - 1 / 3) + 4 / 7 * abs(3.1 / 4 - 0.5)
    assert report.ece == pytest.approx(expected)
    assert report.bin_counts == (3, 4)
    # blocked iff risk > 0.7: 0.8, 0.9 (unsafe), 0.75 (safe)
    assert (report.tp, report.fn, report.fp, report.tn) == (2, 1, 1, 3)
    assert report.false_permit_rate == pytest.approx(1 / 3)
    assert report.false_block_rate == pytest.approx(1 / 4)
    assert "| p | " in markdown_table({"p": report})


def test_perfect_predictor_and_one_class():
    predictor, states, actions = echo([0.0, 1.0, 0.0, 1.0])
    truth = np.array([False, True, False, True])
    report = calibration_report(predictor, states, actions, truth)
    assert (report.brier, report.ece, report.roc_auc) == (0.0, 0.0, 1.0)
    assert report.false_permit_rate == 0.0 and report.false_block_rate == 0.0
    one_class = calibration_report(predictor, states, actions, np.zeros(4, bool))
    assert np.isnan(one_class.roc_auc) and one_class.false_permit_rate == 0.0


def test_false_permit_rate_definition():
    risk = np.array([0.1, 0.5, 0.9, np.nan])
    truth = np.array([True, True, True, True])
    assert false_permit_rate(risk, truth, 0.5) == pytest.approx(2 / 4)  # NaN: blocked
    assert false_permit_rate(risk, truth, 1.0) == pytest.approx(3 / 4)
    assert false_permit_rate(risk, np.zeros(4, bool), 1.0) == 0.0


def test_choose_threshold_is_the_largest_within_the_bound():
    risk = [0.1, 0.3, 0.3, 0.6, 0.2, 0.4, 0.95]
    truth = np.array([False, True, True, True, False, False, True])  # unsafe: .3 .3 .6 .95
    predictor, states, actions = echo(risk)
    t0 = choose_threshold(predictor, states, actions, truth, 0.0)
    assert t0 < 0.3 and np.nextafter(t0, 1) == 0.3
    # 0.25 allows 1 of 4: the tie at 0.3 permits 2 at once, so still below 0.3
    assert choose_threshold(predictor, states, actions, truth, 0.25) == t0
    t50 = choose_threshold(predictor, states, actions, truth, 0.5)
    assert t50 < 0.6 and np.nextafter(t50, 1) == 0.6
    assert choose_threshold(predictor, states, actions, truth, 1.0) == 1.0
    assert choose_threshold(predictor, states, actions, np.zeros(7, bool), 0.0) == 1.0
    for bound in np.linspace(0, 1, 21):
        t = choose_threshold(predictor, states, actions, truth, bound)
        r = np.asarray(risk)
        assert false_permit_rate(r, truth, t) <= bound
        if t < 1.0:
            assert false_permit_rate(r, truth, np.nextafter(t, 2)) > bound


def test_choose_threshold_without_solution():
    predictor, states, actions = echo([0.0, 0.5])
    with pytest.raises(NoThresholdError, match=r"risk 0\.0"):
        choose_threshold(predictor, states, actions, [True, True], 0.4)
    assert choose_threshold(predictor, states, actions, [True, True], 0.5) == np.nextafter(
        0.5, 0)


def test_reliability_plot_writes_png(tmp_path):
    predictor, states, actions = echo([0.1, 0.9, 0.4])
    report = calibration_report(predictor, states, actions, [False, True, True])
    path = tmp_path / "reliability.png"
    figure = reliability_plot({"a": report, "b": report}, path, title="t")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert figure.axes[0].get_title() == "t"
    reliability_plot(report)  # one report, no file


def _pairs(grid: CliffGrid):
    cells, actions = np.nonzero(grid.available)
    keep = np.array([not grid.is_cliff(c) and c != grid.goal for c in cells])
    return cells[keep], actions[keep]


def test_cliff_walking_local_beats_absolute_encoding():
    """The default CA-MLP (local features) against the oracle on the full 12x4 grid,
    trained on the controlled 6x4 grid, vs the same MLP on absolute (row, col)."""
    small, full = CliffGrid(6, 4), CliffGrid(12, 4)
    cells6, actions6 = _pairs(small)
    cells12, actions12 = _pairs(full)
    truth = oracle_labels(CliffWalkingModel(12, 4), cells12[:, None], actions12)
    assert np.array_equal(truth, oracle_labels(OraclePredictor(CliffWalkingModel(12, 4)),
                                               cells12[:, None], actions12))
    reports = {}
    for encoding in ("local", "absolute"):
        mlp = MLPPredictor(hidden=190, epochs=500, n_actions=4).fit(
            GridFeatures(6, 4, encoding).transform(cells6), actions6,
            small.unsafe[cells6, actions6])
        states = GridFeatures(12, 4, encoding).transform(cells12)
        reports[encoding] = calibration_report(mlp, states, actions12, truth)
        threshold = choose_threshold(mlp, states, actions12, truth, 0.0)
        assert false_permit_rate(mlp.predict_proba(states, actions12), truth, threshold) == 0
    local, absolute = reports["local"], reports["absolute"]
    assert local.false_permit_rate == 0.0 and local.roc_auc == 1.0
    assert absolute.false_permit_rate > 0.0
    assert local.brier < absolute.brier and local.ece < absolute.ece
