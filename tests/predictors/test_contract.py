"""The EffectPredictor contract, shared by every backend (the cases are in _cases.py)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from _cases import CASES, Case, cliff_data

from shieldkit import Shield
from shieldkit.envs import CliffGrid, GridFeatures
from shieldkit.errors import (
    BackendContractError,
    InvalidInputError,
    NotFittedError,
    ShieldkitError,
)
from shieldkit.predictors import EffectPredictor, MLPPredictor


@pytest.fixture(params=CASES, ids=[c.name for c in CASES])
def case(request) -> Case:
    return request.param


_FITTED: dict[str, EffectPredictor] = {}


@pytest.fixture
def fitted(case: Case) -> EffectPredictor:
    """The case's predictor fitted on its data (cached: tests must not refit it)."""
    if case.name not in _FITTED:
        _FITTED[case.name] = case.fitted()
    return _FITTED[case.name]


# --------------------------------------------------------------------------- basics
def test_fit_returns_self(case):
    predictor = case.make()
    assert predictor.fit(*case.data()) is predictor


def test_predict_proba_shape_dtype_range(case, fitted):
    states, actions, _ = case.data()
    proba = fitted.predict_proba(states, actions)
    assert isinstance(proba, np.ndarray)
    assert proba.shape == (len(states),)
    assert proba.dtype == np.float64
    assert np.all((proba >= 0.0) & (proba <= 1.0))


def test_risk_shape_and_agrees_with_predict_proba(case, fitted):
    states, _, _ = case.data()
    n_actions = fitted.n_actions_
    assert n_actions == 4
    assert fitted.n_features_in_ == states.shape[1]
    for state in np.unique(states, axis=0):
        risk = fitted.risk(state)
        assert risk.shape == (n_actions,)
        assert risk.dtype == np.float64
        assert np.all((risk >= 0.0) & (risk <= 1.0))
        rows = fitted.predict_proba(np.tile(state, (n_actions, 1)), np.arange(n_actions))
        if case.risk_atol:
            np.testing.assert_allclose(risk, rows, rtol=0, atol=case.risk_atol)
        else:
            np.testing.assert_array_equal(risk, rows)


def test_risk_accepts_lists_and_integer_states(case, fitted):
    states, _, _ = case.data()
    state = states[5]
    np.testing.assert_array_equal(fitted.risk(state.tolist()), fitted.risk(state))
    np.testing.assert_array_equal(fitted.risk(state.astype(np.int64)), fitted.risk(state))


def test_not_fitted_before_fit(case):
    predictor = case.make()
    states, actions, _ = case.data()
    if not case.needs_fit:  # the oracle's knowledge is its model: usable at once
        assert predictor.is_fitted
        assert predictor.predict_proba(states, actions).shape == (len(states),)
        return
    assert not predictor.is_fitted
    with pytest.raises(NotFittedError, match=type(predictor).__name__):
        predictor.predict_proba(states, actions)
    with pytest.raises(NotFittedError):
        predictor.risk(states[0])
    with pytest.raises(NotFittedError):
        Shield(predictor)
    assert issubclass(NotFittedError, ValueError)
    assert issubclass(NotFittedError, AttributeError)


# --------------------------------------------------------------------------- validation
def _bad_inputs(states, actions, unsafe):
    """(label, states, actions, unsafe, message regex): each breaks one rule."""
    n = len(states)
    nan_states = states.copy()
    nan_states[1, 0] = np.nan
    inf_states = states.copy()
    inf_states[2, 0] = np.inf
    big = actions.copy()
    big[2] = 4
    negative = actions.copy()
    negative[0] = -1
    fractional = actions.astype(np.float64)
    fractional[3] = 1.5
    labels = unsafe.astype(np.int64)
    labels[0] = 2
    return [
        ("1-D states", states[:, 0], actions, unsafe,
         rf"2D array for states .* got 1D array of shape \({n},\)"),
        ("NaN state", nan_states, actions, unsafe, r"states must hold finite values; "
         r"states\[1, 0\] == nan"),
        ("inf state", inf_states, actions, unsafe, r"states\[2, 0\] == inf"),
        ("action out of range", states, big, unsafe, r"actions contains 4, must be in \[0, 4\)"),
        ("negative action", states, negative, unsafe, r"actions contains -1"),
        ("non-integral action", states, fractional, unsafe,
         r"actions must hold integers, got actions\[3\] == 1.5"),
        ("string actions", states, actions.astype(str), unsafe, r"actions must hold integers"),
        ("short actions", states, actions[:-1], unsafe,
         rf"actions has shape \({n - 1},\), expected \({n},\)"),
        ("labels not 0/1", states, actions, labels, r"unsafe must hold booleans or 0/1, got "
         r"values \[0, 1, 2\]"),
        ("short labels", states, actions, unsafe[:-1],
         rf"unsafe has shape \({n - 1},\), expected \({n},\)"),
        ("empty states", states[:0], actions[:0], unsafe[:0], r"states has 0 samples"),
    ]


@pytest.mark.parametrize("index", range(11))
def test_fit_validates_input(case, index):
    if not case.needs_fit:
        pytest.skip("the oracle's fit ignores data")
    states, actions, unsafe = case.data()
    # fit with n_actions given, so an out-of-range action is an error and not a new action
    predictor = case.make()
    if hasattr(predictor, "n_actions"):
        predictor.n_actions = 4
    label, s, a, u, message = _bad_inputs(states, actions, unsafe)[index]
    with pytest.raises(InvalidInputError, match=message):
        predictor.fit(s, a, u)
    assert not predictor.is_fitted, label


@pytest.mark.parametrize("index", [i for i in range(11) if i not in (8, 9)])
def test_predict_proba_validates_input(case, fitted, index):
    states, actions, unsafe = case.data()
    _, s, a, _, message = _bad_inputs(states, actions, unsafe)[index]
    with pytest.raises(InvalidInputError, match=message):
        fitted.predict_proba(s, a)


def test_predict_proba_checks_n_features(case, fitted):
    states, actions, _ = case.data()
    wider = np.hstack([states, states[:, :1]])
    d = states.shape[1]
    with pytest.raises(InvalidInputError, match=f"states has {d + 1} features per state, but "
                       f"the predictor was fitted with {d} features"):
        fitted.predict_proba(wider, actions)


def test_risk_validates_state(case, fitted):
    states, _, _ = case.data()
    d = states.shape[1]
    with pytest.raises(InvalidInputError, match=re.escape(f"state has shape ({d + 1},), "
                                                          f"expected ({d},)")):
        fitted.risk(np.zeros(d + 1))
    with pytest.raises(InvalidInputError, match="state has shape"):
        fitted.risk(states[:2])
    bad = states[0].copy()
    bad[0] = np.nan
    with pytest.raises(InvalidInputError, match=r"state must hold finite values, got \[nan"):
        fitted.risk(bad)


def test_invalid_input_is_a_value_error():
    assert issubclass(InvalidInputError, ValueError)
    assert issubclass(InvalidInputError, ShieldkitError)
    assert issubclass(BackendContractError, ShieldkitError)


# --------------------------------------------------------------------------- parameters
def test_init_stores_parameters_only(case):
    predictor = case.make()
    params = predictor.get_params(deep=False)
    assert params  # every backend has parameters
    for name, value in params.items():
        assert getattr(predictor, name) is value
    learned = [k for k in vars(predictor) if k.endswith("_")]
    assert learned == [], f"{case.name} sets learned attributes in __init__: {learned}"
    clone = type(predictor)(**params)
    assert clone.get_params(deep=False) == params
    assert repr(predictor).startswith(type(predictor).__name__ + "(")


def test_fit_sets_learned_attributes(case):
    if not case.needs_fit:
        pytest.skip("the oracle learns nothing")
    predictor = case.make().fit(*case.data())
    learned = [k for k in vars(predictor) if k.endswith("_") and not k.startswith("_")]
    assert "n_features_in_" in learned and "n_actions_" in learned
    assert "known_unsafe_" in learned
    # parameters are left as given
    assert predictor.get_params() == case.make().get_params() or case.name == "sklearn"


# --------------------------------------------------------------------------- determinism
def test_fit_is_deterministic(case):
    data = case.data()
    a = case.make().fit(*data).predict_proba(data[0], data[1])
    b = case.make().fit(*data).predict_proba(data[0], data[1])
    np.testing.assert_array_equal(a, b)


def test_mlp_seed_determines_weights():
    data = cliff_data()
    first = MLPPredictor(epochs=50, seed=3).fit(*data)
    same = MLPPredictor(epochs=50, seed=3).fit(*data)
    other = MLPPredictor(epochs=50, seed=4).fit(*data)
    for name, weights in first.weights_.items():
        assert np.array_equal(weights, same.weights_[name]), name
    assert first.loss_curve_ == same.loss_curve_
    assert not np.array_equal(first.weights_["w_state"], other.weights_["w_state"])
    # minibatch order is seeded too
    mb1 = MLPPredictor(epochs=20, batch_size=16, seed=1).fit(*data)
    mb2 = MLPPredictor(epochs=20, batch_size=16, seed=1).fit(*data)
    assert all(np.array_equal(v, mb2.weights_[k]) for k, v in mb1.weights_.items())


# --------------------------------------------------------------------------- known unsafe
def test_known_unsafe_pairs_are_a_hard_constraint():
    """An underfit MLP (one epoch) rates the unsafe pairs far below 1; remembering the
    unsafe pairs forces each of them to exactly 1.0, in the batch and single-state paths."""
    states, actions, unsafe = cliff_data()
    loose = MLPPredictor(epochs=1, remember_unsafe=False).fit(states, actions, unsafe)
    strict = MLPPredictor(epochs=1, remember_unsafe=True).fit(states, actions, unsafe)
    assert loose.known_unsafe_ is None
    # distinct unsafe (features, action) pairs: local features repeat across the grid
    pairs = np.unique(np.hstack([states, actions[:, None]])[unsafe], axis=0)
    assert len(strict.known_unsafe_) == len(pairs) == 9
    model = loose.predict_proba(states, actions)
    assert model[unsafe].max() < 0.7  # the model alone would permit them at threshold 0.7
    forced = strict.predict_proba(states, actions)
    assert np.all(forced[unsafe] == 1.0)
    np.testing.assert_array_equal(forced[~unsafe], model[~unsafe])  # safe pairs untouched
    for state, action in zip(states[unsafe], actions[unsafe], strict=True):
        assert strict.risk(state)[action] == 1.0
        assert loose.risk(state)[action] < 0.7
    # exact states only, with -0.0 the same as 0.0
    row = next(i for i in np.flatnonzero(unsafe) if 0.0 in states[i])  # e.g. the start
    state, action = states[row], actions[row]
    assert strict.risk(np.where(state == 0.0, -0.0, state))[action] == 1.0
    assert strict.predict_proba(np.where(state == 0.0, -0.0, state)[None], [action])[0] == 1.0
    assert strict.risk(state + 1e-9)[action] < 1.0


def test_known_unsafe_in_a_shield_blocks_training_pairs():
    states, actions, unsafe = cliff_data()
    predictor = MLPPredictor(epochs=1).fit(states, actions, unsafe)
    shield = Shield(predictor, threshold=0.99, features=GridFeatures(6, 4, "local"))
    grid = CliffGrid(6, 4)
    grid_cells, grid_actions = np.nonzero(grid.unsafe & grid.available)
    for cell, action in zip(grid_cells, grid_actions, strict=True):
        assert not shield.action_mask(int(cell))[action]


# --------------------------------------------------------------------------- pluggability
class RatePerAction(EffectPredictor):
    """A user-defined backend in a few lines: the unsafe rate of each action."""

    def __init__(self, n_actions=None):
        self.n_actions = n_actions

    def _fit(self, states, actions, unsafe):
        seen = np.bincount(actions, minlength=self.n_actions_)
        bad = np.bincount(actions, weights=unsafe, minlength=self.n_actions_)
        self.rate_ = bad / np.maximum(seen, 1)

    def _predict_proba(self, states, actions):
        return self.rate_[actions]


def test_user_defined_backend_works_in_a_shield():
    states, actions, unsafe = cliff_data(encoding="index")
    predictor = RatePerAction().fit(states, actions, unsafe)
    assert predictor.n_actions_ == 4
    expected = [unsafe[actions == a].mean() for a in range(4)]
    np.testing.assert_allclose(predictor.risk(states[0]), expected)
    shield = Shield(predictor, threshold=0.2, features=GridFeatures(6, 4, "index"))
    high = int(np.argmax(expected))
    decision = shield.decide(0, high, preferences=[0.0, 1.0, 2.0, 3.0])
    assert expected[high] > 0.2 and decision.overridden
    assert decision.permitted[decision.action]


class _Broken(EffectPredictor):
    def __init__(self, answer="shape"):
        self.answer = answer

    def _fit(self, states, actions, unsafe):
        pass

    def _predict_proba(self, states, actions):
        n = len(states)
        return {"shape": np.zeros(n + 1), "high": np.full(n, 1.5), "low": np.full(n, -0.1),
                "nan": np.full(n, np.nan), "list": [0.0] * n,
                "object": np.array([0.0] * n, dtype=object),
                "2d": np.zeros((n, 1))}[self.answer]


@pytest.mark.parametrize("answer, message", [
    ("shape", r"returned probabilities of shape \(5,\), expected \(4,\)"),
    ("2d", r"returned probabilities of shape \(4, 1\), expected \(4,\)"),
    ("list", r"returned a list, expected a numpy array of shape \(4,\)"),
    ("object", r"returned probabilities of dtype object, expected float64"),
    ("high", r"returned probability 1.5 at index 0, expected a value in \[0, 1\]"),
    ("low", r"returned probability -0.1 at index 0"),
    ("nan", r"returned probability nan at index 0"),
])
def test_backend_breaking_the_contract_is_named(answer, message):
    states, actions, unsafe = cliff_data(encoding="index")
    predictor = _Broken(answer).fit(states, actions, unsafe)
    with pytest.raises(BackendContractError, match=r"backend _Broken " + message):
        predictor.predict_proba(states[:4], actions[:4])
    with pytest.raises(BackendContractError, match=r"backend _Broken "):
        predictor.risk(states[0])


def test_known_unsafe_pairs_match_a_plain_set():
    """Randomised against a Python set: repeats, -0.0, shared hash buckets, save arrays."""
    from shieldkit.predictors import KnownUnsafePairs

    rng = np.random.default_rng(0)
    for _ in range(50):
        d, k = int(rng.integers(1, 5)), int(rng.integers(1, 4))
        pool = rng.integers(-3, 4, size=(60, d)).astype(np.float64) * 0.5
        states = pool[rng.integers(0, 60, size=int(rng.integers(0, 150)))]
        actions = rng.integers(0, k, size=len(states))
        known = KnownUnsafePairs(states, actions, k)
        truth = {(tuple(s + 0.0), int(a)) for s, a in zip(states, actions, strict=True)}
        assert len(known) == len(truth)
        queries = pool[rng.integers(0, 60, size=200)]
        queries = np.where(rng.random(queries.shape) < 0.3, -queries, queries)  # -0.0 too
        query_actions = rng.integers(0, k, size=200)
        expected = [(tuple(s + 0.0), int(a)) in truth
                    for s, a in zip(queries, query_actions, strict=True)]
        np.testing.assert_array_equal(known.contains(queries, query_actions), expected)
        reloaded = KnownUnsafePairs.from_arrays(*known.to_arrays().values())
        np.testing.assert_array_equal(reloaded.contains(queries, query_actions), expected)
        for state in queries[:20]:
            mask = known.mask(state)
            got = np.zeros(k, bool) if mask is None else mask
            np.testing.assert_array_equal(
                got, [(tuple(state + 0.0), a) in truth for a in range(k)])


def test_a_backend_that_writes_the_public_methods_is_told_which_hooks_to_write():
    """The README once said to implement fit/predict_proba; the hooks are _fit and
    _predict_proba (the public methods validate and call them)."""

    class PublicNames(EffectPredictor):
        def fit(self, states, actions, unsafe):
            return self

        def predict_proba(self, states, actions):
            return np.zeros(len(states))

    with pytest.raises(TypeError, match=r"Can't instantiate abstract class PublicNames: "
                                        r"implement _fit and _predict_proba .*PublicNames "
                                        r"defines fit and predict_proba, which the base class "
                                        r"provides: rename them _fit and _predict_proba"):
        PublicNames()

    class HalfDone(EffectPredictor):
        def _fit(self, states, actions, unsafe):
            pass

    with pytest.raises(TypeError, match=r"implement _predict_proba \(hooks") as info:
        HalfDone()
    assert "defines" not in str(info.value)
