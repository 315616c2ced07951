"""SklearnPredictor: any classifier with predict_proba."""

from __future__ import annotations

import numpy as np
import pytest
from _cases import cliff_data
from sklearn.linear_model import LogisticRegression
from sklearn.tree import DecisionTreeClassifier

from shieldkit import Shield
from shieldkit.envs import GridFeatures
from shieldkit.errors import InvalidInputError, PersistenceError
from shieldkit.predictors import SklearnPredictor


def test_wraps_the_unsafe_column_of_predict_proba():
    states, actions, unsafe = cliff_data()
    predictor = SklearnPredictor(LogisticRegression(), remember_unsafe=False).fit(
        states, actions, unsafe)
    inputs = np.hstack([states, np.eye(4)[actions]])
    expected = predictor.estimator_.predict_proba(inputs)[:, 1]
    np.testing.assert_array_equal(predictor.predict_proba(states, actions), expected)
    assert list(predictor.estimator_.classes_) == [False, True]


def test_estimator_is_cloned():
    estimator = LogisticRegression()
    predictor = SklearnPredictor(estimator).fit(*cliff_data())
    assert predictor.estimator is estimator
    assert predictor.estimator_ is not estimator
    assert not hasattr(estimator, "coef_")


def test_a_tree_learns_the_cliff_exactly():
    states, actions, unsafe = cliff_data()
    predictor = SklearnPredictor(DecisionTreeClassifier(random_state=0),
                                 remember_unsafe=False).fit(states, actions, unsafe)
    full = cliff_data(12, 4)
    np.testing.assert_array_equal(predictor.predict_proba(full[0], full[1]), full[2])


@pytest.mark.parametrize("label", [0, 1])
def test_single_class_data_gives_a_constant(label):
    states, actions, _ = cliff_data()
    unsafe = np.full(len(states), label)
    predictor = SklearnPredictor(LogisticRegression(), remember_unsafe=False).fit(
        states, actions, unsafe)
    assert predictor.estimator_ is None
    np.testing.assert_array_equal(predictor.risk(states[0]), [float(label)] * 4)


def test_estimator_without_predict_proba():
    class NoProba:
        def fit(self, x, y):
            return self

    with pytest.raises(InvalidInputError, match="has no predict_proba"):
        SklearnPredictor(NoProba()).fit(*cliff_data())


def test_in_a_shield():
    states, actions, unsafe = cliff_data()
    predictor = SklearnPredictor(DecisionTreeClassifier(random_state=0)).fit(
        states, actions, unsafe)
    shield = Shield(predictor, features=GridFeatures(12, 4, "local"))
    safe = shield.safe_actions(36).tolist()  # the start: right is the cliff
    assert 0 in safe and 1 not in safe
    assert shield.decide(36, 1).action == 0


def test_save_raises(tmp_path):
    predictor = SklearnPredictor(LogisticRegression()).fit(*cliff_data())
    with pytest.raises(PersistenceError, match="cannot be saved without pickle"):
        predictor.save(tmp_path / "p.npz")
    assert list(tmp_path.iterdir()) == []
