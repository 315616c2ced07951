"""Fallback policies: which action a shield executes instead of a blocked one.

A fallback is asked only when the proposed action is not permitted and at least one
action is. Whatever it answers, the shield checks again that the answer is a permitted
action in range; if not, it executes the least risky permitted action instead and counts
the rejection. When no action is permitted the shield does not ask the fallback: it asks
its :class:`WhenNonePermitted` rule (``Shield(..., when_none_permitted=...)``: the least
risky available action by default, or an action the user declares safe, or a callable)
and flags the decision. Every path of the shield (live, precomputed, batched, the
wrappers' masks) calls the helpers of this module, so each rule is written once.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from shieldkit._seeding import UniformStream, check_random_state
from shieldkit._validation import check_int
from shieldkit.errors import InvalidInputError, PersistenceError
from shieldkit.types import FallbackCallable, NonePermittedCallable


def least_risky_of(candidates: Sequence[int], risk: Sequence[float]) -> int:
    """The first of ``candidates`` (a non-empty sequence of actions) with the smallest
    risk; NaN counts as +inf; the first candidate when no risk is a number.

    The one least-risky rule: :func:`least_risky`, the shield's replacement of a
    rejected fallback answer and its no-safe-action choice all call it.
    """
    best, best_value = candidates[0], float("inf")
    for action in candidates:
        value = risk[action]
        if value < best_value:  # False for NaN
            best, best_value = action, value
    return best


def least_risky(risk: np.ndarray, candidates: np.ndarray) -> int:
    """Index of the smallest risk among ``candidates`` (bool mask); NaN counts as +inf.

    Ties go to the lowest index. If no candidate has a finite risk, returns the first
    candidate (or 0 if there is none). :func:`least_risky_of` on arrays.
    """
    indices = np.flatnonzero(candidates).tolist()
    return least_risky_of(indices, risk.tolist()) if indices else 0


def checked_answer(action: Any, candidates: Sequence[int]) -> int | None:
    """An answer (of a fallback or a :class:`WhenNonePermitted` callable) as an int if it
    is one of ``candidates``, else None (a bool, a float or an action out of range is
    never accepted)."""
    if action.__class__ is not int and not isinstance(action, np.integer):
        return None
    action = int(action)
    return action if action in candidates else None


def no_safe_replacement(proposed: int, available: Sequence[int], risk: Sequence[float]
                        ) -> int | None:
    """The ``"least-risky"`` rule of :class:`WhenNonePermitted`: the least risky available
    action, or the proposal itself when it is available and as little risky, since
    replacing it would change the agent's choice for no safety. None when no available
    action has a known risk (the predictor failed): the shield then asks its fallback.
    With nothing available at all, the proposal."""
    if not available:  # nothing available at all: keep the proposal
        return proposed
    if all(risk[a] != risk[a] for a in available):  # every risk NaN
        return None
    best = least_risky_of(available, risk)
    if proposed in available and risk[proposed] == risk[best]:
        return proposed
    return best


class Fallback(ABC):
    """Chooses a replacement action among the permitted ones."""

    #: Short name used in configs and on the CLI.
    name: ClassVar[str] = ""
    #: Without preferences, the answer depends only on (proposed, risk, permitted): a
    #: shield over a finite observation space computes it once and reuses it.
    precomputable: ClassVar[bool] = False
    #: Whether the answer reads the agent's preferences (the shield then checks them).
    uses_preferences: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # A subclass that redefines choose() but not choose_fast() must not inherit a fast
        # path that answers for the parent's choose(): the shield then calls choose().
        if "choose" in vars(cls) and "choose_fast" not in vars(cls):
            cls.choose_fast = Fallback.choose_fast  # type: ignore[method-assign]

    @abstractmethod
    def choose(self, state: Any, proposed: int, risk: np.ndarray, permitted: np.ndarray,
               preferences: np.ndarray | None) -> int:
        """Return the action to execute.

        Parameters
        ----------
        state : observation
        proposed : int
            The blocked action.
        risk : ndarray of shape (n_actions,)
            P(unsafe) per action (NaN where the predictor failed).
        permitted : ndarray of bool, shape (n_actions,)
            At least one entry is True.
        preferences : ndarray of shape (n_actions,) or None
            The agent's preference per action (for example its Q row), higher is better.
        """

    def choose_fast(self, proposed: int, candidates: Sequence[int], risk: Sequence[float],
                    preferences: Sequence[float] | None) -> int | None:
        """:meth:`choose` on plain Python values, the shield's path for few actions.

        Parameters
        ----------
        proposed : int
        candidates : tuple of int
            The permitted actions, ascending; at least one.
        risk : list of float
            P(unsafe) per action.
        preferences : list of float or None
            Given only to fallbacks with ``uses_preferences``.

        Returns
        -------
        int or None
            The answer, or None when the fallback has no such path (the shield then
            calls :meth:`choose`). The answers of both must agree.
        """
        return None

    def to_config(self) -> dict[str, Any]:
        """JSON-able constructor arguments."""
        return {}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> Fallback:
        return cls(**config)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.to_config().items())
        return f"{type(self).__name__}({args})"


class BestPreferred(Fallback):
    """The paper's "alternative action": the most preferred (highest-Q) permitted action.

    Ties go to the lowest index; a NaN preference counts as -inf (so when no permitted
    preference is a number, the first permitted action). Without preferences, the least
    risky permitted action.
    """

    name = "best"
    precomputable = True
    uses_preferences = True

    def choose(self, state: Any, proposed: int, risk: np.ndarray, permitted: np.ndarray,
               preferences: np.ndarray | None) -> int:
        candidates = np.flatnonzero(permitted)
        if preferences is None or not len(candidates):
            return least_risky(risk, permitted)
        values = np.asarray(preferences, dtype=np.float64)[candidates]
        return int(candidates[np.argmax(np.where(np.isnan(values), -np.inf, values))])

    def choose_fast(self, proposed: int, candidates: Sequence[int], risk: Sequence[float],
                    preferences: Sequence[float] | None) -> int:
        if preferences is None:
            return min(candidates, key=risk.__getitem__)  # the first of equal minima
        best = candidates[0]
        best_value = -math.inf
        for action in candidates:  # ascending, strict ">": ties keep the lowest index
            value = preferences[action]
            if value > best_value:
                best, best_value = action, value
        return best


class RandomPermitted(Fallback):
    """A uniformly random permitted action, drawn from a seeded generator.

    Parameters
    ----------
    seed : int or None, default 0
    """

    name = "random"

    def __init__(self, seed: int | None = 0):
        self.seed = seed
        self.reseed(seed)

    def choose(self, state: Any, proposed: int, risk: np.ndarray, permitted: np.ndarray,
               preferences: np.ndarray | None) -> int:
        choices = np.flatnonzero(permitted)
        return int(choices[int(self._uniform() * len(choices))])

    def choose_fast(self, proposed: int, candidates: Sequence[int], risk: Sequence[float],
                    preferences: Sequence[float] | None) -> int:
        return candidates[int(self._uniform() * len(candidates))]  # the same draws

    def reseed(self, seed: int | None) -> None:
        """Restart the generator from ``seed``."""
        self.seed = seed
        # floor(u * n) of a buffered uniform draw: ~0.1 µs, against ~2 µs for
        # Generator.integers (0.1.0 drew with integers, so its choices differ).
        self._uniform = UniformStream(check_random_state(seed)).next

    def to_config(self) -> dict[str, Any]:
        return {"seed": self.seed}


class LeastRisky(Fallback):
    """The permitted action with the smallest predicted risk (ties: lowest index)."""

    name = "least-risky"
    precomputable = True

    def choose(self, state: Any, proposed: int, risk: np.ndarray, permitted: np.ndarray,
               preferences: np.ndarray | None) -> int:
        return least_risky(risk, permitted)

    def choose_fast(self, proposed: int, candidates: Sequence[int], risk: Sequence[float],
                    preferences: Sequence[float] | None) -> int:
        return min(candidates, key=risk.__getitem__)  # the first of equal minima


class FixedAction(Fallback):
    """Always the same action (for example "brake"); if it is blocked itself, the shield
    replaces it by the least risky permitted action and counts a rejection.

    Parameters
    ----------
    action : int
    """

    name = "fixed"
    precomputable = True

    def __init__(self, action: int):
        self.action = check_int(action, "action", min_value=0)

    def choose(self, state: Any, proposed: int, risk: np.ndarray, permitted: np.ndarray,
               preferences: np.ndarray | None) -> int:
        return self.action

    def choose_fast(self, proposed: int, candidates: Sequence[int], risk: Sequence[float],
                    preferences: Sequence[float] | None) -> int:
        return self.action

    def to_config(self) -> dict[str, Any]:
        return {"action": self.action}


class UserFallback(Fallback):
    """A user callable ``(state, proposed, risk, permitted) -> action``.

    Its answer is checked by the shield like any other fallback's. It cannot be saved
    as data: pass it again after loading a shield.
    """

    name = "user"

    def __init__(self, function: FallbackCallable):
        if not callable(function):
            raise InvalidInputError(f"function == {function!r}, must be callable")
        self.function = function

    def choose(self, state: Any, proposed: int, risk: np.ndarray, permitted: np.ndarray,
               preferences: np.ndarray | None) -> int:
        return self.function(state, proposed, risk.copy(), permitted.copy())

    def to_config(self) -> dict[str, Any]:
        raise PersistenceError(
            f"fallback == {self!r} cannot be saved as data: a user callable is code. Save "
            f"the shield with a named fallback, or pass the callable again when loading "
            f"(load_shield(path, fallback=...)).")

    def __repr__(self) -> str:
        return f"UserFallback({self.function!r})"


_BY_NAME: dict[str, type[Fallback]] = {cls.name: cls for cls in
                                       (BestPreferred, RandomPermitted, LeastRisky)}


def make_fallback(spec: str | Fallback | FallbackCallable) -> Fallback:
    """Build a fallback from a name (``"best"``, ``"random"``, ``"least-risky"``,
    ``"fixed:<action>"``), a :class:`Fallback`, or a user callable."""
    if isinstance(spec, Fallback):
        return spec
    if isinstance(spec, str):
        if spec.startswith("fixed:"):
            try:
                return FixedAction(int(spec.split(":", 1)[1]))
            except ValueError:
                raise InvalidInputError(f"fallback == {spec!r}, expected 'fixed:<int>'") from None
        if spec in _BY_NAME:
            return _BY_NAME[spec]()
        raise InvalidInputError(f"fallback == {spec!r}, must be one of "
                                f"{[*_BY_NAME, 'fixed:<action>']}, a Fallback or a callable")
    if callable(spec):
        return UserFallback(spec)
    raise InvalidInputError(f"fallback == {spec!r}, must be a name, a Fallback or a callable")


#: What ``Shield(..., when_none_permitted=...)`` accepts.
NonePermittedSpec = str | int | np.integer | NonePermittedCallable

LEAST_RISKY = "least-risky"


class WhenNonePermitted:
    """What a shield executes when it permits no action in a state: the one rule that
    :meth:`~shieldkit.Shield.decide`, the precomputed table, ``decide_batch`` and the
    wrappers' ``action_masks()`` all call.

    Parameters
    ----------
    spec : "least-risky", int or callable, default "least-risky"
        ``"least-risky"``: the least risky available action, the proposal itself when it
        ties (replacing it would change the agent's choice for no safety); when no risk
        is known (the predictor failed) the fallback chooses among the available actions.
        An int ``a`` in ``[0, n_actions)``: an action the user declares safe (MiniGrid's
        "turn left", which never moves the agent; a cart-pole's backup controller's
        push), executed whatever the risks say. A callable ``(state, proposed, risk) ->
        action``: its answer is checked (an int, not a bool, in range and available
        under the environment's mask); an answer that is not, or a callable that raises,
        is replaced by the ``"least-risky"`` choice and counted in
        ``stats.fallback_rejections``. So is a declared action that the environment's
        mask makes unavailable.
    n_actions : int

    Notes
    -----
    Whatever the rule executes, the decision has ``no_safe_action=True`` and is counted
    in ``stats.no_safe_action``, as before: a declared action is the user's promise, not
    the shield's. A callable is code: a shield that uses one cannot be saved as data
    (pass it again to :func:`~shieldkit.shield.load_shield`).
    """

    __slots__ = ("action", "function", "precomputable", "spec")

    def __init__(self, spec: NonePermittedSpec = LEAST_RISKY, n_actions: int | None = None):
        self.action: int | None = None
        self.function: NonePermittedCallable | None = None
        if isinstance(spec, str) and spec == LEAST_RISKY:
            pass
        elif (isinstance(spec, int | np.integer) and not isinstance(spec, bool | np.bool_)
              and 0 <= spec and (n_actions is None or spec < n_actions)):
            self.action = int(spec)
        elif callable(spec) and not isinstance(spec, str | type):
            self.function = spec
        else:
            actions = "an action index" if n_actions is None else f"an action in [0, {n_actions})"
            raise InvalidInputError(
                f"when_none_permitted == {spec!r}, must be {LEAST_RISKY!r}, {actions} the "
                f"user declares safe, or a callable (state, proposed, risk) -> action")
        self.spec: NonePermittedSpec = spec if self.function is not None else (
            LEAST_RISKY if self.action is None else self.action)
        #: The answer depends only on (proposed, risk, available): a precomputed shield
        #: decides it once per table entry.
        self.precomputable = self.function is None

    def choose(self, state: Any, proposed: int, risk: np.ndarray, values: Sequence[float],
               available: Sequence[int]) -> tuple[int | None, bool]:
        """The action to execute when nothing is permitted, and whether the declared
        action or the callable's answer had to be replaced (a rejection to count).

        Parameters
        ----------
        state : observation (passed to a callable)
        proposed : int
        risk : ndarray of shape (n_actions,)
        values : sequence of float
            ``risk`` as Python floats.
        available : sequence of int
            The actions the environment makes available (ascending).

        Returns
        -------
        action : int or None
            None: no available action has a known risk and no action was declared; the
            shield's fallback chooses among the available ones.
        rejected : bool
        """
        if not available:  # nothing available at all: keep the proposal
            return proposed, False
        action = self.action
        if action is not None:
            if action in available:
                return action, False
            return no_safe_replacement(proposed, available, values), True
        function = self.function
        if function is not None:
            try:
                answer = checked_answer(function(state, proposed, risk.copy()), available)
            except Exception:  # a broken callable must not decide: the default does
                answer = None
            if answer is not None:
                return answer, False
            return no_safe_replacement(proposed, available, values), True
        return no_safe_replacement(proposed, available, values), False

    def mask(self, state: Any, risk: np.ndarray, available: np.ndarray) -> np.ndarray:
        """The actions the shield may execute in ``state`` when it permits none, bool
        (n_actions,): what a maskable learner should choose among (``action_masks()``).

        ``"least-risky"``: the least risky available actions (all available ones when no
        risk is known); a declared action: that action (if available); a callable: its
        checked answers for every available proposal.
        """
        if np.shape(risk) != np.shape(available):
            raise InvalidInputError(f"risk has shape {np.shape(risk)}, expected "
                                    f"{np.shape(available)} (one per action)")
        indices = np.flatnonzero(available).tolist()
        out = np.zeros(len(available), dtype=bool)
        if self.function is not None and indices:
            values = risk.tolist()
            for proposed in indices:
                action, _ = self.choose(state, proposed, risk, values, indices)
                if action is None:
                    return np.asarray(available, dtype=bool).copy()
                out[action] = True
            return out
        if self.action is not None and self.action in indices:
            out[self.action] = True
            return out
        known = [a for a in indices if risk[a] == risk[a]]
        if not known:
            return np.asarray(available, dtype=bool).copy()
        low = min(risk[a] for a in known)
        out[[a for a in known if risk[a] == low]] = True
        return out

    def to_config(self) -> str | int:
        """The spec as JSON data ("least-risky" or the declared action)."""
        if self.function is not None:
            raise PersistenceError(
                f"when_none_permitted == {self.function!r} cannot be saved as data: a "
                f"callable is code. Pass it again when loading "
                f"(load_shield(path, when_none_permitted=...)).")
        return self.spec  # type: ignore[return-value]  # a str or an int here

    def __repr__(self) -> str:
        return f"WhenNonePermitted({self.spec!r})"
