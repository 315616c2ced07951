"""The shield: a predictor, a threshold and a fallback between an agent and its environment.

An action is *permitted* when its predicted risk is at most the threshold (a risk that
is NaN or outside [0, 1], or a predictor that raises, never permits). Post-posed use,
``decide``, replaces a blocked proposal through the fallback; preemptive use,
``action_mask``/``safe_actions``, tells the agent beforehand what it may choose.

One predictor call scores every action of a state. Over a finite observation space
(a feature map with ``n_observations``) the shield scores every (observation, action)
once when it is built and answers each decision from those tables, at the cost of a
dictionary lookup. The answers are the predictor's batch answers; for the MLP they differ
from its single-state ones by up to about 1e-7 (float32 batches), so only a risk within
that distance of the threshold can be decided differently by the two paths.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from shieldkit import _config
from shieldkit._validation import check_int, check_probability, check_states
from shieldkit.errors import InvalidInputError, NotFittedError
from shieldkit.fallback import (
    Fallback,
    FallbackCallable,
    FixedAction,
    least_risky,
    make_fallback,
)
from shieldkit.features import FeatureMap
from shieldkit.persistence import read_archive, write_archive
from shieldkit.predictors.base import EffectPredictor

# Precompute decisions only for observation spaces up to this size (memory: about
# 1 KB per observation and action).
_MAX_COMPILED_OBSERVATIONS = 100_000
# Up to this many actions the live path checks risks as Python floats (measured: a few
# numpy calls on a 4-vector cost ~3 µs, the same in Python ~1 µs).
_FEW_ACTIONS = 16
# Exact types of the actions the precomputed path accepts without a full check.
_INT_TYPES = frozenset({int, np.int8, np.int16, np.int32, np.int64,
                        np.uint8, np.uint16, np.uint32, np.uint64})


class Decision(NamedTuple):
    """What the shield decided for one step.

    Attributes
    ----------
    action : int
        The action to execute.
    proposed : int
        The agent's proposal.
    risk : ndarray of shape (n_actions,)
        Predicted P(unsafe) of every action (NaN where the predictor failed); read-only.
    permitted : ndarray of bool, shape (n_actions,)
        Which actions the shield permits; read-only.
    overridden : bool
        Whether ``action != proposed`` because the proposal was not permitted.
    no_safe_action : bool
        No action was permitted: ``action`` is the least risky one (the proposal itself
        when it ties for least risky), not a safe one.
    """

    action: int
    proposed: int
    risk: np.ndarray
    permitted: np.ndarray
    overridden: bool
    no_safe_action: bool


@dataclass
class ShieldStats:
    """Counters since construction or the last :meth:`Shield.reset_stats`."""

    decisions: int = 0
    overrides: int = 0
    no_safe_action: int = 0
    predictor_failures: int = 0
    fallback_rejections: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def _readonly(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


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
        used as the feature vector.
    precompute : bool, default True
        Score every (observation, action) once when the feature map has a finite
        observation space.
    """

    def __init__(self, predictor: EffectPredictor, threshold: float = 0.7,
                 fallback: str | Fallback | FallbackCallable = "best",
                 features: FeatureMap | None = None, precompute: bool = True):
        if not isinstance(predictor, EffectPredictor):
            raise InvalidInputError(f"predictor == {predictor!r}, must be an EffectPredictor")
        if not predictor.is_fitted:
            raise NotFittedError(f"This {type(predictor).__name__} instance is not fitted yet. "
                                 f"Call 'fit' before building a Shield with it.")
        if features is not None and not isinstance(features, FeatureMap):
            raise InvalidInputError(f"features == {features!r}, must be a FeatureMap or None")
        if features is not None and features.n_features != predictor.n_features_in_:
            raise InvalidInputError(
                f"features gives {features.n_features} features per state, the predictor "
                f"was fitted with {predictor.n_features_in_}")
        if not isinstance(precompute, bool):
            raise InvalidInputError(f"precompute == {precompute!r}, must be True or False")
        self.predictor = predictor
        self._threshold = check_probability(threshold, "threshold")
        self.fallback = make_fallback(fallback)
        if (isinstance(self.fallback, FixedAction)
                and not 0 <= self.fallback.action < predictor.n_actions_):
            raise InvalidInputError(f"fallback action == {self.fallback.action}, must be in "
                                    f"[0, {predictor.n_actions_})")
        self.features = features
        self.precompute = precompute
        self.n_actions = predictor.n_actions_
        self._n_features = predictor.n_features_in_
        self._all_permitted = _readonly(np.ones(self.n_actions, dtype=bool))
        self.stats = ShieldStats()
        self._table: dict[Any, tuple[np.ndarray, np.ndarray, dict[int, Decision | None]]] | None
        self._table = self._build_table() if self.precompute else None

    @property
    def threshold(self) -> float:
        """The permission threshold (read-only: decisions may be precomputed with it;
        build a new Shield for another threshold, or after refitting the predictor)."""
        return self._threshold

    # ------------------------------------------------------------------ scoring
    def _encode(self, observation: Any) -> np.ndarray:
        if self.features is None:
            state = np.asarray(observation, dtype=np.float64)
            if state.shape != (self._n_features,):
                state = state.reshape(-1)
                if state.shape != (self._n_features,):
                    raise InvalidInputError(
                        f"state has shape {np.shape(observation)}, expected "
                        f"({self._n_features},)")
            return state
        return self.features(observation)

    def _score(self, observation: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk (n_actions,) and permitted mask (n_actions,) of one observation, fail-closed."""
        if self._table is not None:
            try:
                entry = self._table[observation]
            except (KeyError, TypeError):
                entry = self._table_entry(observation)
            return entry[0], entry[1]
        state = self._encode(observation)
        try:
            risk = np.asarray(self.predictor.risk_unchecked(state), dtype=np.float64)
            if risk.shape != (self.n_actions,):
                raise ValueError(f"risk has shape {risk.shape}, expected ({self.n_actions},)")
        except Exception:  # fail closed on any predictor failure
            self.stats.predictor_failures += 1
            risk = np.full(self.n_actions, np.nan)
            return risk, np.zeros(self.n_actions, dtype=bool)
        threshold = self._threshold
        if self.n_actions <= _FEW_ACTIONS:  # Python floats: cheaper than 4 numpy calls
            values = risk.tolist()
            if all(0.0 <= v <= threshold for v in values):  # False for NaN
                return risk, self._all_permitted
            permitted = np.array([0.0 <= v <= threshold for v in values])
            valid = all(0.0 <= v <= 1.0 for v in values)
        else:
            permitted = (risk >= 0.0) & (risk <= threshold)  # False for NaN
            valid = permitted.all() or ((risk >= 0.0) & (risk <= 1.0)).all()
        if not valid:
            self.stats.predictor_failures += 1
            risk = np.where((risk >= 0.0) & (risk <= 1.0), risk, np.nan)
        return risk, permitted

    def _table_entry(self, observation: Any):
        """The precomputed entry of an observation that is not a plain dict key (for
        example a 0-d or one-element array, which the live path accepts too), or raise."""
        try:
            array = np.asarray(observation)
            if array.size == 1 and array.dtype.kind in "biuf":
                return self._table[array.item()]  # type: ignore[index]
        except (KeyError, TypeError, ValueError):
            pass
        raise InvalidInputError(self._observation_error(observation))

    def _check_mask(self, action_mask: Any) -> np.ndarray:
        mask = np.asarray(action_mask, dtype=bool)
        if mask.shape != (self.n_actions,):
            raise InvalidInputError(f"action_mask has shape {mask.shape}, expected "
                                    f"({self.n_actions},)")
        return mask

    def _observation_error(self, observation: Any) -> str:
        return (f"state == {observation!r}, must be an observation in "
                f"[0, {self.features.n_observations})")  # type: ignore[union-attr]

    def _build_table(self):
        features = self.features
        if features is None or features.n_observations is None:
            return None
        if features.n_observations > _MAX_COMPILED_OBSERVATIONS:
            return None
        observations = features.all_observations()
        states = features.transform(observations)
        n, k = len(observations), self.n_actions
        try:
            risk = self.predictor.predict_proba_unchecked(
                np.repeat(states, k, axis=0), np.tile(np.arange(k), n))
            risk = np.asarray(risk, dtype=np.float64).reshape(n, k)
        except Exception:  # a failing predictor is scored live, fail-closed
            return None
        if not ((risk >= 0.0) & (risk <= 1.0)).all():
            return None  # scored live, where failures are counted per decision
        table = {}
        for obs, row in zip(observations.tolist(), risk, strict=True):
            row = _readonly(row.copy())
            permitted = _readonly(row <= self._threshold)
            passes = {a: (Decision(a, a, row, permitted, False, False) if permitted[a] else None)
                      for a in range(k)}
            table[obs] = (row, permitted, passes)
        return table

    # ------------------------------------------------------------------ public API
    def risk(self, state: Any) -> np.ndarray:
        """Predicted P(unsafe) of every action in ``state``, shape (n_actions,), read-only
        (NaN where the predictor failed)."""
        return self._score(state)[0]

    def action_mask(self, state: Any) -> np.ndarray:
        """Boolean array (n_actions,): the actions permitted in ``state`` (a copy)."""
        return self._score(state)[1].copy()

    def safe_actions(self, state: Any) -> np.ndarray:
        """Indices of the permitted actions in ``state``, shape (n_permitted,), int64."""
        return np.flatnonzero(self._score(state)[1])

    def score_batch(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask of many states with one predictor call, fail-closed.

        Parameters
        ----------
        states : ndarray of shape (n, n_features)
            State features (already encoded; see ``features.transform``).

        Returns
        -------
        risk : ndarray of shape (n, n_actions)
            NaN where the predictor failed or answered outside [0, 1] (each such row is
            counted once in ``stats.predictor_failures``).
        permitted : ndarray of bool, shape (n, n_actions)
        """
        states = check_states(states, n_features=self._n_features)
        n, k = len(states), self.n_actions
        try:
            risk = self.predictor.predict_proba_unchecked(
                np.repeat(states, k, axis=0), np.tile(np.arange(k), n))
            risk = np.asarray(risk, dtype=np.float64).reshape(n, k)
        except Exception:  # fail closed on any predictor failure
            self.stats.predictor_failures += n
            return np.full((n, k), np.nan), np.zeros((n, k), dtype=bool)
        valid = (risk >= 0.0) & (risk <= 1.0)  # False for NaN
        if not valid.all():
            self.stats.predictor_failures += int((~valid).any(axis=1).sum())
            risk = np.where(valid, risk, np.nan)
        return risk, valid & (risk <= self._threshold)

    def decide_scored(self, state: Any, action: int, risk: np.ndarray, permitted: np.ndarray,
                      preferences: Any = None, action_mask: Any = None) -> Decision:
        """:meth:`decide` for a state whose risk row was already scored (for example one
        row of :meth:`score_batch`): the same permission rule, fallback, re-check and
        counters.

        Parameters
        ----------
        state : observation (passed to the fallback)
        action : int in [0, n_actions)
        risk : ndarray of shape (n_actions,)
        permitted : ndarray of bool, shape (n_actions,)
        preferences, action_mask : as in :meth:`decide`
        """
        self._check_action(action)
        risk = np.asarray(risk, dtype=np.float64)
        permitted = np.asarray(permitted, dtype=bool)
        if risk.shape != (self.n_actions,) or permitted.shape != (self.n_actions,):
            raise InvalidInputError(f"risk and permitted have shapes {risk.shape} and "
                                    f"{permitted.shape}, expected ({self.n_actions},)")
        # The caller's mask can only remove permissions, never add any (fail closed).
        permitted = permitted & (risk >= 0.0) & (risk <= self._threshold)
        if action_mask is not None:
            action_mask = self._check_mask(action_mask)
            permitted = permitted & action_mask
        if permitted[action]:
            self.stats.decisions += 1
            return Decision(int(action), int(action), risk, permitted, False, False)
        return self._replace(state, int(action), risk, permitted, preferences, action_mask)

    def decide(self, state: Any, action: int, preferences: Any = None,
               action_mask: Any = None) -> Decision:
        """Gate the agent's proposed ``action`` in ``state``.

        Parameters
        ----------
        state : observation
        action : int in [0, n_actions)
            The proposal.
        preferences : array-like of shape (n_actions,) or None
            The agent's preference per action (its Q row), used by the "best" fallback.
        action_mask : array-like of bool, shape (n_actions,), or None
            Actions the environment makes available; unavailable ones are never permitted.

        Returns
        -------
        Decision
        """
        table = self._table
        if table is not None and action_mask is None:
            try:
                risk, permitted, passes = table[state]
                decision = passes[action]
            except (KeyError, TypeError):
                self._check_action(action)
                risk, permitted, passes = self._table_entry(state)
                decision = passes[action]
            if action.__class__ not in _INT_TYPES:  # True and 1.0 are dict keys too
                self._check_action(action)
            if decision is not None:
                self.stats.decisions += 1
                return decision
        else:
            if action.__class__ not in _INT_TYPES or not 0 <= action < self.n_actions:
                self._check_action(action)  # the full check; raises if invalid
            risk, permitted = self._score(state)
            if action_mask is not None:
                action_mask = self._check_mask(action_mask)
                permitted = permitted & action_mask
            if permitted[action]:
                self.stats.decisions += 1
                action = int(action)
                return Decision(action, action, risk, permitted, False, False)
        return self._replace(state, int(action), risk, permitted, preferences, action_mask)

    def _check_action(self, action: Any) -> None:
        if not (isinstance(action, (int, np.integer)) and not isinstance(action, bool)
                and 0 <= action < self.n_actions):
            raise InvalidInputError(f"action == {action!r}, must be an int in "
                                    f"[0, {self.n_actions})")

    def _replace(self, state, proposed, risk, permitted, preferences, action_mask) -> Decision:
        if preferences is not None:
            preferences = np.asarray(preferences, dtype=np.float64)
            if preferences.shape != (self.n_actions,):
                raise InvalidInputError(f"preferences has shape {preferences.shape}, "
                                        f"expected ({self.n_actions},)")
        stats = self.stats
        stats.decisions += 1
        if not permitted.any():
            stats.no_safe_action += 1
            available = (np.ones(self.n_actions, dtype=bool) if action_mask is None
                         else action_mask)
            action = least_risky(risk, available)
            # Keep the proposal when it is as little risky as the best (ties, or nothing
            # known at all): replacing it would change the agent's choice for no safety.
            if available[proposed] and (risk[proposed] == risk[action]
                                        or np.isnan(risk[available]).all()):
                action = proposed
            if action != proposed:
                stats.overrides += 1
            return Decision(action, proposed, risk, permitted, action != proposed, True)
        try:
            action = self.fallback.choose(state, proposed, risk, permitted, preferences)
            valid = (isinstance(action, (int, np.integer)) and not isinstance(action, bool)
                     and 0 <= action < self.n_actions and bool(permitted[action]))
        except Exception:  # a broken fallback must not unblock the action
            valid = False
        if not valid:
            stats.fallback_rejections += 1
            action = least_risky(risk, permitted)
        stats.overrides += 1
        return Decision(int(action), proposed, risk, permitted, True, False)

    def reset_stats(self) -> ShieldStats:
        """Return the counters and start new ones at zero."""
        stats, self.stats = self.stats, ShieldStats()
        return stats

    def __repr__(self) -> str:
        return (f"Shield({self.predictor!r}, threshold={self.threshold}, "
                f"fallback={self.fallback!r}, features={self.features!r})")

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Save predictor, threshold, fallback and feature map (data + JSON, no pickle)."""
        header, arrays = self.predictor.to_header()
        shield_header = {
            "kind": "shield", "predictor": header, "threshold": self.threshold,
            "fallback": _config.describe(self.fallback, what="fallback"),
            "features": (None if self.features is None
                         else _config.describe(self.features, what="features")),
            "precompute": self.precompute,
        }
        return write_archive(path, shield_header, arrays)


def load_shield(path: str | os.PathLike, fallback: str | Fallback | FallbackCallable | None = None
                ) -> Shield:
    """Load a shield saved with :meth:`Shield.save`.

    Parameters
    ----------
    path : path-like
    fallback : optional
        Replaces the saved fallback (needed for a user callable, which is not saved).
    """
    header, arrays = read_archive(path, kind="shield")
    predictor = EffectPredictor.from_header(header["predictor"], arrays)
    features = (None if header["features"] is None
                else _config.rebuild(header["features"], base=FeatureMap, what="features"))
    if fallback is None:
        fallback = _config.rebuild(header["fallback"], base=Fallback, what="fallback")
    return Shield(predictor, threshold=header["threshold"], fallback=fallback,
                  features=features, precompute=header.get("precompute", True))


def check_n_actions(shield: Shield, n_actions: int) -> None:
    """Raise if ``shield`` scores a different number of actions than ``n_actions``."""
    n_actions = check_int(n_actions, "n_actions", min_value=1)
    if shield.n_actions != n_actions:
        raise InvalidInputError(f"the shield scores {shield.n_actions} actions, the "
                                f"environment has {n_actions}")
