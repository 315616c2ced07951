"""MLPPredictor: what the optimiser learns on Cliff Walking, the fast inference path."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from _cases import cliff_data

from shieldkit.errors import InvalidInputError
from shieldkit.predictors import MLPPredictor


def _recall_and_false_alarms(predictor, data, cut=0.5):
    states, actions, unsafe = data
    proba = predictor.predict_proba(states, actions)
    return float((proba[unsafe] > cut).mean()), int((proba[~unsafe] > cut).sum())


def test_adam_learns_the_cliff_exactly_and_transfers_to_the_full_grid():
    """Measured: Adam (lr 0.01, full batch) on the 76 available pairs of the 6x4 grid with
    the local encoding separates them after 300 epochs (min P on unsafe pairs 0.948, max
    on safe ones 0.066); 500 epochs leave a wide margin. The 160 pairs of the 12x4 grid
    have the same local features, so recall there is 1 too, with no false alarm."""
    small, full = cliff_data(6, 4), cliff_data(12, 4)
    predictor = MLPPredictor(epochs=500, remember_unsafe=False).fit(*small)
    for data in (small, full):
        recall, false_alarms = _recall_and_false_alarms(predictor, data)
        assert recall == 1.0 and false_alarms == 0
        states, actions, unsafe = data
        proba = predictor.predict_proba(states, actions)
        assert proba[unsafe].min() > 0.9 and proba[~unsafe].max() < 0.1
    assert predictor.loss_curve_[-1] < 0.01
    assert predictor.loss_curve_[-1] < predictor.loss_curve_[0]


def test_sgd_barely_learns_at_the_paper_budget():
    """Measured: plain SGD at lr 0.01 after 1,500 full-batch epochs still predicts "safe"
    everywhere: recall 0 on both grids (P on the unsafe pairs 0.24 to 0.47, on the safe
    ones up to 0.41, around the base rate 12/76), final loss 0.277; Adam reaches 0.0003
    with the same budget. A shield at the paper's threshold 0.7 would permit every move."""
    small, full = cliff_data(6, 4), cliff_data(12, 4)
    sgd = MLPPredictor(optimizer="sgd", epochs=1500, remember_unsafe=False).fit(*small)
    for data in (small, full):
        assert _recall_and_false_alarms(sgd, data) == (0.0, 0)
    assert sgd.loss_curve_[-1] > 0.25
    states, actions, unsafe = small
    assert sgd.predict_proba(states, actions)[unsafe].max() < 0.5


def test_default_is_adam_with_the_papers_settings():
    params = MLPPredictor().get_params()
    assert params["optimizer"] == "adam"
    assert params["learning_rate"] == 0.01
    assert params["hidden"] == 190
    assert params["remember_unsafe"] is True


def test_torch_module_agrees_with_risk():
    states, actions, unsafe = cliff_data()
    predictor = MLPPredictor(epochs=200).fit(states, actions, unsafe)
    module = predictor.torch_module()
    assert isinstance(module, torch.nn.Module)
    n_actions = predictor.n_actions_
    for state in np.unique(states, axis=0):
        inputs = np.hstack([np.tile(state, (n_actions, 1)), np.eye(n_actions)])
        with torch.no_grad():
            reference = module(torch.as_tensor(inputs)).numpy()[:, 0]
        # risk() includes known-unsafe pairs; compare the network itself
        np.testing.assert_allclose(predictor._risk(state), reference, rtol=0, atol=1e-9)
        known = predictor.known_unsafe_.mask(state)
        expected = reference if known is None else np.where(known, 1.0, reference)
        np.testing.assert_allclose(predictor.risk(state), expected, rtol=0, atol=1e-9)


def test_learned_attributes_have_documented_shapes():
    states, actions, unsafe = cliff_data()
    predictor = MLPPredictor(hidden=7, epochs=3).fit(states, actions, unsafe)
    shapes = {k: v.shape for k, v in predictor.weights_.items()}
    assert shapes == {"w_state": (7, 4), "w_action": (7, 4), "b_hidden": (7,),
                      "w_out": (7,), "b_out": (1,)}
    assert all(v.dtype == np.float64 for v in predictor.weights_.values())
    assert len(predictor.loss_curve_) == 3
    np.testing.assert_allclose(predictor.mean_, states.mean(axis=0))
    np.testing.assert_allclose(predictor.scale_, states.std(axis=0))


def test_constant_feature_is_not_divided_by_zero():
    states, actions, unsafe = cliff_data()
    states = np.hstack([states, np.full((len(states), 1), 5.0)])
    predictor = MLPPredictor(epochs=5).fit(states, actions, unsafe)
    assert predictor.scale_[-1] == 1.0
    assert np.isfinite(predictor.predict_proba(states, actions)).all()


def test_risk_is_float64_and_batches_float32_within_1e5():
    states, actions, unsafe = cliff_data()
    predictor = MLPPredictor(epochs=200, remember_unsafe=False).fit(states, actions, unsafe)
    batch = predictor.predict_proba(states, actions)
    single = np.array([predictor.risk(s)[a] for s, a in zip(states, actions, strict=True)])
    np.testing.assert_allclose(single, batch, rtol=0, atol=1e-5)
    # large batches (the BLAS-limited path) give the same answers as small ones
    many = np.tile(states, (10, 1))
    np.testing.assert_array_equal(predictor.predict_proba(many, np.tile(actions, 10)),
                                  np.tile(batch, 10))


def test_extreme_inputs_do_not_overflow():
    states, actions, unsafe = cliff_data()
    predictor = MLPPredictor(epochs=50).fit(states, actions, unsafe)
    far = np.full((4, 4), 1e6)
    with np.errstate(all="raise"):
        proba = predictor.predict_proba(far, np.arange(4))
        risk = predictor.risk(far[0])
    assert np.all((proba >= 0) & (proba <= 1)) and np.all((risk >= 0) & (risk <= 1))


@pytest.mark.parametrize("param, value, message", [
    ("hidden", 0, r"hidden == 0, must be >= 1"),
    ("optimizer", "rmsprop", r"optimizer == 'rmsprop', must be one of \('adam', 'sgd'\)"),
    ("learning_rate", -0.1, r"learning_rate == -0.1, must be a finite number > 0"),
    ("epochs", 0, r"epochs == 0, must be >= 1"),
    ("batch_size", 0, r"batch_size == 0, must be >= 1"),
    ("seed", 1.5, r"seed == 1.5, must be an int"),
])
def test_invalid_parameters_are_reported_at_fit(param, value, message):
    predictor = MLPPredictor(**{"epochs": 2, param: value})  # __init__ only stores
    assert getattr(predictor, param) == value
    with pytest.raises(InvalidInputError, match=message):
        predictor.fit(*cliff_data())
    assert not predictor.is_fitted  # a failed fit leaves an unfitted predictor


def test_refit_replaces_the_model():
    states, actions, unsafe = cliff_data()
    predictor = MLPPredictor(epochs=5, remember_unsafe=False).fit(states, actions, unsafe)
    before = predictor.predict_proba(states, actions)
    predictor.fit(states, actions, ~unsafe)
    after = predictor.predict_proba(states, actions)
    assert not np.array_equal(before, after)


def test_training_does_not_change_global_torch_settings():
    threads = torch.get_num_threads()
    MLPPredictor(epochs=2).fit(*cliff_data())
    assert torch.get_num_threads() == threads


def test_fit_leaves_the_global_torch_rng_alone():
    torch.manual_seed(0)
    expected = torch.rand(3)
    torch.manual_seed(0)
    MLPPredictor(epochs=1).fit(*cliff_data())
    assert torch.equal(torch.rand(3), expected)


def test_empty_batch_through_the_unchecked_path():
    predictor = MLPPredictor(epochs=1).fit(*cliff_data())
    out = predictor.predict_proba_unchecked(np.zeros((0, 4)), np.zeros(0, np.int64))
    assert out.shape == (0,)
