"""The models and the measurement of the comparison with the Storm model checker,
shared by ``tests/formal/test_storm.py`` (which asserts on it) and
``tests/formal/report.py`` (which reports the same figures).

Importing this needs no stormpy; measuring does (``shieldkit[storm]``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from shieldkit.envs.cliff_walking import CliffGrid
from shieldkit.envs.transition_table import cliff_fall, frozen_lake_holes
from shieldkit.formal import FiniteMDP, SafetyAnalysis, analyse
from shieldkit.formal.storm import storm_reach_probability, storm_state_risk, to_stormpy

#: The horizons every model is compared at (None: unbounded).
HORIZONS = (1, 2, 10, 50, None)
#: An analysis as ``analyse``: (mdp, horizon) -> SafetyAnalysis (a planted defect too).
Analysis = Callable[[FiniteMDP, "int | None"], SafetyAnalysis]


def disagreement(mdp: FiniteMDP, horizon: int | None, analysis: Analysis = analyse,
                 model: Any = None) -> tuple[float, float]:
    """Largest |shieldkit - Storm| of the state risk and of the action risk."""
    model = to_stormpy(mdp) if model is None else model
    ours = analysis(mdp, horizon)
    state = storm_state_risk(mdp, horizon, model=model)
    action = storm_reach_probability(mdp, horizon, model=model)
    assert ours.state_risk.shape == state.shape == (mdp.n_states,)
    assert ours.action_risk.shape == action.shape == (mdp.n_states, mdp.n_actions)
    return (float(np.abs(ours.state_risk - state).max()),
            float(np.abs(ours.action_risk - action).max()))


CUSTOM_MAP = ["SFFFH", "FHFFF", "FFFHF", "HFFFF", "FFHFG"]


def taxi(**kwargs: Any) -> gym.Env:
    """Taxi: ``Taxi-v4`` where registered (gymnasium 1.4 refuses ``Taxi-v3`` as
    deprecated), else ``Taxi-v3``: the same table."""
    try:
        return gym.make("Taxi-v4", **kwargs)
    except gym.error.Error:
        return gym.make("Taxi-v3", **kwargs)


def _illegal_taxi_move(state: int, action: int, next_state: int, reward: float) -> bool:
    """Taxi's unsafe outcome: an illegal pickup or drop-off (reward -10)."""
    return reward == -10


def _frozen_lake(**kwargs: Any) -> FiniteMDP:
    env = gym.make("FrozenLake-v1", **kwargs)
    return FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))


MODELS: dict[str, Callable[[], FiniteMDP]] = {
    "cliff-walking": lambda: FiniteMDP.from_gymnasium(
        gym.make("CliffWalking-v1", is_slippery=False), cliff_fall),
    "cliff-walking-slippery": lambda: FiniteMDP.from_gymnasium(
        gym.make("CliffWalking-v1", is_slippery=True), cliff_fall),
    "frozen-lake-4x4": lambda: _frozen_lake(map_name="4x4", is_slippery=False),
    "frozen-lake-4x4-slippery": lambda: _frozen_lake(map_name="4x4", is_slippery=True),
    "frozen-lake-8x8": lambda: _frozen_lake(map_name="8x8", is_slippery=False),
    "frozen-lake-8x8-slippery": lambda: _frozen_lake(map_name="8x8", is_slippery=True),
    "frozen-lake-custom": lambda: _frozen_lake(desc=CUSTOM_MAP, is_slippery=False),
    "frozen-lake-custom-slippery": lambda: _frozen_lake(desc=CUSTOM_MAP, is_slippery=True),
    "taxi": lambda: FiniteMDP.from_gymnasium(taxi(), _illegal_taxi_move),
    "taxi-rainy": lambda: FiniteMDP.from_gymnasium(taxi(is_rainy=True), _illegal_taxi_move),
    "cliff-grid-12x4": lambda: FiniteMDP.from_cliff_grid(CliffGrid(12, 4)),
    "cliff-grid-6x4": lambda: FiniteMDP.from_cliff_grid(CliffGrid(6, 4)),
    "cliff-grid-12x4-stay": lambda: FiniteMDP.from_cliff_grid(CliffGrid(12, 4, "stay")),
}


@functools.cache
def load_model(name: str) -> tuple[FiniteMDP, Any]:
    """The model ``name`` of :data:`MODELS` and its Storm encoding, built once per
    session (skipped where this gymnasium's Taxi has no ``is_rainy``)."""
    if name == "taxi-rainy":
        try:
            taxi(is_rainy=True)
        except TypeError:
            pytest.skip("this gymnasium's Taxi has no is_rainy")
    mdp = MODELS[name]()
    return mdp, to_stormpy(mdp)
