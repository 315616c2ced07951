"""The single-state paths of MLPPredictor: the compiled numba kernel and the numpy fallback.

The numpy path is the formula shieldkit has always used (``_reference_risk`` below is a
copy of it); the kernel must agree with it within 1e-12 on random networks, including
extreme weights and states that take the kernel's direct (unfactored) path.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from _cases import cliff_data
from scipy.special import expit

from shieldkit.errors import InvalidInputError
from shieldkit.predictors import MLPPredictor
from shieldkit.predictors import mlp as mlp_module

try:  # importing the kernel module compiles the kernel (or loads numba's cache)
    from shieldkit.predictors import _mlp_kernel
except ImportError:  # numba not installed: the numpy path is tested alone
    _mlp_kernel = None
needs_numba = pytest.mark.skipif(_mlp_kernel is None, reason="numba is not installed")
PATHS = [pytest.param("numba", marks=needs_numba), "numpy"]
#: What "auto" chooses in this process.
AUTO = ("numpy" if _mlp_kernel is None
        or os.environ.get(mlp_module.NO_NUMBA_ENV, "") not in ("", "0") else "numba")


@pytest.fixture(params=PATHS)
def path(request):
    """Run the test on each single-state path, then hand the choice back to "auto"."""
    assert mlp_module.set_inference_kernel(request.param) == request.param
    yield request.param
    mlp_module.set_inference_kernel("auto")


def _network(rng, hidden, d, n_actions, scale=1.0, bias_scale=None, known=None):
    """A predictor with random weights, as loading a saved one builds it."""
    predictor = MLPPredictor(hidden=hidden, n_actions=n_actions)
    predictor.n_features_in_, predictor.n_actions_ = d, n_actions
    predictor.known_unsafe_ = known
    bias_scale = scale if bias_scale is None else bias_scale
    arrays = {"mean": rng.normal(size=d), "scale": rng.uniform(0.2, 3.0, size=d),
              "w.w_state": scale * rng.normal(size=(hidden, d)),
              "w.w_action": bias_scale * rng.normal(size=(hidden, n_actions)),
              "w.b_hidden": bias_scale * rng.normal(size=hidden),
              "w.w_out": rng.normal(size=hidden), "w.b_out": rng.normal(size=1)}
    predictor._set_arrays(arrays, {})
    return predictor


def _reference_risk(predictor, state):
    """The single-state formula of shieldkit 0.1 (six numpy calls), from ``weights_``."""
    w = predictor.weights_
    w_state = w["w_state"] / predictor.scale_
    b_hidden = w["b_hidden"] - w_state @ predictor.mean_
    w_out = 0.5 * w["w_out"]
    b_out = float(w_out.sum()) + float(w["b_out"][0])
    hidden = 0.5 * (w["w_action"].T + b_hidden) + np.dot(0.5 * w_state, state)
    np.tanh(hidden, out=hidden)
    out = np.dot(hidden, w_out)
    out += b_out
    return expit(out, out=out)


# ---------------------------------------------------------------- accuracy
NETWORKS = [  # hidden, d, n_actions, weight scale, bias scale
    (190, 4, 4, 1.0, 1.0), (190, 4, 4, 10.0, 10.0), (890, 2, 2, 3.0, 3.0),
    (1, 1, 1, 1.0, 1.0), (2, 3, 5, 1.0, 1.0), (3, 6, 2, 0.1, 0.1), (257, 5, 3, 1.0, 1.0),
    (190, 4, 4, 300.0, 300.0),  # pre-activations past +-700: the direct path per unit
    (190, 4, 4, 1.0, 1000.0),  # biases out of range: those units always direct
]


@needs_numba
@pytest.mark.parametrize("hidden, d, n_actions, scale, bias_scale", NETWORKS)
def test_kernel_matches_the_reference_formula_within_1e12(hidden, d, n_actions, scale,
                                                          bias_scale):
    rng = np.random.default_rng(hidden * 31 + d * 7 + n_actions)
    for _ in range(3):
        predictor = _network(rng, hidden, d, n_actions, scale, bias_scale)
        states = np.concatenate([rng.normal(size=(150, d)) * 2.0,
                                 rng.normal(size=(40, d)) * 1e3,  # |W x| far past 700
                                 np.zeros((1, d)), np.full((1, d), 1e6)])
        states = predictor.mean_ + predictor.scale_ * states
        for state in states:
            expected = _reference_risk(predictor, state)
            got = _mlp_kernel.risk(predictor._packed, state)
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
            # the numpy path is that formula; BLAS may round its products differently
            # with another memory alignment (measured: up to 7e-16)
            np.testing.assert_allclose(predictor._risk_numpy(state), expected, rtol=0,
                                       atol=1e-14)
            assert np.all((got >= 0.0) & (got <= 1.0))


@needs_numba
def test_the_direct_path_is_taken_where_the_factors_would_overflow():
    """|W x| > 700 for some unit: exp(-W x) alone would overflow to inf and inf * 0 give
    NaN; those units are computed directly, the others factored, and the sum is right."""
    rng = np.random.default_rng(5)
    predictor = _network(rng, 190, 4, 4)
    w_state = predictor.weights_["w_state"] / predictor.scale_
    state = predictor.mean_ + 800.0 * w_state[0] / np.linalg.norm(w_state[0]) ** 2
    g = -(w_state @ (state - predictor.mean_))
    assert abs(g[0]) > 700 and np.sum(np.abs(g) > 700) < 190  # a mix of both paths
    got = _mlp_kernel.risk(predictor._packed, state)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, _reference_risk(predictor, state), rtol=0, atol=1e-12)


@needs_numba
def test_polynomial_exp_is_within_one_ulp_of_numpy():
    x = np.concatenate([np.linspace(-700.0, 700.0, 1_000_001),
                        np.random.default_rng(0).uniform(-700, 700, 200_000), [0.0, -0.0]])
    out, scratch = np.empty_like(x), np.empty(len(x), np.int64)
    _mlp_kernel._exp_limited(x, np.full(len(x), 700.0), out, scratch)
    relative = np.abs(out / np.exp(x) - 1.0)
    assert relative.max() <= 2.5e-16  # measured 2.2e-16: one ulp


@needs_numba
def test_polynomial_exp_answers_1_outside_its_bound():
    x = np.array([701.0, -701.0, np.nan, 5.0, 1e300])
    limit = np.array([700.0, 700.0, 700.0, -1.0, 700.0])
    out, scratch = np.empty(5), np.empty(5, np.int64)
    _mlp_kernel._exp_limited(x, limit, out, scratch)
    assert np.array_equal(out, np.ones(5))


@needs_numba
def test_kernel_refuses_a_state_of_another_length():
    """The rows of the packed array are found from the number of features: a wrong state
    is an error, never a read past the array."""
    predictor = _network(np.random.default_rng(0), 190, 4, 4)
    with pytest.raises(ValueError, match="another number of features"):
        _mlp_kernel.risk(predictor._packed, np.zeros(3))


@needs_numba
def test_nan_state_gives_nan_risk_for_the_shield_to_fail_closed():
    predictor = _network(np.random.default_rng(0), 190, 4, 4)
    state = np.array([0.0, np.nan, 0.0, 0.0])
    assert np.isnan(_mlp_kernel.risk(predictor._packed, state)).all()


# ---------------------------------------------------------------- the predictor's paths
def test_both_paths_give_the_same_risk_and_known_unsafe_answer(path):
    states, actions, unsafe = cliff_data()
    predictor = MLPPredictor(epochs=100).fit(states, actions, unsafe)
    for state, action, bad in zip(states, actions, unsafe, strict=True):
        risk = predictor.risk_unchecked(state)
        known = predictor.known_unsafe_.mask(state)
        reference = _reference_risk(predictor, state)
        expected = reference if known is None else np.where(known, 1.0, reference)
        np.testing.assert_allclose(risk, expected, rtol=0, atol=1e-12)
        if bad:
            assert risk[action] == 1.0
        np.testing.assert_array_equal(predictor.risk(state), risk)


def test_every_query_returns_a_fresh_array(path):
    """The shield makes a decision's risk read-only: a shared buffer would break it."""
    predictor = _network(np.random.default_rng(1), 190, 4, 4)
    state = np.ones(4)
    first = predictor.risk_unchecked(state)
    first.setflags(write=False)
    second = predictor.risk_unchecked(state)
    assert second is not first and second.flags.writeable
    np.testing.assert_array_equal(first, second)


def test_float32_and_strided_states_are_answered(path):
    predictor = _network(np.random.default_rng(2), 190, 4, 4)
    states = np.random.default_rng(3).normal(size=(4, 8))
    strided = states[:, ::2][1]  # a non-contiguous row
    expected = _reference_risk(predictor, strided)
    np.testing.assert_allclose(predictor.risk_unchecked(strided), expected, atol=1e-12)
    np.testing.assert_allclose(predictor.risk_unchecked(strided.astype(np.float32)),
                               _reference_risk(predictor, strided.astype(np.float32)),
                               atol=1e-12)


def test_extreme_states_raise_no_floating_point_error(path):
    predictor = _network(np.random.default_rng(4), 190, 4, 4, scale=50.0)
    with np.errstate(all="raise"):
        for value in (1e6, -1e6, 1e300):
            risk = predictor.risk(np.full(4, value))
            assert np.all((risk >= 0) & (risk <= 1))


def test_set_inference_kernel_reports_and_validates():
    try:
        assert mlp_module.set_inference_kernel("numpy") == "numpy"
        assert mlp_module.inference_kernel() == "numpy"
        assert mlp_module.set_inference_kernel("auto") == "auto"
        assert mlp_module.inference_kernel() == AUTO
        with pytest.raises(InvalidInputError,
                           match=r"name == 'gpu', must be one of \('auto', 'numba', 'numpy'\)"):
            mlp_module.set_inference_kernel("gpu")
    finally:
        mlp_module.set_inference_kernel("auto")


@needs_numba
def test_a_kernel_failing_its_self_check_is_not_used(monkeypatch):
    monkeypatch.setattr(_mlp_kernel, "risk", lambda params, state: np.zeros(2))
    with pytest.warns(RuntimeWarning, match="using numpy"):
        assert mlp_module._load_kernel(required=False) is False
    with pytest.raises(ImportError, match="numba MLP kernel gives"):
        mlp_module._load_kernel(required=True)


class _FailingFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Makes importing the kernel module fail as a numba that cannot compile it would."""

    def find_spec(self, name, path, target=None):
        if name == "shieldkit.predictors._mlp_kernel":
            return importlib.util.spec_from_loader(name, self)
        return None

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        raise RuntimeError("LLVM says no")


def test_a_kernel_that_does_not_compile_is_not_used(monkeypatch):
    import shieldkit.predictors as package

    monkeypatch.delitem(sys.modules, "shieldkit.predictors._mlp_kernel", raising=False)
    monkeypatch.delattr(package, "_mlp_kernel", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_FailingFinder(), *sys.meta_path])
    with pytest.warns(RuntimeWarning, match="does not compile.*LLVM says no"):
        assert mlp_module._load_kernel(required=False) is False
    with pytest.raises(ImportError, match="does not compile"):
        mlp_module._load_kernel(required=True)
    monkeypatch.setitem(sys.modules, "shieldkit.predictors._mlp_kernel", None)  # no numba
    assert mlp_module._load_kernel(required=False) is False
    with pytest.raises(ImportError, match="needs numba"):
        mlp_module._load_kernel(required=True)


_CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    from shieldkit.predictors import MLPPredictor
    from shieldkit.predictors import mlp
    predictor = MLPPredictor(hidden=5, n_actions=2)
    predictor.n_features_in_, predictor.n_actions_ = 3, 2
    predictor.known_unsafe_ = None
    rng = np.random.default_rng(0)
    predictor._set_arrays({"mean": np.zeros(3), "scale": np.ones(3),
                           "w.w_state": rng.normal(size=(5, 3)),
                           "w.w_action": rng.normal(size=(5, 2)),
                           "w.b_hidden": rng.normal(size=5), "w.w_out": rng.normal(size=5),
                           "w.b_out": np.zeros(1)}, {})
    before = "numba" in sys.modules
    predictor.risk(np.zeros(3))
    print(before, "numba" in sys.modules, mlp.inference_kernel())
""")


@pytest.mark.parametrize("variable, expected", [
    pytest.param(None, "False True numba", marks=needs_numba),  # at the first query
    ("1", "False False numpy"),  # SHIELDKIT_NO_NUMBA=1: numba is never imported
])
def test_numba_is_imported_at_the_first_query_only_and_the_variable_turns_it_off(
        variable, expected):
    env = {k: v for k, v in os.environ.items() if k != mlp_module.NO_NUMBA_ENV}
    if variable is not None:
        env[mlp_module.NO_NUMBA_ENV] = variable
    result = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True,
                            text=True, timeout=300, check=True)
    assert result.stdout.split("\n")[-2] == expected
