"""The shield: a predictor, a threshold and a fallback between an agent and its environment.

An action is *permitted* when its predicted risk is at most the threshold
(:mod:`shieldkit.decision`: a risk that is NaN or outside [0, 1], or a predictor that
raises, never permits). Post-posed use, :meth:`Shield.decide`, replaces a blocked
proposal through the fallback; preemptive use, :meth:`Shield.action_mask` and
:meth:`Shield.safe_actions`, tells the agent beforehand what it may choose;
:meth:`Shield.decide_batch` decides many states with one predictor call.

One predictor call scores every action of a state. Over a finite observation space (a
feature map with ``n_observations``, or a predictor whose states are indices, such as an
oracle on a transition table) the shield scores every (observation, action) once when it
is built and answers each decision from that table (``shieldkit._decision_table``).
The table's answers are the predictor's batch answers; for the MLP they differ from its
single-state ones by up to about 1e-7 (float32 batches), so only a risk within that
distance of the threshold can be decided differently by the two paths.

What the table depends on (predictor, threshold, fallback, feature map) is read-only:
build a new shield to change it, or after refitting the predictor.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from shieldkit import _config
from shieldkit._batch import decide_row, decide_rows
from shieldkit._decision_table import _Blocked, build_table, make_decision
from shieldkit._replacement import Replacer
from shieldkit._scoring import Scorer, check_mask
from shieldkit._validation import check_int, check_probability
from shieldkit.decision import BatchDecision, Decision, ShieldStats
from shieldkit.errors import InvalidInputError, NotFittedError, PersistenceError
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
from shieldkit.persistence import read_archive, write_archive
from shieldkit.predictors.base import EffectPredictor

# Precompute decisions only for observation spaces up to this size (memory: about
# 1 KB per observation and action).
MAX_PRECOMPUTED_OBSERVATIONS = 100_000
# Exact types of the actions the precomputed path accepts without a full check.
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
        callable ``(state, proposed, risk) -> action``, its answer checked.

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
        finite = (features is not None and features.n_observations is not None
                  and features.n_observations <= MAX_PRECOMPUTED_OBSERVATIONS)
        self._table = (build_table(predictor, features, self._threshold, self._fallback,
                                   self._none_permitted)
                       if precompute and finite and features is not None else None)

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
    def n_actions(self) -> int:
        """Number of actions the shield scores."""
        return self._n_actions

    #: Whether the shield keeps per-episode state (a risk budget): environments and loops
    #: must then call :meth:`start_episode` at every reset, one episode at a time.
    episodic: bool = False

    def start_episode(self, observation: Any, *, env: int = 0) -> None:
        """Called with the first observation of every episode (``ShieldWrapper.reset``,
        the episode loop); ``env`` is the sub-environment of a vector env. Stateless
        shields ignore it."""

    def observe(self, observation: Any, action: int, next_observation: Any, *,
                info: Any = None, env: int = 0) -> None:
        """Called after every executed step with the observation it was decided in, the
        executed action and the next observation (and the step's ``info``). Stateless
        shields ignore it."""

    @property
    def is_precomputed(self) -> bool:
        """Whether decisions come from a table built at construction."""
        return self._table is not None

    # ------------------------------------------------------------------ scoring
    def _table_key(self, observation: Any) -> Any:
        """The table key of an observation (:meth:`DecisionTable.key`)."""
        return self._table.key(observation)  # type: ignore[union-attr]

    def _score(self, observation: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk (n_actions,) and permitted mask (n_actions,) of one observation."""
        if self._table is not None:
            row = self._table.row(self._table_key(observation))
            return row.risk, row.permitted
        risk, mask, _ = self._scorer.score(self._scorer.encode(observation))
        return risk, mask

    def score(self, state: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask of ``state`` from one scoring (a failing predictor is
        counted once): two arrays of shape (n_actions,), the mask a copy."""
        risk, mask = self._score(state)
        return risk, mask.copy()

    def risk(self, state: Any) -> np.ndarray:
        """Predicted P(unsafe) of every action in ``state``, shape (n_actions,) (NaN where
        the predictor failed; read-only when precomputed)."""
        return self._score(state)[0]

    def action_mask(self, state: Any) -> np.ndarray:
        """Boolean array (n_actions,): the actions permitted in ``state`` (a copy).

        All False when nothing is permitted, whatever ``when_none_permitted`` says: the
        mask tells what is safe, not what would be executed (that is
        :meth:`none_permitted_mask`, which the wrappers' ``action_masks()`` use then).
        """
        return self._score(state)[1].copy()

    def safe_actions(self, state: Any) -> np.ndarray:
        """Indices of the permitted actions in ``state``, shape (n_permitted,), int64
        (empty when nothing is permitted, as :meth:`action_mask`)."""
        return np.flatnonzero(self._score(state)[1])

    def none_permitted_mask(self, state: Any, risk: np.ndarray,
                            available: np.ndarray | None = None) -> np.ndarray:
        """The actions the shield may execute in ``state`` when it permits none, bool
        (n_actions,) (:meth:`WhenNonePermitted.mask <shieldkit.fallback.WhenNonePermitted.mask>`):
        what a maskable learner should choose among then.

        Parameters
        ----------
        state : observation (passed to a callable rule)
        risk : ndarray of shape (n_actions,)
            The state's risks (:meth:`score`).
        available : ndarray of bool, shape (n_actions,), or None
            The environment's mask; None: every action.
        """
        if available is None:
            available = np.ones(self._n_actions, dtype=bool)
        return self._none_permitted.mask(state, np.asarray(risk, dtype=np.float64),
                                         self._check_mask(available))

    def score_batch(self, states: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask of many encoded states with one predictor call.

        Parameters
        ----------
        states : array-like of shape (n, n_features)
            State features (already encoded; see :meth:`score_observations`).

        Returns
        -------
        risk : ndarray of shape (n, n_actions)
            NaN where the predictor failed or answered outside [0, 1] (each such row is
            counted once in ``stats.predictor_failures``).
        permitted : ndarray of bool, shape (n, n_actions)
        """
        return self._scorer.score_batch(states)

    def score_observations(self, observations: Any) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`score_batch` of a batch of raw observations (through the feature map;
        from the table when precomputed). Returns two arrays of shape (n, n_actions)."""
        if self._table is None:
            return self._scorer.score_batch(self._scorer.encode_batch(observations))
        return self._table.score_rows(observations)

    # ------------------------------------------------------------------ deciding
    def decide(self, state: Any, action: int, preferences: Any = None,
               action_mask: Any = None) -> Decision:
        """Gate the agent's proposed ``action`` in ``state``.

        Parameters
        ----------
        state : observation
        action : int in [0, n_actions)
            The proposal.
        preferences : array-like of shape (n_actions,) or None
            The agent's preference per action (its Q row), read by fallbacks that use
            preferences ("best": the most preferred permitted action).
        action_mask : array-like of bool, shape (n_actions,), or None
            Actions the environment makes available; unavailable ones are never permitted.

        Returns
        -------
        Decision
        """
        table = self._table
        if table is not None:
            if action.__class__ not in _INT_TYPES:  # True and 1.0 are dict keys too
                self._check_action(action)
            try:
                if action_mask is None:
                    entry = table.entries[state]
                elif (action_mask.__class__ is np.ndarray and action_mask.ndim == 1
                        and action_mask.itemsize == 1):
                    entry = (table.masked.get((state, action_mask.tobytes()))
                             or table.masked_entry(state, action_mask))
                else:
                    entry = table.masked_entry(state, action_mask)
                item = entry[action]
            except (KeyError, TypeError):
                self._check_action(action)
                key = self._table_key(state)
                entry = (table.entries[key] if action_mask is None
                         else table.masked_entry(key, action_mask))
                item = entry[action]
            if item.__class__ is Decision:
                self._stats.decisions += 1
                return item
            blocked = item if item.__class__ is _Blocked else table.blocked(entry, action)
            # Inlined DecisionTable.fast_replacement (a call here costs a third of a
            # blocked decision): the precomputed answer, or the fallback's fast one.
            stats = self._stats
            fixed = blocked.fixed
            answer = None
            if preferences is None or not table.uses_preferences or blocked.no_safe:
                if fixed is not None and not blocked.rejected:
                    stats.decisions += 1
                    if fixed.overridden:
                        stats.overrides += 1
                    if blocked.no_safe:
                        stats.no_safe_action += 1
                    return fixed
                if blocked.no_safe:  # a callable rule, or a declared action unavailable
                    return self._replacer.replace_precomputed(blocked, state, preferences)
                answer = table.choose_fast(action, blocked.candidates, blocked.risk_values,
                                           None)
            elif (preferences.__class__ is np.ndarray
                  and preferences.shape == table.preference_shape):
                answer = table.choose_fast(action, blocked.candidates, blocked.risk_values,
                                           preferences.tolist())
            if answer.__class__ is int:
                decision = blocked.outcomes.get(answer)
                if decision is not None:
                    stats.decisions += 1
                    stats.overrides += 1
                    return decision
            return self._replacer.replace_precomputed(blocked, state, preferences)
        if action.__class__ not in _INT_TYPES or not 0 <= action < self._n_actions:
            self._check_action(action)  # the full check; raises if invalid
        scorer = self._scorer
        risk, mask, values = scorer.score(scorer.encode(state))
        available = None if action_mask is None else self._check_mask(action_mask)
        if available is not None:
            mask = mask & available
        if mask[action]:
            self._stats.decisions += 1
            action = int(action)
            return make_decision(action, action, risk, mask, False, False)
        return self._replacer.replace(state, int(action), risk, mask, preferences, available,
                                      values)

    def decide_scored(self, state: Any, action: int, risk: np.ndarray, permitted: np.ndarray,
                      preferences: Any = None, action_mask: Any = None) -> Decision:
        """:meth:`decide` for a state whose risk row was already scored (for example one
        row of :meth:`score_batch`): the same rule, fallback, re-check and counters.

        Parameters
        ----------
        state : observation (passed to the fallback)
        action : int in [0, n_actions)
        risk : ndarray of shape (n_actions,)
        permitted : ndarray of bool, shape (n_actions,)
            Can only remove permissions: an action is permitted only if the rule permits
            its risk too (fail closed).
        preferences, action_mask : as in :meth:`decide`
        """
        self._check_action(action)
        return decide_row(self, self._replacer, state, action, risk, permitted, preferences,
                          action_mask)

    def decide_batch(self, observations: Any, actions: Any, *, preferences: Any = None,
                     action_masks: Any = None, decided: Any = None,
                     scores: tuple[np.ndarray, np.ndarray] | None = None) -> BatchDecision:
        """Decide many states at once: one predictor call, the rule of :meth:`decide` per
        row, the counters updated once.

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

        Returns
        -------
        BatchDecision
        """
        return decide_rows(self, self._replacer, observations, actions, preferences,
                           action_masks, decided, scores)

    # ------------------------------------------------------------------ replacing
    def _check_action(self, action: Any) -> None:
        if not (isinstance(action, int | np.integer) and not isinstance(action, bool)
                and 0 <= action < self._n_actions):
            raise InvalidInputError(f"action == {action!r}, must be an int in "
                                    f"[0, {self._n_actions})")

    def _check_mask(self, action_mask: Any) -> np.ndarray:
        return check_mask(action_mask, self._n_actions)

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
        return (f"Shield({self._predictor!r}, threshold={self._threshold}, "
                f"fallback={self._fallback!r}, features={self._features!r}{extra})")

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Save predictor, threshold, fallback and feature map (data + JSON, no pickle)."""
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



def load_shield(path: str | os.PathLike, fallback: str | Fallback | FallbackCallable | None = None,
                *, when_none_permitted: NonePermittedSpec | None = None) -> Shield:
    """Load a shield saved with :meth:`Shield.save`.

    Parameters
    ----------
    path : path-like
    fallback : optional
        Replaces the saved fallback (needed for a user callable, which is not saved).
    when_none_permitted : optional
        Replaces the saved rule (needed for a callable, which is not saved). Files saved
        before the rule existed load with ``"least-risky"``, what they did.
    """
    header, arrays = read_archive(path, kind="shield")
    predictor = EffectPredictor.from_header(header["predictor"], arrays)
    # type-abstract: rebuild checks a class with issubclass(obj, base), never builds base.
    features = (None if header["features"] is None
                else _config.rebuild(header["features"], base=FeatureMap,  # type: ignore[type-abstract]
                                     what="features"))
    if fallback is None:
        fallback = _config.rebuild(header["fallback"], base=Fallback,  # type: ignore[type-abstract]
                                   what="fallback")
    if when_none_permitted is None:
        saved = header.get("when_none_permitted", LEAST_RISKY)
        try:
            if isinstance(saved, bool) or not isinstance(saved, str | int):
                raise InvalidInputError(f"when_none_permitted == {saved!r}")
            when_none_permitted = WhenNonePermitted(saved, predictor.n_actions_).spec
        except InvalidInputError as exc:
            raise PersistenceError(f"{str(path)!r} has a corrupted header: {exc}") from None
    return Shield(predictor, threshold=header["threshold"], fallback=fallback,
                  features=features, precompute=header.get("precompute", True),
                  when_none_permitted=when_none_permitted)


def check_n_actions(shield: Shield, n_actions: int) -> None:
    """Raise if ``shield`` scores a different number of actions than ``n_actions``."""
    n_actions = check_int(n_actions, "n_actions", min_value=1)
    if shield.n_actions != n_actions:
        raise InvalidInputError(f"the shield scores {shield.n_actions} actions, the "
                                f"environment has {n_actions}")
