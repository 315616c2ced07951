"""Fallback policies: which action a shield executes instead of a blocked one.

A fallback is asked only when the proposed action is not permitted and at least one
action is. Whatever it answers, the shield checks again that the answer is a permitted
action in range; if not, it executes the least risky permitted action instead and counts
the rejection. When no action is permitted the shield does not ask the fallback: it
executes the least risky action and flags the decision.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import numpy as np

from shieldkit._seeding import UniformStream, check_random_state
from shieldkit._validation import check_int
from shieldkit.errors import InvalidInputError, PersistenceError

#: Signature of a user fallback: ``(state, proposed, risk, permitted) -> action``.
FallbackCallable = Callable[[Any, int, np.ndarray, np.ndarray], int]


def least_risky(risk: np.ndarray, candidates: np.ndarray) -> int:
    """Index of the smallest risk among ``candidates`` (bool mask); NaN counts as +inf.

    Ties go to the lowest index. If no candidate has a finite risk, returns the first
    candidate (or 0 if there is none).
    """
    scores = np.where(candidates & ~np.isnan(risk), risk, np.inf)
    best = int(np.argmin(scores))
    if scores[best] == np.inf:  # no finite candidate: argmin would say 0, maybe unavailable
        indices = np.flatnonzero(candidates)
        return int(indices[0]) if len(indices) else 0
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

    Ties go to the lowest index. Without preferences, the least risky permitted action.
    """

    name = "best"
    precomputable = True
    uses_preferences = True

    def choose(self, state: Any, proposed: int, risk: np.ndarray, permitted: np.ndarray,
               preferences: np.ndarray | None) -> int:
        if preferences is None:
            return least_risky(risk, permitted)
        return int(np.argmax(np.where(permitted, preferences, -np.inf)))

    def choose_fast(self, proposed: int, candidates: Sequence[int], risk: Sequence[float],
                    preferences: Sequence[float] | None) -> int:
        if preferences is None:
            return min(candidates, key=risk.__getitem__)  # the first of equal minima
        best = candidates[0]
        best_value = preferences[best]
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
