"""ShieldWrapper step cost on Gymnasium's own CliffWalking-v1, against the raw step.

Group "wrapper-cliffwalking": the baseline is the bare ``gym.make("CliffWalking-v1")``
step, measured in the same run; the wrapped steps use a precomputed oracle shield (from
the environment's transition table) and a lookup-table shield. Every function takes one
step of a fixed, seeded sequence of uniformly random actions and resets on termination,
so the three rows do the same work but for the gate. Target: at most 1.5x the baseline.
"""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

from shieldkit import DiscreteIndex, LookupTablePredictor, OraclePredictor, Shield, oracle_shield
from shieldkit.envs.cliff_walking import CliffGrid
from shieldkit.envs.transition_table import TransitionTableModel, cliff_fall
from shieldkit.wrappers import ShieldWrapper
from tests.benchmarks.constants import measure

GROUP = "wrapper-cliffwalking"


def _stepper(env: gym.Env):
    actions = itertools.cycle(np.random.default_rng(0).integers(0, 4, 10_000).tolist())
    env.reset(seed=0)
    step = env.step
    reset = env.reset

    def one_step():
        result = step(next(actions))
        if result[2]:
            reset()
        return result
    return one_step


def _table_shield() -> Shield:
    grid = CliffGrid(12, 4, "stay")  # the same transitions as CliffWalking-v1
    cells, actions = np.nonzero(np.ones((48, 4), bool))
    table = LookupTablePredictor(n_actions=4).fit(cells[:, None], actions,
                                                  grid.unsafe[cells, actions])
    return Shield(table, features=DiscreteIndex(48))


def _natural_oracle_shield() -> Shield:
    """The natural call, without a feature map: it precomputes by itself (the model's
    states are indices)."""
    model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
    shield = Shield(OraclePredictor(model))
    assert shield.is_precomputed
    return shield


def _live_oracle_shield() -> Shield:
    model = TransitionTableModel.from_env(gym.make("CliffWalking-v1"), cliff_fall)
    return Shield(OraclePredictor(model), precompute=False)


SHIELDS = {"oracle": lambda: oracle_shield(gym.make("CliffWalking-v1"), cliff_fall),
           "oracle-no-feature-map": _natural_oracle_shield,
           "oracle-live": _live_oracle_shield,
           "table": _table_shield}


def test_baseline_raw_step(benchmark):
    result = measure(benchmark, GROUP, _stepper(gym.make("CliffWalking-v1")), baseline=True)
    assert len(result) == 5


@pytest.mark.parametrize("name", list(SHIELDS))
def test_wrapped_step(benchmark, name):
    env = ShieldWrapper(gym.make("CliffWalking-v1"), SHIELDS[name]())
    result = measure(benchmark, GROUP, _stepper(env))
    assert result[1] != -100 and "shield" in result[4]
