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

from typing import Any

import numpy as np

from shieldkit._validation import check_probability
from shieldkit.errors import InvalidInputError
from shieldkit.fallback import LEAST_RISKY, Fallback, NonePermittedSpec
from shieldkit.formal.analysis import TOLERANCE
from shieldkit.formal.mdp import FiniteMDP
from shieldkit.formal.predictors import (
    MDPRiskPredictor,
    RelativeRiskPredictor,
    WinningRegionPredictor,
)
from shieldkit.shield import Shield, StatefulShield
from shieldkit.shield.rows import Row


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


class RiskBudgetShield(StatefulShield):
    """A shield whose guarantee covers the whole episode: P(fail) <= ``delta``.

    The state is augmented with the remaining budget ``b`` (Hamel-De le Court et al.):
    ``b = max(delta, v(s_0))`` at the start of an episode; an action ``a`` is permitted
    in ``s`` iff ``q(s, a) <= b``, where ``q`` is an upper bound of its least probability
    of ever failing (:func:`~shieldkit.formal.analysis.analyse`, unbounded); after the
    executed step to ``s'`` (:meth:`observe`) the budget becomes ``min(1, v(s') + b -
    q(s, a))``, ``v(s')`` the least risk from ``s'``. The safest action always fits, so
    the shield never runs out of permitted actions, and the budget never goes negative.

    Why it holds: with ``M_t`` the budget (1 once failed), ``E[M_{t+1} | past] <= M_t``
    since ``q(s, a) >= P(FAIL | s, a) + sum P(s' | s, a) v(s')``; so ``P(fail by t) <=
    E[M_t] <= delta`` for every t, whatever the agent proposes. If ``delta`` is below
    ``v(s_0)`` no behaviour achieves it: the episode then runs under ``v(s_0)``
    (``episode_bound``).

    The budget is the shield's memory (:class:`~shieldkit.shield.StatefulShield`): one
    per sub-environment, started by :meth:`start_episode` and charged by
    :meth:`observe`, which every wrapper and the episode loop call.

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
        Sub-environment 0's remaining budget (None before its first episode);
        :meth:`budget_at` gives any sub-environment's.
    episode_bound : float or None
        The bound in force for sub-environment 0's episode: ``max(delta, v(s_0))``.
    overdrafts : int
        Steps whose executed action did not fit the budget (possible only when an
        environment mask removed every fitting action): the guarantee then lapses.
    """

    episode_attributes = (*StatefulShield.episode_attributes, "_bounds")

    def __init__(self, mdp: Any, delta: float, *, fallback: str | Fallback = "best",
                 tol: float = TOLERANCE, when_none_permitted: NonePermittedSpec = LEAST_RISKY):
        predictor = (MDPRiskPredictor(mdp, None, tol) if isinstance(mdp, FiniteMDP)
                     else mdp).fit()
        if getattr(predictor, "horizon", None) is not None:
            raise InvalidInputError("a risk budget needs the unbounded analysis "
                                    "(horizon=None): a step's risk must cover the rest "
                                    "of the episode")
        # threshold 1: the predictor's rule permits every valid bound; the budget
        # restricts (restrict), so the table is the bounds' and decisions stay lookups.
        super().__init__(predictor, threshold=1.0, fallback=fallback,
                         when_none_permitted=when_none_permitted)
        self.delta = check_probability(delta, "delta")
        self._q_rows = predictor.risk_table_.tolist()
        self._v_list = predictor.state_risk_.tolist()
        self._available_rows = np.asarray(predictor.available_, dtype=bool).tolist()
        self._n_states = len(self._q_rows)
        self._bounds: dict[int, float] = {}
        self.overdrafts = 0

    def _index(self, observation: Any) -> int:
        if ((observation.__class__ is int or isinstance(observation, np.integer))
                and 0 <= observation < self._n_states):
            return int(observation)
        return int(self.features(observation)[0])  # type: ignore[misc]  # checks it

    # ------------------------------------------------------------------ the memory
    def initial_memory(self, observation: Any) -> float:
        """``max(delta, v(s_0))``: the budget of an episode that starts in ``s_0``."""
        return max(self.delta, self._v_list[self._index(observation)])

    def start_episode(self, observation: Any, *, env: int = 0) -> None:
        """Start sub-environment ``env``'s episode with the budget ``max(delta, v(s_0))``."""
        super().start_episode(observation, env=env)
        self._bounds[env] = self.memory(env)

    def next_memory(self, memory: float, observation: Any, action: int,
                    next_observation: Any, info: Any) -> float:
        """``min(1, v(s') + b - q(s, a))``, counting an overdraft (``b < q(s, a)``)."""
        slack = memory - self._q_rows[self._index(observation)][action]
        if slack < 0.0:
            self.overdrafts += 1
            slack = 0.0
        return min(1.0, self._v_list[self._index(next_observation)] + slack)

    def restrict(self, memory: float, observation: Any, row: Row) -> np.ndarray:
        """The available actions whose bound fits the budget ``memory``."""
        s = self._index(observation)
        return self._scorer.mask_of([q <= memory and ok for q, ok in
                                     zip(self._q_rows[s], self._available_rows[s],
                                         strict=True)])

    # ------------------------------------------------------------------ reading it
    @property
    def budget(self) -> float | None:
        """Sub-environment 0's remaining budget (None before its first episode)."""
        return self._memories.get(0)

    @property
    def episode_bound(self) -> float | None:
        """The bound in force for sub-environment 0's episode."""
        return self._bounds.get(0)

    def memory_info(self, *, env: int = 0) -> dict[str, Any]:
        """``{"budget": the remaining budget}`` of sub-environment ``env`` (None before its
        first episode)."""
        return {"budget": self._memories.get(env)}

    def budget_at(self, observation: Any = None, *, env: int = 0) -> float:
        """The budget a decision in sub-environment ``env`` uses (``observation`` is
        accepted for the old signature and ignored: the budget is charged by
        :meth:`observe`, so it no longer depends on where the next decision is).

        Returns
        -------
        float in [0, 1]
        """
        return float(self.memory(env))
