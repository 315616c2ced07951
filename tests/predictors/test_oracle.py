"""OraclePredictor on Cliff Walking: exactly the grid's own unsafe table."""

from __future__ import annotations

import numpy as np
import pytest

from shieldkit.envs import CliffGrid, CliffWalkingEnv, CliffWalkingModel
from shieldkit.errors import InvalidInputError
from shieldkit.predictors import OraclePredictor, SafetyModel

SIZES = [(6, 4, "blocked"), (12, 4, "blocked"), (12, 4, "stay"), (5, 3, "stay")]


@pytest.mark.parametrize("width, height, walls", SIZES)
def test_oracle_equals_the_grid_everywhere(width, height, walls):
    grid = CliffGrid(width, height, walls)
    oracle = OraclePredictor(CliffWalkingModel(width, height, walls))
    assert oracle.is_fitted
    assert (oracle.n_features_in_, oracle.n_actions_) == (1, 4)
    cells = np.arange(grid.n_cells, dtype=np.float64)
    risk = np.array([oracle.risk([c]) for c in cells])
    np.testing.assert_array_equal(risk, grid.unsafe.astype(np.float64))
    proba = oracle.predict_proba(np.repeat(cells, 4)[:, None], np.tile(np.arange(4),
                                                                       grid.n_cells))
    np.testing.assert_array_equal(proba.reshape(-1, 4), grid.unsafe)
    assert grid.unsafe.sum() > 0


@pytest.mark.parametrize("width, height, walls", SIZES)
def test_oracle_agrees_with_env_step(width, height, walls):
    env = CliffWalkingEnv(width, height, walls)
    env.reset(seed=0)
    oracle = OraclePredictor(env.model())
    for cell in range(env.grid.n_cells):
        for action in range(4):
            if not env.grid.available[cell, action]:
                continue  # a blocked move is executed as "stay": never unsafe
            env.cell = cell
            _, _, _, _, info = env.step(action)
            assert info["unsafe"] == (oracle.risk([cell])[action] == 1.0), (cell, action)


def test_fit_is_a_no_op_returning_self():
    oracle = OraclePredictor(CliffWalkingModel(6, 4))
    before = oracle.risk([19])
    assert oracle.fit() is oracle
    assert oracle.fit(np.zeros((3, 1)), [0, 1, 2], [1, 1, 1]) is oracle
    np.testing.assert_array_equal(oracle.risk([19]), before)
    assert oracle.known_unsafe_ is None
    assert oracle.get_params()["model"] is oracle.model


@pytest.mark.parametrize("state", [[2.5], [-1.0], [24.0]])
def test_invalid_cells_are_rejected(state):
    oracle = OraclePredictor(CliffWalkingModel(6, 4))
    with pytest.raises(InvalidInputError, match="cell index"):
        oracle.risk(state)
    with pytest.raises(InvalidInputError, match="cell indices"):
        oracle.predict_proba([state], [0])


class _RowModel:
    """A minimal SafetyModel without unsafe_batch: the oracle scores row by row."""

    n_actions = 2
    n_features = 2

    def unsafe_actions(self, state):
        return np.array([state[0] > 0, state[1] > 0])


def test_protocol_model_without_batch():
    model = _RowModel()
    assert isinstance(model, SafetyModel)
    oracle = OraclePredictor(model)
    states = np.array([[1.0, -1.0], [-1.0, 1.0], [0.0, 0.0]])
    np.testing.assert_array_equal(oracle.predict_proba(states, [0, 0, 1]), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(oracle.risk([1.0, 1.0]), [1.0, 1.0])


def test_model_breaking_the_protocol():
    oracle = OraclePredictor(object())
    with pytest.raises(InvalidInputError, match="SafetyModel protocol"):
        oracle.fit()
    with pytest.raises(InvalidInputError, match="SafetyModel protocol"):
        oracle.risk([0.0])
