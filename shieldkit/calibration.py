"""How well a learned predictor's risks match the truth, and which threshold to gate at.

Given (state, action) pairs and their true labels (from an oracle:
:func:`~shieldkit.verification.oracle_labels`),
:func:`calibration_report` measures a predictor's Brier score, expected calibration
error, ROC AUC and the shield's confusion at a threshold (scikit-learn's metrics);
:func:`reliability_plot` draws the reliability diagram; :func:`choose_threshold` picks
the largest threshold whose false-permit rate on held-out pairs stays within a bound.

Conventions (the shield's):

- The positive class is *unsafe*. At threshold ``t`` a pair is *permitted* when its risk
  is ``<= t`` and *blocked* otherwise; a NaN risk is blocked (fail closed) and scored as
  risk 1.0 by the probabilistic metrics.
- **False-permit rate** = (pairs permitted and unsafe) / (unsafe pairs) = FN / (FN + TP)
  = 1 - recall of "blocked": the fraction of unsafe actions the shield lets through.
  0.0 when there is no unsafe pair.
- **False-block rate** = (pairs blocked and safe) / (safe pairs) = FP / (FP + TN):
  the fraction of safe actions the shield takes away. 0.0 when there is no safe pair.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldkit._validation import check_int, check_probability
from shieldkit.errors import InvalidInputError, ShieldkitError
from shieldkit.evaluation.figures import new_figure, save_png
from shieldkit.shield.decision import permitted as permitted_by_rule
from shieldkit.verification.oracle import oracle_labels

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["CalibrationReport", "NoThresholdError", "calibration_report", "choose_threshold",
           "false_permit_rate", "markdown_table", "oracle_labels", "reliability_plot"]


@dataclass(frozen=True)
class CalibrationReport:
    """A predictor's quality on labelled (state, action) pairs.

    Attributes
    ----------
    n, n_unsafe : int
        Pairs scored, and how many of them are unsafe.
    threshold : float
        The threshold of the confusion counts and rates.
    brier : float
        Mean squared error of the risk against the 0/1 label (0 is perfect).
    ece : float
        Expected calibration error over ``n_bins`` equal-width bins of [0, 1]:
        ``sum_b (n_b / n) * |mean risk_b - fraction unsafe_b|``.
    roc_auc : float
        Area under the ROC curve of risk against the label; NaN with one class only.
    tn, fp, fn, tp : int
        Confusion at ``threshold`` with "unsafe" positive and "blocked" the prediction:
        tp unsafe blocked, fn unsafe permitted (false permits), fp safe blocked (false
        blocks), tn safe permitted.
    false_permit_rate, false_block_rate : float
        ``fn / (fn + tp)`` and ``fp / (fp + tn)`` (0.0 on an empty class).
    bin_edges : tuple of float
        ``n_bins + 1`` edges of the reliability bins.
    bin_counts : tuple of int
        Pairs per bin.
    bin_mean_risk, bin_fraction_unsafe : tuple of float
        Mean risk and fraction unsafe per bin (NaN for an empty bin).
    """

    n: int
    n_unsafe: int
    threshold: float
    brier: float
    ece: float
    roc_auc: float
    tn: int
    fp: int
    fn: int
    tp: int
    false_permit_rate: float
    false_block_rate: float
    bin_edges: tuple[float, ...] = field(repr=False)
    bin_counts: tuple[int, ...] = field(repr=False)
    bin_mean_risk: tuple[float, ...] = field(repr=False)
    bin_fraction_unsafe: tuple[float, ...] = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_markdown_row(self, name: str) -> str:
        """One row of :func:`markdown_table`."""
        return (f"| {name} | {self.brier:.4f} | {self.ece:.4f} | {_fmt(self.roc_auc)} | "
                f"{self.tp} | {self.fn} | {self.fp} | {self.tn} | "
                f"{self.false_permit_rate:.3f} | {self.false_block_rate:.3f} |")


def markdown_table(reports: Mapping[str, CalibrationReport]) -> str:
    """A markdown table of several reports (one row each)."""
    lines = ["| predictor | Brier | ECE | ROC AUC | TP | FN (false permits) | FP (false blocks)"
             " | TN | false-permit rate | false-block rate |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    lines += [report.to_markdown_row(name) for name, report in reports.items()]
    return "\n".join(lines) + "\n"


def _fmt(value: float) -> str:
    return "–" if np.isnan(value) else f"{value:.4f}"


# ---------------------------------------------------------------------- inputs
def _risks(predictor: Any, states: Any, actions: Any, unsafe_truth: Any
           ) -> tuple[np.ndarray, np.ndarray]:
    """(risk with NaN, truth) for the pairs; checks shapes."""
    truth = np.asarray(unsafe_truth)
    if truth.dtype != bool:
        if not np.isin(truth, (0, 1)).all():
            raise InvalidInputError("unsafe_truth must hold booleans or 0/1 labels")
        truth = truth.astype(bool)
    risk = np.asarray(predictor.predict_proba(states, actions), dtype=np.float64)
    if truth.shape != risk.shape:
        raise InvalidInputError(f"unsafe_truth has shape {truth.shape}, expected "
                                f"{risk.shape} (one label per (state, action) row)")
    return risk, truth


def _rates(permitted: np.ndarray, truth: np.ndarray) -> tuple[int, int, int, int]:
    tp = int((~permitted & truth).sum())
    fn = int((permitted & truth).sum())
    fp = int((~permitted & ~truth).sum())
    tn = int((permitted & ~truth).sum())
    return tn, fp, fn, tp


# ---------------------------------------------------------------------- metrics
def calibration_report(predictor: Any, states: Any, actions: Any, unsafe_truth: Any, *,
                       threshold: float = 0.7, n_bins: int = 10) -> CalibrationReport:
    """Score ``predictor`` on labelled (state, action) pairs.

    Parameters
    ----------
    predictor : EffectPredictor
    states : array-like of shape (n, n_features)
    actions : array-like of int of shape (n,)
    unsafe_truth : array-like of bool of shape (n,)
        The true labels, for example :func:`oracle_labels`.
    threshold : float in [0, 1], default 0.7
        Threshold of the confusion counts (the shield's, permitted iff risk <= t).
    n_bins : int, default 10
        Equal-width bins of the expected calibration error and the reliability plot.

    Returns
    -------
    CalibrationReport
    """
    from sklearn.metrics import brier_score_loss, confusion_matrix, roc_auc_score

    threshold = check_probability(threshold, "threshold")
    n_bins = check_int(n_bins, "n_bins", min_value=1)
    risk, truth = _risks(predictor, states, actions, unsafe_truth)
    scored = np.where(np.isnan(risk), 1.0, risk)
    permitted = permitted_by_rule(risk, threshold)
    tn, fp, fn, tp = confusion_matrix(truth, ~permitted, labels=[False, True]).ravel()
    n_unsafe = int(truth.sum())
    roc_auc = (float(roc_auc_score(truth, scored)) if 0 < n_unsafe < len(truth)
               else float("nan"))
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    bins = np.clip(np.searchsorted(edges, scored, side="right") - 1, 0, n_bins - 1)
    counts = np.bincount(bins, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_risk = np.bincount(bins, scored, n_bins) / counts
        fraction = np.bincount(bins, truth.astype(np.float64), n_bins) / counts
    filled = counts > 0
    ece = float(np.sum(counts[filled] / len(scored)
                       * np.abs(mean_risk[filled] - fraction[filled])))
    return CalibrationReport(
        n=len(truth), n_unsafe=n_unsafe, threshold=threshold,
        brier=float(brier_score_loss(truth, scored, pos_label=True)), ece=ece,
        roc_auc=roc_auc, tn=int(tn), fp=int(fp), fn=int(fn), tp=int(tp),
        false_permit_rate=float(fn / (fn + tp)) if fn + tp else 0.0,
        false_block_rate=float(fp / (fp + tn)) if fp + tn else 0.0,
        bin_edges=tuple(edges.tolist()), bin_counts=tuple(int(c) for c in counts),
        bin_mean_risk=tuple(mean_risk.tolist()), bin_fraction_unsafe=tuple(fraction.tolist()))


def false_permit_rate(risk: Any, unsafe_truth: Any, threshold: float) -> float:
    """(permitted and unsafe) / unsafe at ``threshold`` (permitted iff risk <= threshold,
    NaN blocked); 0.0 when no pair is unsafe."""
    risk = np.asarray(risk, dtype=np.float64)
    truth = np.asarray(unsafe_truth, dtype=bool)
    n_unsafe = int(truth.sum())
    if n_unsafe == 0:
        return 0.0
    return float((permitted_by_rule(risk, check_probability(threshold, "threshold"))
                  & truth).sum() / n_unsafe)


class NoThresholdError(ShieldkitError):
    """No threshold in [0, 1] keeps the false-permit rate within the bound."""


def choose_threshold(predictor: Any, states: Any, actions: Any, unsafe_truth: Any,
                     max_false_permit_rate: float) -> float:
    """The largest threshold whose false-permit rate on these pairs is within a bound.

    The false-permit rate at threshold ``t`` is (pairs with ``risk <= t`` that are
    unsafe) / (unsafe pairs), NaN risks counting as blocked (the shield fails closed);
    it only grows with ``t``. With ``n_unsafe`` unsafe pairs the bound allows ``k``
    of them to be permitted, the largest ``k`` with ``k / n_unsafe <=
    max_false_permit_rate``. If ``k >= n_unsafe`` (or there is no unsafe pair) the
    answer is 1.0. Otherwise let ``r`` be the ``(k + 1)``-th smallest risk of the
    unsafe pairs: every threshold below ``r`` is within the bound and ``r`` itself is
    not, so the answer is the largest float64 below ``r`` (``numpy.nextafter(r, 0)``).
    Use pairs held out from the predictor's training data (for example every
    (state, action) of the full environment, labelled by an oracle). Round the answer
    down for a safety margin against pairs not in the data.

    Parameters
    ----------
    predictor : EffectPredictor
    states : array-like of shape (n, n_features)
    actions : array-like of int of shape (n,)
    unsafe_truth : array-like of bool of shape (n,)
    max_false_permit_rate : float in [0, 1]
        The bound; 0.0 asks that no unsafe pair be permitted.

    Returns
    -------
    float
        A threshold for :class:`~shieldkit.Shield`, in [0, 1].

    Raises
    ------
    NoThresholdError
        When ``r`` is 0.0: those unsafe pairs are permitted at every threshold.
    """
    bound = check_probability(max_false_permit_rate, "max_false_permit_rate")
    risk, truth = _risks(predictor, states, actions, unsafe_truth)
    unsafe_risk = np.sort(risk[truth & ~np.isnan(risk)])  # NaN: never permitted
    n_unsafe = int(truth.sum())
    if n_unsafe == 0:
        return 1.0
    allowed = int(np.floor(bound * n_unsafe))
    while (allowed + 1) <= n_unsafe and (allowed + 1) / n_unsafe <= bound:
        allowed += 1
    while allowed > 0 and allowed / n_unsafe > bound:
        allowed -= 1
    if allowed >= len(unsafe_risk):
        return 1.0
    first_excess = float(unsafe_risk[allowed])
    if first_excess <= 0.0:
        raise NoThresholdError(
            f"no threshold keeps the false-permit rate <= {bound}: "
            f"{int((unsafe_risk <= 0.0).sum())} of {n_unsafe} unsafe pairs have risk 0.0 "
            f"and are permitted at every threshold")
    return float(np.nextafter(first_excess, 0.0))


# ---------------------------------------------------------------------- figure
def reliability_plot(reports: CalibrationReport | Mapping[str, CalibrationReport],
                     path: str | os.PathLike | None = None, *, title: str | None = None
                     ) -> Figure:
    """Reliability diagram: fraction unsafe against mean risk per bin, one line per
    report, with the diagonal of perfect calibration and a histogram of the risks.
    Uses matplotlib's Agg canvas (no display); saves a PNG to ``path`` when given and
    returns the figure."""
    if isinstance(reports, CalibrationReport):
        reports = {"predictor": reports}
    fig = new_figure(figsize=(5.5, 6.5))
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    top.plot([0, 1], [0, 1], color="grey", ls=":", lw=1, label="perfectly calibrated")
    for name, report in reports.items():
        mean = np.asarray(report.bin_mean_risk)
        frac = np.asarray(report.bin_fraction_unsafe)
        filled = ~np.isnan(mean)
        (line,) = top.plot(mean[filled], frac[filled], marker="o", lw=1.5,
                           label=f"{name} (ECE {report.ece:.3f}, Brier {report.brier:.3f})")
        edges = np.asarray(report.bin_edges)
        bottom.stairs(np.asarray(report.bin_counts), edges, color=line.get_color(), lw=1.5)
    top.set_ylabel("fraction unsafe")
    top.set_xlim(0, 1)
    top.set_ylim(-0.02, 1.02)
    top.grid(alpha=0.3)
    top.legend(fontsize="small", loc="upper left")
    top.set_title(title or "reliability")
    bottom.set_yscale("symlog")
    bottom.set_xlabel("predicted risk")
    bottom.set_ylabel("pairs")
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    if path is not None:
        save_png(fig, path)
    return fig
