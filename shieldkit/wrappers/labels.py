"""Label unsafe steps of an environment that does not report them itself.

Safety-Gymnasium's convention is ``info["cost"]`` (1.0 for an unsafe step); shieldkit's
environments also report ``info["unsafe"]``. :class:`LabelUnsafe` adds both to any
Gymnasium environment from a predicate on the transition, without shielding it, so that
training loops, collection and comparisons count unsafe steps (for example Gymnasium's
``FrozenLake-v1`` with :func:`~shieldkit.envs.transition_table.frozen_lake_holes`).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

from shieldkit.errors import InvalidInputError
from shieldkit.info import COST, GOAL, UNSAFE
from shieldkit.wrappers._common import UnsafePredicate, check_callable
from shieldkit.wrappers.single import step_cost


class LabelUnsafe(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds ``info["unsafe"]`` and ``info["cost"]`` to every step (and ``False``/``0.0``
    to the reset's info) unless the environment reports a cost itself, and
    ``info["goal"]``: the step ended the episode (terminated) without being unsafe.

    Parameters
    ----------
    env : gymnasium.Env
    unsafe : callable ``(state, action, next_state, reward) -> bool``
    """

    def __init__(self, env: gym.Env, unsafe: UnsafePredicate):
        if not isinstance(env, gym.Env):
            raise InvalidInputError(f"Expected env to be a `gymnasium.Env` but got {type(env)}")
        if unsafe is None:
            raise InvalidInputError("unsafe is None, expected a callable "
                                    "(state, action, next_state, reward) -> bool")
        gym.utils.RecordConstructorArgs.__init__(self, unsafe=unsafe)
        gym.Wrapper.__init__(self, env)
        self.unsafe = check_callable(unsafe, "unsafe",
                                     "(state, action, next_state, reward) -> bool")
        self._obs: Any = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        info.setdefault(UNSAFE, False)
        info.setdefault(COST, 0.0)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        step_cost(info, self.unsafe, self._obs, action, next_obs, reward)
        info.setdefault(UNSAFE, info[COST] > 0)
        info.setdefault(GOAL, bool(terminated) and not info[UNSAFE])
        self._obs = next_obs
        return next_obs, reward, terminated, truncated, info
