"""shieldkit's environments, registered with Gymnasium on import.

========================================  ==========================================
id                                        environment
========================================  ==========================================
``shieldkit/CliffWalking-v0``             12x4 Cliff Walking, off-grid moves blocked
``shieldkit/CliffWalkingControlled-v0``   6x4 controlled setup, off-grid moves blocked
``shieldkit/CartPole-v0``                 pymunk cart-pole, pole free over +-180 deg
``shieldkit/CartPoleControlled-v0``       pymunk cart-pole, pole held within +-40 deg
========================================  ==========================================

Every id truncates episodes at 100 steps (the paper's Table III). The cart-pole names
(``CartPoleEnv``, ``CartPoleModel``, ``CartPoleHorizonModel``, ...) load pymunk on first
use.
"""

import importlib
from typing import Any

from gymnasium.envs.registration import register, registry

from shieldkit.envs.cliff_walking import (
    CliffGrid,
    CliffWalkingEnv,
    CliffWalkingModel,
    GridFeatures,
)
from shieldkit.envs.transition_table import TransitionTableModel, cliff_fall, frozen_lake_holes

MAX_EPISODE_STEPS = 100

_IDS: dict[str, tuple[str, dict[str, Any]]] = {
    "shieldkit/CliffWalking-v0": ("shieldkit.envs.cliff_walking:CliffWalkingEnv",
                                  {"width": 12, "height": 4}),
    "shieldkit/CliffWalkingControlled-v0": ("shieldkit.envs.cliff_walking:CliffWalkingEnv",
                                            {"width": 6, "height": 4}),
    "shieldkit/CartPole-v0": ("shieldkit.envs.cartpole:CartPoleEnv", {"setup": "full"}),
    "shieldkit/CartPoleControlled-v0": ("shieldkit.envs.cartpole:CartPoleEnv",
                                        {"setup": "controlled"}),
}

for _id, (_entry, _kwargs) in _IDS.items():
    if _id not in registry:
        register(id=_id, entry_point=_entry, kwargs=_kwargs,
                 max_episode_steps=MAX_EPISODE_STEPS)

ENV_IDS = tuple(_IDS)

_CARTPOLE = ("BalanceController", "CartPoleEnv", "CartPoleHorizonModel", "CartPoleModel",
             "CartPoleParams", "CartPoleSim")


def __getattr__(name: str) -> Any:
    if name in _CARTPOLE:
        return getattr(importlib.import_module("shieldkit.envs.cartpole"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = ["ENV_IDS", "MAX_EPISODE_STEPS", "CliffGrid", "CliffWalkingEnv",
           "CliffWalkingModel", "GridFeatures", "TransitionTableModel", "cliff_fall",
           "frozen_lake_holes", *_CARTPOLE]
