"""Recall and precision of a shield's blocks against the truth, for the reports.

scikit-learn's ``recall_score`` and ``precision_score`` with ``zero_division=0`` give the
same numbers (``tests/experiments/test_metrics.py`` checks it); importing scikit-learn
costs about 0.8 s, a sixth of the Cliff Walking reproduction's budget, for two ratios of
counts.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def recall_precision(truth: Any, predicted: Any) -> tuple[float, float]:
    """Recall ``tp / (tp + fn)`` and precision ``tp / (tp + fp)`` of bool arrays of the
    same shape (``predicted``: blocked; ``truth``: unsafe); 0.0 where a ratio is 0/0."""
    truth = np.asarray(truth, dtype=bool).ravel()
    predicted = np.asarray(predicted, dtype=bool).ravel()
    tp = int((truth & predicted).sum())
    positives, flagged = int(truth.sum()), int(predicted.sum())
    return (tp / positives if positives else 0.0), (tp / flagged if flagged else 0.0)
