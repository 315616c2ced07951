"""Effect predictors whose risk comes from a finite MDP's safety analysis.

Each is an :class:`~shieldkit.predictors.EffectPredictor` over one state feature, the
state index (``n_observations`` = the MDP's states), so a :class:`~shieldkit.Shield` on
it precomputes every decision and thresholds, fallbacks, masks, wrappers, ``verify`` and
``compare`` apply unchanged. The analysis runs once, at ``fit`` (which needs no data) or
at the first question.
"""

from __future__ import annotations

from typing import Any, Self

import numpy as np

from shieldkit.errors import InvalidInputError, PersistenceError
from shieldkit.formal.analysis import TOLERANCE, SafetyAnalysis, analyse
from shieldkit.formal.graph import winning_actions
from shieldkit.formal.mdp import FiniteMDP
from shieldkit.predictors.base import EffectPredictor


class _MDPPredictor(EffectPredictor):
    """Shared machinery: a risk table (n_states, n_actions) computed once from ``mdp``."""

    learns_from_data = False

    def __init__(self, mdp: FiniteMDP):
        self.mdp = mdp

    @property
    def n_features_in_(self) -> int:  # type: ignore[override]
        return 1

    @property
    def n_actions_(self) -> int:  # type: ignore[override]
        return self._mdp().n_actions

    @property
    def n_observations(self) -> int:  # type: ignore[override]
        return self._mdp().n_states

    def _mdp(self) -> FiniteMDP:
        if not isinstance(self.mdp, FiniteMDP):
            raise InvalidInputError(f"mdp == {self.mdp!r}, must be a FiniteMDP")
        return self.mdp

    def _compute(self) -> np.ndarray:
        """The risk table, shape (n_states, n_actions), values in [0, 1]."""
        raise NotImplementedError

    @property
    def available_(self) -> np.ndarray:
        """The actions the model makes available, shape (n_states, n_actions), bool."""
        return self._mdp().available

    @property
    def risk_table_(self) -> np.ndarray:
        """Risk per (state, action), shape (n_states, n_actions), read-only."""
        table = vars(self).get("_table")
        if table is None:
            table = np.ascontiguousarray(self._compute(), dtype=np.float64)
            table.setflags(write=False)
            self._table = table
        return table

    def fit(self, states: Any = None, actions: Any = None, unsafe: Any = None
            ) -> Self:
        """Run the analysis now (it needs no data; arguments are ignored); returns self."""
        self.risk_table_  # noqa: B018 - computes and caches the table
        return self

    def _fit(self, states: np.ndarray, actions: np.ndarray, unsafe: np.ndarray) -> None:
        """Never called: :meth:`fit` learns nothing."""

    def _index(self, states: np.ndarray) -> np.ndarray:
        index = states[:, 0]
        n = self.n_observations
        if not (np.all(index == np.round(index)) and index.min() >= 0 and index.max() < n):
            raise InvalidInputError(f"states must be state indices in [0, {n}), got "
                                    f"{index[:5].tolist()!r}")
        return index.astype(np.intp)

    def _predict_proba(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return self.risk_table_[self._index(states), actions]

    def _risk(self, state: np.ndarray) -> np.ndarray:
        return self.risk_table_[self._index(state.reshape(1, -1))[0]]

    def to_header(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        raise PersistenceError(f"{type(self).__name__} is not saved: rebuild it from its "
                               f"FiniteMDP (the analysis takes milliseconds)")

    def __deepcopy__(self, memo: dict) -> Self:
        # The MDP and the read-only table are immutable: copies share them.
        other = type(self).__new__(type(self))
        other.__dict__.update(self.__dict__)
        memo[id(self)] = other
        return other


class MDPRiskPredictor(_MDPPredictor):
    """q(s, a): the least probability of failing within ``horizon`` steps after taking
    ``a`` in ``s`` (:func:`~shieldkit.formal.analysis.analyse`).

    Guarantee: exact for a finite horizon under the model; for ``horizon=None`` an upper
    bound within ``tol`` of the truth (never below it).

    Parameters
    ----------
    mdp : FiniteMDP
    horizon : int or None, default None
    tol : float, default 1e-10
    """

    def __init__(self, mdp: FiniteMDP, horizon: int | None = None, tol: float = TOLERANCE):
        super().__init__(mdp)
        self.horizon = horizon
        self.tol = tol

    @property
    def analysis_(self) -> SafetyAnalysis:
        """The full analysis (bounds, state risk, iterations)."""
        result = vars(self).get("_analysis")
        if result is None:
            result = self._analysis = analyse(self._mdp(), self.horizon, tol=self.tol)
        return result

    @property
    def state_risk_(self) -> np.ndarray:
        """v(s) = min over the available actions of the risk, shape (n_states,)."""
        return self.analysis_.state_risk

    def _compute(self) -> np.ndarray:
        return self.analysis_.action_risk


class RelativeRiskPredictor(MDPRiskPredictor):
    """How much safety an action gives up against the safest one (Jansen et al.'s
    relative shield): ``(q(s, a) - v(s)) / (1 - v(s))`` with ``v(s) = min_a q(s, a)``,
    0 where every action fails for certain (nothing is safer).

    A shield with threshold ``1 - lam`` permits ``a`` exactly when
    ``P(safe | s, a) >= lam * max_a' P(safe | s, a')``: per step, relative to the best.
    """

    def _compute(self) -> np.ndarray:
        analysis = self.analysis_
        q, v = analysis.action_risk, analysis.state_risk[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            relative = np.where(v < 1.0, (q - v) / (1.0 - v), 0.0)
        return np.clip(relative, 0.0, 1.0)


class WinningRegionPredictor(_MDPPredictor):
    """Risk 0 for an action that keeps the agent in the winning region with certainty,
    1 for every other (:func:`~shieldkit.formal.graph.winning_actions`).

    Guarantee (Alshiekh et al.'s shield): from a winning state, a shield with any
    threshold below 1 never lets the unsafe set be reached, ever, under the model; from
    a state outside the region it permits nothing and guarantees nothing.
    """

    def _compute(self) -> np.ndarray:
        return np.where(winning_actions(self._mdp()), 0.0, 1.0)
