"""The contract of shields that carry state through an episode.

A risk budget remembers what an episode has spent; a temporal specification remembers
its automaton's state. Both are a :class:`StatefulShield`: one *memory* per
sub-environment, set by :meth:`~StatefulShield.start_episode` from the first observation
and advanced by :meth:`~StatefulShield.observe` after every executed step. A decision in
an observation reads the memory of its sub-environment through two hooks: the state the
predictor scores (:meth:`~StatefulShield.scoring_state`; an automaton's product state)
and the actions the memory still allows (:meth:`~StatefulShield.restrict`; those that fit
the remaining budget). A restriction can only remove permissions, so a stateful shield
is never less safe than its predictor and threshold say.

Every caller drives every shield the same way (the wrappers, the episode loop,
``compare``, the batch path): ``start_episode`` at each reset, ``decide`` (or
``decide_batch`` with one row per sub-environment), ``observe`` after the step. A
stateless :class:`~shieldkit.shield.Shield` ignores the calls; a stateful one refuses a
decision before its episode started, and a second decision in a sub-environment before
the first one's step was observed (its memory would be stale): it fails closed rather
than decide on a state that is not the episode's.
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.shield.core import Shield, _legacy_arguments
from shieldkit.shield.decision import BatchDecision, Decision
from shieldkit.shield.rows import Row, readonly

#: Restricted table rows kept (one per table row and distinct restriction seen).
MAX_RESTRICTED_ROWS = 100_000


class StatefulShield(Shield, ABC):
    """A :class:`~shieldkit.shield.Shield` with one memory per sub-environment.

    Subclasses implement :meth:`initial_memory` and :meth:`next_memory`, and override
    :meth:`scoring_state` and :meth:`restrict` where the memory changes a decision; the
    constructor's parameters are :class:`~shieldkit.shield.Shield`'s.
    """

    stateful = True
    #: The attributes that hold episode state: a copy gets its own (a copy's episodes
    #: are independent from the original's from the copy on; subclasses add theirs).
    episode_attributes: tuple[str, ...] = ("_memories", "_awaiting")

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._memories: dict[int, Any] = {}
        self._awaiting: set[int] = set()  # decided, the step not observed yet
        # Restricted rows of the table's rows, built once per (row, allowed actions): the
        # table's rows live as long as the shield, so their ids are stable keys.
        self._restricted: dict[tuple[int, bytes], Row] = {}

    def __copy__(self) -> StatefulShield:
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        for name in self.episode_attributes:
            setattr(clone, name, copy.copy(getattr(self, name)))
        return clone

    # ------------------------------------------------------------------ the hooks
    @abstractmethod
    def initial_memory(self, observation: Any) -> Any:
        """The memory at the start of an episode whose first observation is given."""

    @abstractmethod
    def next_memory(self, memory: Any, observation: Any, action: int,
                    next_observation: Any, info: Any) -> Any:
        """The memory after executing ``action`` in ``observation`` led to
        ``next_observation`` (``info``: the step's info dict, or None)."""

    def scoring_state(self, memory: Any, observation: Any) -> Any:
        """What the predictor scores in ``observation`` under ``memory`` (default: the
        observation itself)."""
        return observation

    def restrict(self, memory: Any, observation: Any, row: Row) -> np.ndarray | None:
        """The actions ``memory`` still allows in ``observation``, bool (n_actions,), or
        None for all; ``row`` is the scored row. Only removes permissions."""
        return None

    # ------------------------------------------------------------------ the contract
    def start_episode(self, observation: Any, *, env: int = 0) -> None:
        """Start sub-environment ``env``'s episode at ``observation``."""
        self._memories[env] = self.initial_memory(observation)
        self._awaiting.discard(env)

    def observe(self, observation: Any, action: int, next_observation: Any, *,
                info: Any = None, env: int = 0) -> None:
        """Advance sub-environment ``env``'s memory by the executed step."""
        self._memories[env] = self.next_memory(self.memory(env), observation, int(action),
                                               next_observation, info)
        self._awaiting.discard(env)

    def memory(self, env: int = 0) -> Any:
        """Sub-environment ``env``'s memory; raises if its episode has not started."""
        try:
            return self._memories[env]
        except KeyError:
            raise InvalidInputError(
                f"env == {env!r} has no episode: call start_episode(first observation, "
                f"env={env!r}) at every reset before deciding") from None

    # ------------------------------------------------------------------ decisions
    def _row(self, observation: Any, action_mask: Any, scores: Any, env: int) -> Row:
        memory = self.memory(env)
        row = super()._row(self.scoring_state(memory, observation), action_mask, scores, env)
        allowed = self.restrict(memory, observation, row)
        if allowed is None:
            return row
        cached = row.fixed is not None  # a table row
        if cached:
            key = (id(row), allowed.tobytes())
            restricted = self._restricted.get(key)
            if restricted is not None:
                return restricted
        mask = readonly(row.permitted & allowed)
        restricted = Row(row.risk, mask, self._scorer.candidates_of(mask), row.available,
                         row.risk_values, cached=cached)
        if cached and len(self._restricted) < MAX_RESTRICTED_ROWS:
            self._restricted[key] = restricted
        return restricted

    def decide(self, observation: Any, action: int, *legacy: Any, preferences: Any = None,
               action_mask: Any = None, scores: Any = None, env: int = 0) -> Decision:
        """As :meth:`Shield.decide <shieldkit.shield.Shield.decide>`, in sub-environment
        ``env``'s memory; the next decision there waits for :meth:`observe`."""
        if legacy:
            preferences, action_mask = _legacy_arguments(legacy, preferences, action_mask)
        self._check_not_awaiting(env)
        decision = super().decide(observation, action, preferences=preferences,
                                  action_mask=action_mask, scores=scores, env=env)
        self._awaiting.add(env)
        return decision

    def decide_batch(self, observations: Any, actions: Any, *, preferences: Any = None,
                     action_masks: Any = None, decided: Any = None,
                     scores: tuple[np.ndarray, np.ndarray] | None = None,
                     envs: Any = None) -> BatchDecision:
        """As :meth:`Shield.decide_batch <shieldkit.shield.Shield.decide_batch>`, each
        row in its sub-environment's memory (``envs``; None: row ``i`` in ``i``)."""
        n = len(np.asarray(actions))
        rows = np.arange(n) if envs is None else np.asarray(envs)
        if rows.shape != (n,):
            raise InvalidInputError(f"envs has shape {rows.shape}, expected ({n},)")
        active = rows if decided is None else rows[np.asarray(decided, dtype=bool)]
        for env in active.tolist():
            self._check_not_awaiting(env)
        batch = super().decide_batch(observations, actions, preferences=preferences,
                                     action_masks=action_masks, decided=decided,
                                     scores=scores, envs=rows)
        self._awaiting.update(active.tolist())
        return batch

    def score_observations(self, observations: Any, *, envs: Any = None
                           ) -> tuple[np.ndarray, np.ndarray]:
        """Risk and permitted mask (n, n_actions) of a batch of observations, row ``i``
        in the memory of sub-environment ``envs[i]`` (None: every row in
        sub-environment 0's). Changes no memory."""
        n = len(observations)
        rows = np.zeros(n, dtype=np.int64) if envs is None else np.asarray(envs)
        if rows.shape != (n,):
            raise InvalidInputError(f"envs has shape {rows.shape}, expected ({n},)")
        k = self._n_actions
        risk = np.empty((n, k))
        mask = np.empty((n, k), dtype=bool)
        for i, env in enumerate(rows.tolist()):
            row = self._row(observations[i], None, None, env)
            risk[i], mask[i] = row.risk, row.permitted
        return risk, mask

    def _check_not_awaiting(self, env: int) -> None:
        if env in self._awaiting:
            raise InvalidInputError(
                f"env == {env!r} has a decision whose step was not observed: call "
                f"observe(observation, executed action, next observation, env={env!r}) "
                f"after every executed step, before the next decision")
