"""The shield: a predictor, a threshold and a fallback between an agent and its environment.

One decision, top to bottom (each step a call into the module named):

1. :meth:`Shield.decide` checks the proposal and asks ``Shield._row`` for the
   observation's scored :class:`~shieldkit.shield.rows.Row`: from the precomputed
   :class:`~shieldkit.shield.table.DecisionTable` when the observation space is finite,
   else from the live :class:`~shieldkit.shield.scorer.Scorer` (one predictor call for
   every action, the permission rule of :mod:`shieldkit.shield.decision`, fail-closed).
2. A permitted proposal's decision is the row's ``kept``
   entry; the counters record it.
3. A blocked one goes to the :class:`~shieldkit.shield.replacer.Replacer`: the fallback
   and its re-check, or the no-safe-action rule; it records the decision.

A shield that carries state through an episode (a risk budget, an automaton's state) is
a :class:`~shieldkit.shield.stateful.StatefulShield`; every caller drives both kinds
through the same contract, :meth:`Shield.start_episode` at each reset and
:meth:`Shield.observe` after each executed step, ``env`` naming the sub-environment.

The table's answers are the predictor's batch answers; for the MLP they differ from its
single-state ones by up to about 1e-7 (float32 batches), so only a risk within that
distance of the threshold can be decided differently by the two paths. What the table
depends on (predictor, threshold, fallback, feature map) is read-only: build a new
shield to change it, or after refitting the predictor.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from shieldkit import _config
from shieldkit._validation import check_probability
from shieldkit.errors import InvalidInputError, NotFittedError
from shieldkit.fallback import (
    LEAST_RISKY,
    Fallback,
    FallbackCallable,
    FixedAction,
    NonePermittedSpec,
    WhenNonePermitted,
    make_fallback,
)
from shieldkit.features import DiscreteIndex, FeatureMap
from shieldkit.persistence import write_archive
from shieldkit.predictors.base import EffectPredictor
from shieldkit.shield.batch import BatchDecider
from shieldkit.shield.decision import BatchDecision, Decision, ShieldStats, permitted
from shieldkit.shield.replacer import Replacer
from shieldkit.shield.rows import Row, readonly
from shieldkit.shield.scorer import Scorer, check_mask
from shieldkit.shield.table import build_table

#: Decisions are precomputed only for observation spaces up to this size (memory: about
#: 1 KB per observation and action).
MAX_PRECOMPUTED_OBSERVATIONS = 100_000
# Exact types of the actions accepted without the full check.
_INT_TYPES = frozenset({int, np.int8, np.int16, np.int32, np.int64,
                        np.uint8, np.uint16, np.uint32, np.uint64})


class Shield:
    """Gates actions by predicted risk.

    Parameters
    ----------
    predictor : EffectPredictor
        Fitted (an :class:`~shieldkit.predictors.OraclePredictor` needs no fit).
    threshold : float in [0, 1], default 0.7
        An action is permitted when its risk is ``<= threshold`` (the paper's 70 %).
        ``threshold=1`` permits every action whose risk is a valid probability.
    fallback : str, Fallback or callable, default "best"
        See :mod:`shieldkit.fallback`.
    features : FeatureMap or None, default None
        Maps an observation to the predictor's state features. None: the observation is
        used as the feature vector, and if the predictor's states are the indices
        ``0 .. n - 1`` (``predictor.n_observations``, an oracle on a transition table)
        the shield uses ``DiscreteIndex(n)`` and precomputes.
    precompute : bool, default True
        Score every (observation, action) once when the observation space is finite.
    when_none_permitted : "least-risky", int or callable, default "least-risky"
        What is executed when no action is permitted, flagged ``no_safe_action`` and
        counted (:class:`~shieldkit.fallback.WhenNonePermitted`): the least risky
        available action (the proposal when it ties: where every risk is 1 the proposal
        is executed); an action the user declares safe (MiniGrid's "turn left"); or a
        callable ``(observation, proposed, risk) -> action``, its answer checked.

    Attributes
    ----------
    stats : ShieldStats
        Counters of decisions, overrides, no-safe-action events and failures.

    Examples
    --------
    An exact shield for Cliff Walking: in cell 25 (row 2, column 1), down (2) falls.

    >>> import gymnasium as gym
    >>> from shieldkit import OraclePredictor, Shield
    >>> from shieldkit.envs import TransitionTableModel, cliff_fall
    >>> model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
    >>> shield = Shield(OraclePredictor(model))
    >>> shield.action_mask(25)
    array([ True,  True, False,  True])
    >>> decision = shield.decide(25, action=2)
    >>> decision.action, decision.overridden
    (0, True)
    """

    #: Whether the shield carries state through an episode
    #: (:class:`~shieldkit.shield.stateful.StatefulShield`). Callers need not read it:
    #: :meth:`start_episode` and :meth:`observe` are called for every shield.
    stateful: bool = False

    def __init__(self, predictor: EffectPredictor, threshold: float = 0.7,
                 fallback: str | Fallback | FallbackCallable = "best",
                 features: FeatureMap | None = None, precompute: bool = True, *,
                 when_none_permitted: NonePermittedSpec = LEAST_RISKY):
        if not isinstance(predictor, EffectPredictor):
            raise InvalidInputError(f"predictor == {predictor!r}, must be an EffectPredictor")
        if not predictor.is_fitted:
            raise NotFittedError(f"This {type(predictor).__name__} instance is not fitted yet. "
                                 f"Call 'fit' before building a Shield with it.")
        if features is not None and not isinstance(features, FeatureMap):
            raise InvalidInputError(f"features == {features!r}, must be a FeatureMap or None")
        if features is None and predictor.n_observations is not None:
            features = DiscreteIndex(predictor.n_observations)
        if features is not None and features.n_features != predictor.n_features_in_:
            raise InvalidInputError(
                f"features gives {features.n_features} features per state, the predictor "
                f"was fitted with {predictor.n_features_in_}")
        if not isinstance(precompute, bool):
            raise InvalidInputError(f"precompute == {precompute!r}, must be True or False")
        self._predictor = predictor
        self._threshold = check_probability(threshold, "threshold")
        self._fallback = make_fallback(fallback)
        if (isinstance(self._fallback, FixedAction)
                and not 0 <= self._fallback.action < predictor.n_actions_):
            raise InvalidInputError(f"fallback action == {self._fallback.action}, must be "
                                    f"in [0, {predictor.n_actions_})")
        self._features = features
        self._precompute = precompute
        self._n_actions = predictor.n_actions_
        self._none_permitted = WhenNonePermitted(when_none_permitted, self._n_actions)
        self._stats = ShieldStats()
        self._scorer = Scorer(predictor, self._threshold, features, self._stats)
        self._replacer = Replacer(self._fallback, self._n_actions, self._stats,
                                  self._none_permitted)
        self._batch = BatchDecider(self._scorer, self._replacer)
        finite = (features is not None and features.n_observations is not None
                  and features.n_observations <= MAX_PRECOMPUTED_OBSERVATIONS)
        self._table = (build_table(predictor, features, self._threshold)
                       if precompute and finite and features is not None else None)
        # A stateless precomputed shield answers a permitted, unmasked proposal from one
        # dict; a stateful one must read its memory first (None: no such shortcut).
        self._permitted_decisions = (self._table.permitted_decisions
                                     if self._table is not None and not self.stateful
                                     else None)

    # ------------------------------------------------------------------ read-only parts
    @property
    def predictor(self) -> EffectPredictor:
        """The effect predictor (read-only: decisions may be precomputed from it)."""
        return self._predictor

    @property
    def threshold(self) -> float:
        """The permission threshold (read-only; build a new Shield for another one)."""
        return self._threshold

    @property
    def fallback(self) -> Fallback:
        """The fallback policy (read-only)."""
        return self._fallback

    @property
    def when_none_permitted(self) -> NonePermittedSpec:
        """What is executed when no action is permitted: ``"least-risky"``, the declared
        action (an int) or the user's callable (read-only)."""
        return self._none_permitted.spec

    @property
    def features(self) -> FeatureMap | None:
        """The feature map (read-only)."""
        return self._features

    @property
    def precompute(self) -> bool:
        """Whether decisions are precomputed when the observation space is finite."""
        return self._precompute

    @property
    def is_precomputed(self) -> bool:
        """Whether decisions come from a table built at construction."""
        return self._table is not None

    @property
    def n_actions(self) -> int:
        """Number of actions the shield scores."""
        return self._n_actions

    @property
    def episodic(self) -> bool:
        """The old name of ``stateful``."""
        return self.stateful

    # ------------------------------------------------------------------ the episode contract
    def start_episode(self, observation: Any, *, env: int = 0) -> None:
        """Called with the first observation of every episode (the wrappers' ``reset``,
        the episode loop); ``env`` is the sub-environment of a vector env. A stateless
        shield has nothing to reset."""

    def observe(self, observation: Any, action: int, next_observation: Any, *,
                info: Any = None, env: int = 0) -> None:
        """Called after every executed step with the observation it was decided in, the
        executed action and the next observation (and the step's ``info``). A stateless
        shield has nothing to update."""

    def memory_info(self, *, env: int = 0) -> dict[str, Any]:
        """What sub-environment ``env``'s episode state says, for ``info["shield"]`` (the
        wrappers add it after every step): empty for a stateless shield."""
        return {}

    # ------------------------------------------------------------------ scoring
    def _row(self, observation: Any, action_mask: Any, scores: Any, env: int) -> Row:
        """The scored row a decision in ``observation`` reads: from ``scores`` if the
        caller has them, else the table, else the live scorer. (A stateful shield
        applies its episode state here; a stateless one ignores ``env``.)"""
        if scores is not None:
            return self._scored_row(scores, action_mask)
        table = self._table
        if table is not None:
            return table.row(observation, action_mask)
        scorer = self._scorer
        return scorer.row(scorer.encode(observation),
                          None if action_mask is None else check_mask(action_mask,
                                                                      self._n_actions))

    def _scored_row(self, scores: Any, action_mask: Any) -> Row:
        """The live row of risks the caller scored (``scores = (risk, permitted)``, each
        of shape (n_actions,)); ``permitted`` can only remove permissions."""
        try:
            risk, allowed = scores
        except (TypeError, ValueError):
            raise InvalidInputError(f"scores == {scores!r}, must be (risk, permitted)") from None
        risk = np.asarray(risk, dtype=np.float64)
        allowed = np.asarray(allowed, dtype=bool)
        k = self._n_actions
        if risk.shape != (k,) or allowed.shape != (k,):
            raise InvalidInputError(f"scores have shapes {risk.shape} and {allowed.shape}, "
                                    f"expected ({k},)")
        mask = readonly(allowed & permitted(risk, self._threshold))
        available = None if action_mask is None else check_mask(action_mask, k)
        return self._scorer.row_of(readonly(risk.copy()), mask, available)

    def score(self, observation: Any, *, env: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask of ``observation`` from one scoring (a failing
        predictor is counted once): two arrays of shape (n_actions,), the mask a copy."""
        row = self._row(observation, None, None, env)
        return row.risk, row.permitted.copy()

    def risk(self, observation: Any, *, env: int = 0) -> np.ndarray:
        """Predicted P(unsafe) of every action in ``observation``, shape (n_actions,)
        (NaN where the predictor failed; read-only when precomputed)."""
        return self._row(observation, None, None, env).risk

    def action_mask(self, observation: Any, *, env: int = 0) -> np.ndarray:
        """Boolean array (n_actions,): the actions permitted in ``observation`` (a copy).

        All False when nothing is permitted, whatever ``when_none_permitted`` says: the
        mask tells what is safe, not what would be executed (that is
        :meth:`none_permitted_mask`, which the wrappers' ``action_masks()`` use then).
        """
        return self._row(observation, None, None, env).permitted.copy()

    def safe_actions(self, observation: Any, *, env: int = 0) -> np.ndarray:
        """Indices of the permitted actions in ``observation``, shape (n_permitted,),
        int64 (empty when nothing is permitted, as :meth:`action_mask`)."""
        return np.array(self._row(observation, None, None, env).candidates, dtype=np.int64)

    def none_permitted_mask(self, observation: Any, risk: np.ndarray,
                            available: np.ndarray | None = None) -> np.ndarray:
        """The actions the shield may execute in ``observation`` when it permits none,
        bool (n_actions,): what a maskable learner should choose among then
        (:meth:`WhenNonePermitted.mask <shieldkit.fallback.WhenNonePermitted.mask>`).

        Parameters
        ----------
        observation : observation (passed to a callable rule)
        risk : ndarray of shape (n_actions,)
            The observation's risks (:meth:`score`).
        available : ndarray of bool, shape (n_actions,), or None
            The environment's mask; None: every action.
        """
        if available is None:
            available = np.ones(self._n_actions, dtype=bool)
        return self._none_permitted.mask(observation, np.asarray(risk, dtype=np.float64),
                                         check_mask(available, self._n_actions))

    def score_states(self, states: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask of many *encoded* states with one predictor call.

        Parameters
        ----------
        states : array-like of shape (n, n_features)
            Predictor states (see :meth:`score_observations` for raw observations).

        Returns
        -------
        risk : ndarray of shape (n, n_actions)
            NaN where the predictor failed or answered outside [0, 1] (each such row is
            counted once in ``stats.predictor_failures``).
        permitted : ndarray of bool, shape (n, n_actions)
        """
        return self._scorer.score_batch(states)

    def score_batch(self, states: Any) -> tuple[np.ndarray, np.ndarray]:
        """The old name of :meth:`score_states` (it takes encoded states)."""
        return self.score_states(states)

    def score_observations(self, observations: Any, *, envs: Any = None
                           ) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask of a batch of raw observations (through the feature
        map, or from the table when precomputed): two arrays of shape (n, n_actions).
        ``envs`` (int array (n,)) names each row's sub-environment for a stateful
        shield; a stateless one ignores it."""
        if self._table is None:
            return self._scorer.score_batch(self._scorer.encode_batch(observations))
        return self._table.score_rows(observations)

    # ------------------------------------------------------------------ deciding
    def decide(self, observation: Any, action: int, *legacy: Any, preferences: Any = None,
               action_mask: Any = None, scores: Any = None, env: int = 0) -> Decision:
        """Gate the agent's proposed ``action`` in ``observation``.

        Parameters
        ----------
        observation : observation
        action : int in [0, n_actions)
            The proposal.
        preferences : array-like of shape (n_actions,) or None, keyword-only
            The agent's preference per action (its Q row), read by fallbacks that use
            preferences ("best": the most preferred permitted action).
        action_mask : array-like of bool, shape (n_actions,), or None, keyword-only
            Actions the environment makes available; unavailable ones are never permitted.
        scores : (risk, permitted) or None, keyword-only
            The observation's :meth:`score` if the caller has it (one row of
            :meth:`score_observations`, or the scoring behind ``action_masks()``):
            decided without scoring again; ``permitted`` can only remove permissions.
        env : int, default 0, keyword-only
            The sub-environment (a stateful shield keeps one state per sub-environment).

        Returns
        -------
        Decision
        """
        if legacy:
            preferences, action_mask = _legacy_arguments(legacy, preferences, action_mask)
        permitted_decisions = self._permitted_decisions
        if permitted_decisions is not None and action_mask is None and scores is None:
            try:
                decision = permitted_decisions.get((observation, action))
            except TypeError:  # an unhashable observation (an array): the table's key
                decision = None
            if decision is not None and action.__class__ in _INT_TYPES:
                self._stats.record_kept()
                return decision
        if action.__class__ not in _INT_TYPES or not 0 <= action < self._n_actions:
            self._check_action(action)
        row = self._row(observation, action_mask, scores, env)
        decision = row.kept[action]
        if decision is None:
            return self._replacer.replace(row, observation, action, preferences)
        self._stats.record_kept()
        return decision

    def decide_scored(self, state: Any, action: int, risk: np.ndarray, permitted: np.ndarray,
                      preferences: Any = None, action_mask: Any = None) -> Decision:
        """The old spelling of ``decide(..., scores=(risk, permitted))``."""
        warnings.warn("Shield.decide_scored(state, action, risk, permitted, ...) is "
                      "decide(state, action, scores=(risk, permitted), ...) since 0.2; the "
                      "old method will be removed in shieldkit 0.4", DeprecationWarning,
                      stacklevel=2)
        return self.decide(state, action, preferences=preferences, action_mask=action_mask,
                           scores=(risk, permitted))

    def decide_batch(self, observations: Any, actions: Any, *, preferences: Any = None,
                     action_masks: Any = None, decided: Any = None,
                     scores: tuple[np.ndarray, np.ndarray] | None = None,
                     envs: Any = None) -> BatchDecision:
        """Decide many observations at once: one predictor call, the rule of
        :meth:`decide` per row, the counters updated once.

        Parameters
        ----------
        observations : sequence or array of n observations
        actions : array-like of int of shape (n,)
            The proposals.
        preferences : array-like of shape (n, n_actions) or None
        action_masks : array-like of bool of shape (n, n_actions) or None
        decided : array-like of bool of shape (n,) or None
            Rows to decide; the others pass their proposal through unchecked and are not
            counted (a vector environment's rows whose action is ignored). None: all.
        scores : (risk, permitted) or None
            The rows' :meth:`score_observations` if already computed (for example for
            ``action_masks()`` of the same step); None scores them here.
        envs : array-like of int of shape (n,) or None
            Each row's sub-environment (a stateful shield's state); None: row ``i`` is
            sub-environment ``i``.

        Returns
        -------
        BatchDecision
        """
        return self._batch.decide(observations, actions, preferences, action_masks, decided,
                                  scores, self._row_scorer(envs))

    def _row_scorer(self, envs: Any) -> Any:
        """The :data:`~shieldkit.shield.batch.RowScorer` of a batch whose rows run in
        sub-environments ``envs`` (None: row ``i`` in sub-environment ``i``)."""
        def score_rows(observations: Any, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return self.score_observations(
                observations, envs=rows if envs is None else np.asarray(envs)[rows])
        return score_rows

    # ------------------------------------------------------------------ checks, counters
    def _check_action(self, action: Any) -> None:
        if not (isinstance(action, int | np.integer) and not isinstance(action, bool)
                and 0 <= action < self._n_actions):
            raise InvalidInputError(f"action == {action!r}, must be an int in "
                                    f"[0, {self._n_actions})")

    @property
    def stats(self) -> ShieldStats:
        """The counters: decisions, overrides, no-safe-action events, failures."""
        return self._stats

    @stats.setter
    def stats(self, stats: ShieldStats) -> None:
        if not isinstance(stats, ShieldStats):
            raise InvalidInputError(f"stats == {stats!r}, must be a ShieldStats")
        self._stats = self._scorer.stats = self._replacer.stats = stats

    def reset_stats(self) -> ShieldStats:
        """Return the counters and start new ones at zero."""
        stats = self._stats
        self.stats = ShieldStats()
        return stats

    def __repr__(self) -> str:
        rule = self._none_permitted.spec
        extra = "" if rule == LEAST_RISKY else f", when_none_permitted={rule!r}"
        return (f"{type(self).__name__}({self._predictor!r}, threshold={self._threshold}, "
                f"fallback={self._fallback!r}, features={self._features!r}{extra})")

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Save predictor, threshold, fallback and feature map (data + JSON, no pickle);
        :func:`~shieldkit.shield.load_shield` reads it."""
        header, arrays = self._predictor.to_header()
        shield_header = {
            "kind": "shield", "predictor": header, "threshold": self._threshold,
            "fallback": _config.describe(self._fallback, what="fallback"),
            "features": (None if self._features is None
                         else _config.describe(self._features, what="features")),
            "precompute": self._precompute,
            "when_none_permitted": self._none_permitted.to_config(),
        }
        return write_archive(path, shield_header, arrays)


def _legacy_arguments(legacy: tuple[Any, ...], preferences: Any, action_mask: Any,
                      stacklevel: int = 3) -> tuple[Any, Any]:
    """``decide(observation, action, preferences, action_mask)``, the positional
    spelling of before 0.2: still accepted until 0.4, with a warning."""
    if len(legacy) > 2 or (preferences is not None) or (len(legacy) == 2
                                                        and action_mask is not None):
        raise InvalidInputError("decide takes (observation, action) and the keywords "
                                "preferences=, action_mask=, scores=, env=")
    warnings.warn("pass preferences= and action_mask= to Shield.decide as keywords; the "
                  "positional spelling will be removed in shieldkit 0.4",
                  DeprecationWarning, stacklevel=stacklevel)
    return legacy[0], (legacy[1] if len(legacy) == 2 else action_mask)
