"""Type aliases used across shieldkit, in one place (as Stable-Baselines3's
``common/type_aliases.py``).

They name what a signature expects; nothing here checks a value (the public functions
validate their inputs themselves). The modules that used to define an alias keep it
importable under its old name.

The words, as used throughout the package:

- an *observation* is what ``env.reset`` and ``env.step`` return (an int, an array, a
  dict or a tuple of those);
- an *encoded state* is the row a feature map makes of an observation, what a predictor
  reads (float64, shape (n_features,));
- an *action* is an index ``0 .. n_actions - 1`` of a ``Discrete(n)`` action space;
- an *info* is the dict a step returns beside the observation (its keys are those of
  :mod:`shieldkit.info`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeAlias

import numpy as np

#: What ``env.reset`` / ``env.step`` return as the observation: an int (``Discrete``),
#: an array (``Box``), or a dict or tuple of those.
Observation: TypeAlias = Any
#: An action of a ``Discrete(n)`` space: an int in ``[0, n)``.
Action: TypeAlias = int
#: A feature map's encoding of one observation: float64 of shape (n_features,).
EncodedState: TypeAlias = np.ndarray
#: A step's ``info`` dict (keys: :mod:`shieldkit.info`).
Info: TypeAlias = dict[str, Any]
#: Available (or permitted) actions: bool of shape (n_actions,), True = allowed.
ActionMask: TypeAlias = np.ndarray
#: What a function that draws accepts: an int seed, a ``numpy.random.Generator`` (used
#: as is), or None (fresh entropy).
Seed: TypeAlias = int | np.random.Generator | None

#: ``unsafe(observation, action, next_observation, reward) -> bool``: whether a
#: transition was unsafe (a next-state predicate ignores ``reward``; a reward one, such
#: as :func:`~shieldkit.envs.transition_table.cliff_fall`, reads it).
UnsafePredicate: TypeAlias = Callable[[Any, int, Any, float], bool]
#: ``unsafe(state, action, next_state, reward) -> bool`` over the integer states of a
#: finite model: whether one outcome is unsafe.
OutcomePredicate: TypeAlias = Callable[[int, int, int, float], bool]
#: ``preferences(observation) -> array (n_actions,)``: the learner's preference per action
#: (Q-values, action probabilities), so that the "best" fallback executes the learner's
#: best permitted action.
PreferenceSource: TypeAlias = Callable[[Any], Any]
#: A user fallback: ``(state, proposed, risk, permitted) -> action``.
FallbackCallable: TypeAlias = Callable[[Any, int, np.ndarray, np.ndarray], int]
#: A user's choice when nothing is permitted: ``(state, proposed, risk) -> action``.
NonePermittedCallable: TypeAlias = Callable[[Any, int, np.ndarray], int]
#: ``oracle(observation) -> bool array (n_actions,)``: which actions are truly unsafe.
OracleFunction: TypeAlias = Callable[[Any], np.ndarray]

#: ``on_step(observation, action, reward, next_observation, info, episode, terminated)``:
#: called by the episode loop after every executed step.
StepCallback: TypeAlias = Callable[[Any, int, float, Any, dict, int, bool], None]
#: ``policy(observation, info) -> action``: an agent that reads the last ``reset`` /
#: ``step`` info too (for example its ``"action_mask"``).
InfoPolicy: TypeAlias = Callable[[Any, dict[str, Any]], Any]

__all__ = ["Action", "ActionMask", "EncodedState", "FallbackCallable", "Info", "InfoPolicy",
           "NonePermittedCallable", "Observation", "OracleFunction", "OutcomePredicate",
           "PreferenceSource", "Seed", "StepCallback", "UnsafePredicate"]
