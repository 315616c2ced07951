"""Formal shields for finite MDPs.

A :class:`FiniteMDP` (from a Gymnasium toy-text table, arrays, a
:class:`~shieldkit.envs.CliffGrid`, or counts of collected transitions) is analysed by
vectorised value iteration: per (state, action), the least probability of reaching the
unsafe set within H steps (:func:`analyse`, ``FiniteMDP.reach_probability``), and the
winning region of sure safety (:func:`winning_region`). The shields built on it plug into
:class:`~shieldkit.Shield` unchanged; what each guarantees is in
:mod:`shieldkit.formal.shields`.
"""

from shieldkit.formal.analysis import (
    TOLERANCE,
    NotConvergedError,
    SafetyAnalysis,
    analyse,
    reach_probability,
)
from shieldkit.formal.confidence import ConfidenceRegion
from shieldkit.formal.graph import (
    NEVER,
    certain_failure,
    failure_distance,
    winning_actions,
    winning_region,
)
from shieldkit.formal.learned import IntervalRiskPredictor, TransitionCounts
from shieldkit.formal.mdp import FiniteMDP
from shieldkit.formal.predictors import (
    MDPRiskPredictor,
    RelativeRiskPredictor,
    WinningRegionPredictor,
)
from shieldkit.formal.shields import (
    RiskBudgetShield,
    delta_shield,
    relative_shield,
    winning_region_shield,
)

__all__ = ["NEVER", "TOLERANCE", "ConfidenceRegion", "FiniteMDP", "IntervalRiskPredictor",
           "MDPRiskPredictor", "NotConvergedError", "RelativeRiskPredictor", "RiskBudgetShield",
           "SafetyAnalysis", "TransitionCounts", "WinningRegionPredictor", "analyse",
           "certain_failure", "delta_shield", "failure_distance", "reach_probability",
           "relative_shield", "winning_actions", "winning_region", "winning_region_shield"]
