"""Shields built from a finite MDP, and what each one guarantees.

======================  ============================================  ==================
shield                  guarantee (under the model)                   scope
======================  ============================================  ==================
winning region          from a winning state the unsafe set is never  every step, for
                        reached (sure, infinite horizon)              ever
delta (absolute)        every permitted action has least failure      per step
                        probability <= delta within the horizon
relative (lambda)       every permitted action keeps >= lambda of     per step
                        the best one's probability of staying safe
risk budget             P(the episode reaches the unsafe set) <=      the whole episode
                        delta, whatever the agent proposes
======================  ============================================  ==================

A per-step delta-shield does not bound an episode's risk (the risk of each step adds
up); the risk-budget shield does (Hamel-De le Court, Belardinelli and Goodall, 2025): it
carries the budget through the episode, permitting only actions whose least failure
probability fits the remaining budget and passing the unused slack on. Under a model
learned with a confidence bound (:mod:`shieldkit.formal.learned`) each guarantee holds
with the model's confidence ``1 - alpha``.
"""

from __future__ import annotations

from typing import Any, NoReturn

import numpy as np

from shieldkit._decision_table import make_decision
from shieldkit._validation import check_probability
from shieldkit.decision import Decision
from shieldkit.errors import InvalidInputError
from shieldkit.fallback import LEAST_RISKY, Fallback, NonePermittedSpec
from shieldkit.formal.analysis import TOLERANCE
from shieldkit.formal.mdp import FiniteMDP
from shieldkit.formal.predictors import (
    MDPRiskPredictor,
    RelativeRiskPredictor,
    WinningRegionPredictor,
)
from shieldkit.shield import Shield


def delta_shield(mdp: FiniteMDP, delta: float, horizon: int | None = None, *,
                 fallback: str | Fallback = "best", tol: float = TOLERANCE,
                 when_none_permitted: NonePermittedSpec = LEAST_RISKY) -> Shield:
    """Permit ``a`` in ``s`` iff its least failure probability within ``horizon`` steps
    is at most ``delta`` (absolute probabilistic shield; per step).
    ``when_none_permitted``: as for :class:`~shieldkit.Shield`."""
    delta = check_probability(delta, "delta")
    return Shield(MDPRiskPredictor(mdp, horizon, tol).fit(), threshold=delta,
                  fallback=fallback, when_none_permitted=when_none_permitted)


def relative_shield(mdp: FiniteMDP, lam: float, horizon: int | None = None, *,
                    fallback: str | Fallback = "best", tol: float = TOLERANCE,
                    when_none_permitted: NonePermittedSpec = LEAST_RISKY) -> Shield:
    """Permit ``a`` in ``s`` iff ``P(safe | s, a) >= lam * max_a' P(safe | s, a')`` within
    ``horizon`` steps (Jansen et al.'s relative lambda-shield; per step).
    ``when_none_permitted``: as for :class:`~shieldkit.Shield`."""
    lam = check_probability(lam, "lam")
    return Shield(RelativeRiskPredictor(mdp, horizon, tol).fit(), threshold=1.0 - lam,
                  fallback=fallback, when_none_permitted=when_none_permitted)


def winning_region_shield(mdp: FiniteMDP, *, fallback: str | Fallback = "best",
                          when_none_permitted: NonePermittedSpec = LEAST_RISKY) -> Shield:
    """Permit exactly the actions that keep the agent in the winning region (sure
    safety for ever from a winning state; nothing is permitted outside it, where
    ``when_none_permitted`` chooses, as for :class:`~shieldkit.Shield`)."""
    return Shield(WinningRegionPredictor(mdp).fit(), threshold=0.5, fallback=fallback,
                  when_none_permitted=when_none_permitted)


class RiskBudgetShield(Shield):
    """A shield whose guarantee covers the whole episode: P(fail) <= ``delta``.

    The state is augmented with the remaining budget ``b`` (Hamel-De le Court et al.):
    ``b = delta`` at the start of an episode; an action ``a`` is permitted in ``s`` iff
    ``q(s, a) <= b``, where ``q`` is an upper bound of its least probability of ever
    failing (:func:`~shieldkit.formal.analysis.analyse`, unbounded); after the step to
    ``s'`` the budget becomes ``min(1, v(s') + b - q(s, a))``, ``v(s')`` the least risk
    from ``s'``. The safest action always fits, so the shield never runs out of
    permitted actions, and the budget never goes negative.

    Why it holds: with ``M_t`` the budget (1 once failed), ``E[M_{t+1} | past] <= M_t``
    since ``q(s, a) >= P(FAIL | s, a) + sum P(s' | s, a) v(s')``; so ``P(fail by t) <=
    E[M_t] <= delta`` for every t, whatever the agent proposes. If ``delta`` is below
    ``v(s_0)`` no behaviour achieves it: the episode then runs under ``v(s_0)``
    (``episode_bound``).

    Parameters
    ----------
    mdp : FiniteMDP, or a predictor
        The model; or an :class:`~shieldkit.formal.predictors.MDPRiskPredictor` (or the
        learned :class:`~shieldkit.formal.learned.IntervalRiskPredictor`) with
        ``horizon=None``, whose ``risk_table_`` and ``state_risk_`` are the bounds.
    delta : float in [0, 1]
        The episode's failure budget.
    fallback : str or Fallback, default "best"
    when_none_permitted : "least-risky", int or callable, default "least-risky"
        As for :class:`~shieldkit.Shield` (nothing fits only when an environment mask
        removes every action that does).

    Attributes
    ----------
    budget : float or None
        The remaining budget (None before the first episode), as charged at the last
        :meth:`decide`: the executed action's bound is charged when the next step is
        decided, in the state it led to (:meth:`budget_at` tells the budget there
        without charging; :meth:`score`, :meth:`action_mask` and the other queries never
        charge).
    episode_bound : float or None
        The bound in force for the current episode: ``max(delta, v(s_0))``.
    """

    episodic = True

    def __init__(self, mdp: Any, delta: float, *, fallback: str | Fallback = "best",
                 tol: float = TOLERANCE, when_none_permitted: NonePermittedSpec = LEAST_RISKY):
        predictor = (MDPRiskPredictor(mdp, None, tol) if isinstance(mdp, FiniteMDP)
                     else mdp).fit()
        if getattr(predictor, "horizon", None) is not None:
            raise InvalidInputError("a risk budget needs the unbounded analysis "
                                    "(horizon=None): a step's risk must cover the rest "
                                    "of the episode")
        super().__init__(predictor, threshold=1.0, fallback=fallback, precompute=False,
                         when_none_permitted=when_none_permitted)
        self.delta = check_probability(delta, "delta")
        self._q = predictor.risk_table_
        self._v = predictor.state_risk_
        self._available = predictor.available_
        self._q_rows = self._q.tolist()
        self._v_list = self._v.tolist()
        self._available_rows = np.asarray(self._available, dtype=bool).tolist()
        self._n_states = len(self._q_rows)
        self._n_actions = self._q.shape[1]
        self.budget: float | None = None
        self.episode_bound: float | None = None
        #: Steps whose executed action did not fit the budget (possible only when an
        #: environment mask removed every fitting action): the guarantee then lapses.
        self.overdrafts = 0
        self._pending: tuple[int, int] | None = None

    def _index(self, observation: Any) -> int:
        if ((observation.__class__ is int or isinstance(observation, np.integer))
                and 0 <= observation < self._n_states):
            return int(observation)
        return int(self.features(observation)[0])  # type: ignore[misc]  # checks it

    def start_episode(self, observation: Any, *, env: int = 0) -> None:
        s = self._index(observation)
        self.episode_bound = self.budget = max(self.delta, self._v_list[s])
        self._pending = None

    def _next_budget(self, s: int) -> tuple[float, bool]:
        """The budget in ``s`` after the pending step into ``s`` (if any), and whether
        that step overdrew; changes nothing."""
        budget = self._require_budget()
        if self._pending is None:
            return budget, False
        prev, action = self._pending
        slack = budget - self._q_rows[prev][action]
        return min(1.0, self._v_list[s] + max(slack, 0.0)), slack < 0.0

    def _budget_at(self, s: int) -> float:
        """The budget in ``s``, charging the pending step into ``s`` (decisions only):
        :meth:`_next_budget`'s update, inlined (this runs at every step)."""
        budget = self._require_budget()
        if self._pending is not None:
            prev, action = self._pending
            self._pending = None
            slack = budget - self._q_rows[prev][action]
            if slack < 0.0:
                self.overdrafts += 1
                slack = 0.0
            self.budget = budget = min(1.0, self._v_list[s] + slack)
        return budget

    def budget_at(self, observation: Any) -> float:
        """The budget :meth:`decide` would use in ``observation``.

        Pure: the last decided step's charge ``min(1, v(s') + b - q(s, a))`` is computed
        for ``s' = observation`` but applied only by the next :meth:`decide`, as
        :meth:`score`, :meth:`risk`, :meth:`action_mask`, :meth:`safe_actions` and
        :meth:`score_observations` apply nothing either.

        Parameters
        ----------
        observation : int or observation
            A state index (or an observation the feature map turns into one).

        Returns
        -------
        float in [0, 1]
        """
        return self._next_budget(self._index(observation))[0]

    def _mask(self, s: int, budget: float) -> np.ndarray:
        """The actions of ``s`` that fit ``budget`` (read-only, shared between equal masks)."""
        return self._scorer.mask_of([q <= budget and ok for q, ok in
                                     zip(self._q_rows[s], self._available_rows[s],
                                         strict=True)])

    def _score(self, observation: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk bounds and the actions that fit the budget :meth:`decide` would use
        (:meth:`budget_at`); charges nothing."""
        s = self._index(observation)
        return self._q[s], self._mask(s, self._next_budget(s)[0])

    def decide(self, state: Any, action: int, preferences: Any = None,
               action_mask: Any = None) -> Decision:
        """As :meth:`Shield.decide`, against the remaining budget; the executed action's
        bound is charged to the budget at the next decision."""
        if action.__class__ is not int or not 0 <= action < self._n_actions:
            self._check_action(action)
        s = self._index(state)
        mask = self._mask(s, self._budget_at(s))
        risk = self._q[s]
        if action_mask is not None:
            mask = mask & self._check_mask(action_mask)
        if mask[action]:
            self._stats.decisions += 1
            decision = make_decision(int(action), int(action), risk, mask, False, False)
        else:
            decision = self._replacer.replace(
                state, int(action), risk, mask, preferences,
                None if action_mask is None else self._check_mask(action_mask),
                self._q_rows[s])
        self._pending = (s, decision.action)
        return decision

    def decide_scored(self, state: Any, action: int, risk: np.ndarray, permitted: np.ndarray,
                      preferences: Any = None, action_mask: Any = None) -> Decision:
        """:meth:`decide` where ``permitted`` may remove permissions further; the executed
        action is charged to the budget like any other."""
        mask = np.asarray(permitted, dtype=bool)
        if action_mask is not None:
            mask = mask & self._check_mask(action_mask)
        return self.decide(state, action, preferences, mask)

    def score_observations(self, observations: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk bounds and the actions that fit the budget :meth:`decide` would use in
        each observation (:meth:`budget_at`, as :meth:`score`); charges nothing."""
        self._require_budget()
        index = [self._index(obs) for obs in observations]
        budgets = np.array([self._next_budget(s)[0] for s in index], dtype=np.float64)
        risk = self._q[index].reshape(-1, self._n_actions)
        return risk, (risk <= budgets[:, None]) & self._available[index].reshape(risk.shape)

    def score_batch(self, states: Any) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`score_observations` of encoded states (one state index per row)."""
        return self.score_observations(self._scorer.encode_batch(states)[:, 0].astype(int))

    def _require_budget(self) -> float:
        if self.budget is None:
            raise InvalidInputError("call start_episode(first observation) before the "
                                    "first decision of an episode")
        return self.budget

    def decide_batch(self, *args: Any, **kwargs: Any) -> NoReturn:
        """Not available: a budget follows one episode (use :meth:`decide` per step)."""
        raise InvalidInputError("a RiskBudgetShield decides one episode's steps in order; "
                                "decide_batch would mix episodes")
