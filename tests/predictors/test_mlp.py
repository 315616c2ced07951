"""MLPPredictor: what the optimiser learns on Cliff Walking, the fast inference path,
training bit-identical to the torch.optim loop, interval bounds of the risk."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from _cases import cliff_data
from scipy.special import expit

from shieldkit.errors import InvalidInputError, NotFittedError
from shieldkit.predictors import MLPPredictor
from tests._support.float_error import FLOAT32, FLOAT64, risk_error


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
    # The same network without the hard constraint: its risk() is the network itself.
    network = MLPPredictor(epochs=200, remember_unsafe=False).fit(states, actions, unsafe)
    module = predictor.torch_module()
    assert isinstance(module, torch.nn.Module)
    n_actions = predictor.n_actions_
    for state in np.unique(states, axis=0):
        inputs = np.hstack([np.tile(state, (n_actions, 1)), np.eye(n_actions)])
        with torch.no_grad():
            reference = module(torch.as_tensor(inputs)).numpy()[:, 0]
        np.testing.assert_allclose(network.risk(state), reference, rtol=0, atol=1e-9)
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


def test_risk_is_float64_and_batches_float32_within_their_rounding_error():
    """Single states are evaluated in float64, batches in float32 through BLAS, whose
    summation order depends on the CPU, the block size and the thread count: each result
    is within the forward-error bound of its precision (tests/_support/float_error.py)
    of the exact risk, so two results differ by at most the sum of their bounds."""
    states, actions, unsafe = cliff_data()
    predictor = MLPPredictor(epochs=200, remember_unsafe=False).fit(states, actions, unsafe)
    batch = predictor.predict_proba(states, actions)
    single = np.array([predictor.risk(s)[a] for s, a in zip(states, actions, strict=True)])
    assert single.dtype == batch.dtype == np.float64
    bound32 = risk_error(predictor, states, actions, FLOAT32)
    bound64 = risk_error(predictor, states, actions, FLOAT64)
    assert np.all(bound32 < 1e-4) and np.all(bound64 < 1e-12)  # far below any margin
    assert np.all(np.abs(single - batch) <= bound32 + bound64)
    # large batches (the BLAS-limited path, single-threaded) against small ones
    many = np.tile(states, (10, 1))
    large = predictor.predict_proba(many, np.tile(actions, 10))
    assert np.all(np.abs(large - np.tile(batch, 10)) <= 2 * np.tile(bound32, 10))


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


# ---------------------------------------------------------------- training: bit-identity
def _reference_fit(states, actions, unsafe, hidden, optimizer, lr, epochs, batch, seed,
                   n_actions):
    """shieldkit 0.1's training loop (nn.Sequential, BCEWithLogitsLoss, torch.optim),
    verbatim: the fast loop must reproduce its weights and loss curve bit for bit."""
    n = len(states)
    batch = n if batch is None else batch
    mean, scale = states.mean(axis=0), states.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    inputs = np.hstack([(states - mean) / scale, np.eye(n_actions)[actions]])
    generator = torch.Generator().manual_seed(seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        x = torch.as_tensor(inputs, dtype=torch.float32)
        y = torch.as_tensor(unsafe, dtype=torch.float32)
        layer1 = torch.nn.utils.skip_init(torch.nn.Linear, inputs.shape[1], hidden)
        layer2 = torch.nn.utils.skip_init(torch.nn.Linear, hidden, 1)
        with torch.no_grad():
            for layer in (layer1, layer2):
                bound = 1.0 / np.sqrt(layer.in_features)
                layer.weight.uniform_(-bound, bound, generator=generator)
                layer.bias.uniform_(-bound, bound, generator=generator)
        model = torch.nn.Sequential(layer1, torch.nn.Sigmoid(), layer2)
        params = list(model.parameters())
        opt = (torch.optim.Adam(params, lr=lr) if optimizer == "adam"
               else torch.optim.SGD(params, lr=lr))
        loss_fn = torch.nn.BCEWithLogitsLoss()
        curve = []
        for _ in range(epochs):
            order = torch.randperm(n, generator=generator) if batch < n else torch.arange(n)
            total = 0.0
            for start in range(0, n, batch):
                idx = order[start:start + batch]
                opt.zero_grad()
                loss = loss_fn(model(x[idx]).squeeze(1), y[idx])
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            curve.append(total / n)
    finally:
        torch.set_num_threads(threads)
    w1 = layer1.weight.detach().double().numpy()
    d = states.shape[1]
    return {"w_state": w1[:, :d], "w_action": w1[:, d:],
            "b_hidden": layer1.bias.detach().double().numpy(),
            "w_out": layer2.weight.detach().double().numpy()[0],
            "b_out": layer2.bias.detach().double().numpy()}, curve


def _two_feature_data():
    rng = np.random.default_rng(123)
    states = rng.normal(size=(300, 2))
    actions = rng.integers(0, 2, 300)
    return states, actions, states[:, 0] + 0.3 * actions > 0.5


@pytest.mark.parametrize("params", [
    {"epochs": 500},  # the reproduction's Cliff Walking fit
    {"epochs": 120, "seed": 3},
    {"optimizer": "sgd", "epochs": 150, "seed": 1},
    {"epochs": 40, "batch_size": 16, "seed": 2},
    {"hidden": 13, "epochs": 30, "batch_size": 7, "seed": 5},
    {"optimizer": "sgd", "epochs": 20, "batch_size": 32, "seed": 4},
    {"hidden": 20, "epochs": 10, "batch_size": 76, "seed": 8},  # one batch of exactly n
    {"hidden": 20, "epochs": 10, "batch_size": 1000, "seed": 9},  # batch above n
    {"hidden": 89, "epochs": 15, "batch_size": 64, "seed": 7, "data": "two-feature"},
])
def test_fit_is_bit_identical_to_the_torch_optim_loop(params):
    params = dict(params)
    data = _two_feature_data() if params.pop("data", None) else cliff_data()
    predictor = MLPPredictor(remember_unsafe=False, **params).fit(*data)
    full = {**MLPPredictor().get_params(), **params}
    weights, curve = _reference_fit(*data, full["hidden"], full["optimizer"],
                                    full["learning_rate"], full["epochs"],
                                    full["batch_size"], full["seed"], predictor.n_actions_)
    for name, value in weights.items():
        assert np.array_equal(predictor.weights_[name], value), name
    assert predictor.loss_curve_ == curve


def test_fit_does_not_import_torch_dynamo():
    """Constructing a torch optimizer imports torch._dynamo (about 1 s, more than the
    reproduction's three fits); the fit's own Adam must not."""
    code = ("import sys; import numpy as np; from shieldkit.predictors import MLPPredictor;"
            "MLPPredictor(epochs=3).fit(np.arange(8.0).reshape(4, 2), [0, 1, 0, 1],"
            " [0, 1, 1, 0]); print('torch._dynamo' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=300, check=True)
    assert result.stdout.strip().split("\n")[-1] == "False"


# ---------------------------------------------------------------- interval bounds
@pytest.fixture(scope="module")
def small_mlp():
    rng = np.random.default_rng(0)
    states = rng.normal(size=(400, 3))
    actions = rng.integers(0, 2, 400)
    unsafe = (states[:, 0] + 0.5 * actions) > 0.3
    return MLPPredictor(hidden=12, epochs=150, seed=0).fit(states, actions, unsafe)


def network_risk(predictor: MLPPredictor, state: np.ndarray) -> np.ndarray:
    """The network's own risk at ``state``: ``risk`` where no remembered unsafe pair
    overrides it (the states drawn here are never training states)."""
    assert predictor.known_unsafe_.mask(state) is None
    return predictor.risk(state)


def test_risk_bounds_contain_every_sampled_risk(small_mlp):
    """Soundness: for random boxes, every sampled state's network risk lies within the
    bounds."""
    rng = np.random.default_rng(1)
    for _ in range(60):
        centre = rng.normal(size=3) * 2
        radius = rng.uniform(0, 2.0, size=3) * rng.integers(0, 2, size=3)  # some flat
        lower, upper = small_mlp.risk_bounds(centre - radius, centre + radius)
        assert lower.shape == upper.shape == (2,) and np.all(lower <= upper)
        samples = centre + radius * rng.uniform(-1, 1, size=(300, 3))
        corners = centre + radius * rng.choice([-1.0, 1.0], size=(20, 3))
        for s in np.vstack([samples, corners]):
            network = network_risk(small_mlp, s)
            assert np.all(lower <= network + 1e-12) and np.all(network <= upper + 1e-12)


def test_risk_bounds_are_tight_on_a_point_and_match_the_former_formula(small_mlp):
    point = np.array([2.0, 0.0, -1.0])
    lower, upper = small_mlp.risk_bounds(point, point)
    np.testing.assert_allclose(lower, network_risk(small_mlp, point), rtol=0, atol=1e-12)
    np.testing.assert_allclose(upper, network_risk(small_mlp, point), rtol=0, atol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(20):  # shieldkit.verify's centre-radius propagation, as it was
        low = rng.normal(size=3)
        high = low + rng.uniform(0, 1, size=3)
        w = small_mlp.weights_
        z_low = (low - small_mlp.mean_) / small_mlp.scale_
        z_high = (high - small_mlp.mean_) / small_mlp.scale_
        centre, radius = (z_low + z_high) / 2.0, (z_high - z_low) / 2.0
        pre_centre = w["w_state"] @ centre + w["b_hidden"]
        pre_radius = np.abs(w["w_state"]) @ radius
        h_low = expit(pre_centre - pre_radius + w["w_action"].T)
        h_high = expit(pre_centre + pre_radius + w["w_action"].T)
        pos, neg = np.maximum(w["w_out"], 0.0), np.minimum(w["w_out"], 0.0)
        expected = (expit(h_low @ pos + h_high @ neg + w["b_out"][0]),
                    expit(h_high @ pos + h_low @ neg + w["b_out"][0]))
        for got, want in zip(small_mlp.risk_bounds(low, high), expected, strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_risk_bounds_over_unbounded_boxes(small_mlp):
    lower, upper = small_mlp.risk_bounds(np.full(3, -np.inf), np.full(3, np.inf))
    assert np.all((lower >= 0) & (lower <= upper) & (upper <= 1))
    half = small_mlp.risk_bounds([-np.inf, 0.0, 0.0], [0.0, 0.0, 0.0])
    inside = network_risk(small_mlp, np.array([-1e3, 0.0, 0.0]))
    assert np.all(half[0] <= inside + 1e-12) and np.all(inside <= half[1] + 1e-12)
    assert np.all(lower <= half[0] + 1e-12) and np.all(half[1] <= upper + 1e-12)


@pytest.mark.parametrize("low, high, message", [
    ([0.0, 0.0], [1.0, 1.0, 1.0], r"low has shape \(2,\), expected \(3,\)"),
    ([0.0, 0.0, 0.0], [[1.0, 1.0, 1.0]], r"high has shape \(1, 3\), expected \(3,\)"),
    ([0.0, np.nan, 0.0], [1.0, 1.0, 1.0], r"low\[1\] == nan, must be a number or -inf"),
    ([0.0, 0.0, 0.0], [1.0, 1.0, -np.inf], r"high\[2\] == -inf, must be a number or inf"),
    ([np.inf, 0.0, 0.0], [np.inf, 1.0, 1.0], r"low\[0\] == inf, must be a number or -inf"),
    ([0.0, 2.0, 0.0], [1.0, 1.0, 1.0], r"high\[1\] == 1.0, must be >= low\[1\] == 2.0"),
    (["a", 0.0, 0.0], [1.0, 1.0, 1.0], r"low must be array-like of 3 numbers"),
])
def test_risk_bounds_reject_bad_boxes(small_mlp, low, high, message):
    with pytest.raises(InvalidInputError, match=message):
        small_mlp.risk_bounds(low, high)


def test_risk_bounds_need_a_fitted_predictor():
    with pytest.raises(NotFittedError):
        MLPPredictor().risk_bounds([0.0], [1.0])
