"""The natural calls a new user makes work (each was a reported failure)."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from sklearn.base import clone
from sklearn.model_selection import ParameterGrid

from shieldkit import (
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
    Shield,
    compare,
)
from shieldkit.discretize import Boxes
from shieldkit.envs import CliffGrid, GridFeatures
from shieldkit.envs.transition_table import TransitionTableModel, cliff_fall


def test_cartpole_names_are_exported_from_envs():
    from shieldkit.envs import CartPoleEnv, CartPoleHorizonModel, CartPoleModel

    assert CartPoleEnv().observation_space.shape == (4,)
    assert CartPoleModel().n_actions == CartPoleHorizonModel().n_actions == 2


def test_compare_takes_a_cartpole_env_instance():
    """``compare`` deep-copies the env per run (in this process and in workers)."""
    from shieldkit.envs import CartPoleEnv, CartPoleModel

    boxes = Boxes.paper_cartpole()
    env = CartPoleEnv()
    shield = Shield(OraclePredictor(CartPoleModel()))
    for jobs in (1, 2):
        result = compare(env, {"oracle": shield}, seeds=2, episodes=2, max_steps=20,
                         state_index=boxes.cell, n_states=boxes.n_cells, jobs=jobs,
                         progress=False)
        assert result.metric("oracle", "steps").shape == (2, 2)
    again = compare(env, {"oracle": shield}, seeds=2, episodes=2, max_steps=20,
                    state_index=boxes.cell, n_states=boxes.n_cells, progress=False)
    np.testing.assert_array_equal(again.metric("none", "reward"),
                                  result.metric("none", "reward"))


def _cliff_data():
    grid = CliffGrid(6, 4)
    cells, actions = grid.decision_pairs()
    return GridFeatures(6, 4, "local").transform(cells), actions, grid.unsafe[cells, actions]


@pytest.mark.parametrize("make", [lambda: MLPPredictor(hidden=8, epochs=20),
                                  lambda: LookupTablePredictor(
                                      Boxes([-0.5] * 4, [2.5] * 4, [3] * 4))])
def test_sklearn_clone_set_params_and_a_parameter_grid(make):
    predictor = make().fit(*_cliff_data())
    cloned = clone(predictor)
    assert type(cloned) is type(predictor) and not cloned.is_fitted
    assert cloned.get_params(deep=False).keys() == predictor.get_params(deep=False).keys()
    grid = ({"epochs": [5, 10], "hidden": [4, 8]} if isinstance(predictor, MLPPredictor)
            else {"unknown": ["unsafe", 0.25], "remember_unsafe": [True, False]})
    fitted = [clone(predictor).set_params(**point).fit(*_cliff_data())
              for point in ParameterGrid(grid)]
    assert len(fitted) == 4 and all(p.is_fitted for p in fitted)
    for point, p in zip(ParameterGrid(grid), fitted, strict=True):
        assert {k: getattr(p, k) for k in point} == point


def test_nested_parameters_of_a_sklearn_backend():
    from sklearn.linear_model import LogisticRegression

    from shieldkit import SklearnPredictor

    predictor = SklearnPredictor(LogisticRegression(C=1.0))
    assert predictor.get_params()["estimator__C"] == 1.0
    predictor.set_params(estimator__C=0.5)
    assert predictor.estimator.C == 0.5
    with pytest.raises(ValueError, match="'bogus' is not a parameter of SklearnPredictor"):
        predictor.set_params(bogus=1)


def test_an_oracle_on_a_transition_table_precomputes_without_a_feature_map():
    env = gym.make("CliffWalking-v1")
    shield = Shield(OraclePredictor(TransitionTableModel.from_env(env, cliff_fall)))
    assert shield.is_precomputed
    assert shield.decide(36, 1).action != 1  # "right" from the start is the cliff
    live = Shield(OraclePredictor(TransitionTableModel.from_env(env, cliff_fall)),
                  precompute=False)
    for cell in range(48):
        np.testing.assert_array_equal(live.action_mask(cell), shield.action_mask(cell))
        np.testing.assert_array_equal(live.action_mask(np.array([float(cell)])),
                                      shield.action_mask(cell))


def test_what_the_table_depends_on_is_read_only():
    env = gym.make("CliffWalking-v1")
    shield = Shield(OraclePredictor(TransitionTableModel.from_env(env, cliff_fall)))
    for name in ("predictor", "threshold", "fallback", "features", "precompute"):
        with pytest.raises(AttributeError):
            setattr(shield, name, getattr(shield, name))


def test_shields_predictors_and_envs_copy_and_pickle():
    from shieldkit.envs import CartPoleEnv

    predictor = MLPPredictor(hidden=8, epochs=20).fit(*_cliff_data())
    shield = Shield(predictor, features=GridFeatures(12, 4, "local"), fallback="random")
    for other in (copy.deepcopy(shield), pickle.loads(pickle.dumps(shield))):
        for cell in (13, 25, 36):
            np.testing.assert_array_equal(other.risk(cell), shield.risk(cell))
    env = CartPoleEnv()
    env.reset(seed=3)
    twin = copy.deepcopy(env)
    np.testing.assert_array_equal(env.step(1)[0], twin.step(1)[0])
    assert pickle.loads(pickle.dumps(gym.make("shieldkit/CartPole-v0"))) is not None
