"""The public predictor contract suite (:mod:`shieldkit.testing.contract`): every backend
passes it, and each check fails on a backend that breaks its rule."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression

from shieldkit import (
    EffectPredictor,
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
    SklearnPredictor,
)
from shieldkit.envs import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.testing import check_predictor, parametrize_with_checks
from shieldkit.testing.contract import (
    check_copy_and_pickle,
    check_input_validation,
    check_not_fitted_error,
    check_outputs,
    check_parameters,
    check_remembers_unsafe,
)


def _data(encoding: str):
    grid = CliffGrid(6, 4)
    cells, actions = grid.decision_pairs()
    return (GridFeatures(6, 4, encoding).transform(cells), actions,
            grid.unsafe[cells, actions])


LOCAL, INDEX = _data("local"), _data("index")


@parametrize_with_checks([lambda: MLPPredictor(hidden=16, epochs=100),
                          lambda: SklearnPredictor(LogisticRegression())], data=LOCAL)
def test_learned_backends_pass_the_contract(make, check, data):
    check(make, data)


@parametrize_with_checks([lambda: LookupTablePredictor(),
                          lambda: OraclePredictor(CliffWalkingModel(6, 4))], data=INDEX)
def test_index_backends_pass_the_contract(make, check, data):
    check(make, data)


# --------------------------------------------------------------------------- they bite
class _Rate(EffectPredictor):
    def __init__(self, n_actions=None, remember_unsafe=True):
        self.n_actions = n_actions
        self.remember_unsafe = remember_unsafe

    def _fit(self, states, actions, unsafe):
        self.rate_ = np.bincount(actions, unsafe, self.n_actions_) / np.maximum(
            np.bincount(actions, minlength=self.n_actions_), 1)

    def _predict_proba(self, states, actions):
        return self.rate_[actions]


class _LearnsInInit(_Rate):
    def __init__(self, n_actions=None, remember_unsafe=True):
        super().__init__(n_actions, remember_unsafe)
        self.table_ = {}


class _ForgetsUnsafe(_Rate):
    def fit(self, states, actions, unsafe):
        super().fit(states, actions, unsafe)
        self.known_unsafe_ = None
        return self


class _Unpicklable(_Rate):
    def _fit(self, states, actions, unsafe):
        super()._fit(states, actions, unsafe)
        self.hook_ = lambda x: x


class _AlwaysFitted(_Rate):
    @property
    def is_fitted(self):
        return True


class _LeavesRange(_Rate):
    def _predict_proba(self, states, actions):
        return super()._predict_proba(states, actions) + 1.5


class _AcceptsAnything(_Rate):
    def predict_proba(self, states, actions):
        return self.predict_proba_unchecked(np.atleast_2d(np.asarray(states, float)),
                                            np.asarray(actions).astype(int) % 4)


@pytest.mark.parametrize("broken, check", [
    (_LearnsInInit, check_parameters),
    (_ForgetsUnsafe, check_remembers_unsafe),
    (_Unpicklable, check_copy_and_pickle),
    (_AlwaysFitted, check_not_fitted_error),
    (_LeavesRange, check_outputs),
    (_AcceptsAnything, check_input_validation),
])
def test_each_check_catches_its_broken_backend(broken, check):
    check(_Rate, INDEX)  # the correct backend passes the same check
    with pytest.raises(AssertionError):
        check(broken, INDEX)


def test_check_predictor_names_the_failing_check():
    with pytest.raises(AssertionError, match=r"^check_parameters: "):
        check_predictor(_LearnsInInit, INDEX)
    check_predictor(_Rate, INDEX)
