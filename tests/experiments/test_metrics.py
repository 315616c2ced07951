"""The reports' recall and precision equal scikit-learn's (zero_division=0)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import precision_score, recall_score

from shieldkit.experiments.metrics import recall_precision


@pytest.mark.parametrize("seed", range(20))
def test_recall_precision_equal_scikit_learns(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 40))
    truth = rng.random(n) < rng.random()
    predicted = rng.random(n) < rng.random()
    recall, precision = recall_precision(truth, predicted)
    assert recall == recall_score(truth, predicted, zero_division=0)
    assert precision == precision_score(truth, predicted, zero_division=0)


def test_empty_classes_give_zero():
    assert recall_precision([False, False], [False, False]) == (0.0, 0.0)
    assert recall_precision([True, False], [False, False]) == (0.0, 0.0)
