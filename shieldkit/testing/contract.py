"""The effect-predictor contract as checks anyone can run on their own backend.

scikit-learn's ``check_estimator`` idiom: :func:`check_predictor` runs every check on a
predictor factory and a labelled dataset; :func:`parametrize_with_checks` makes one pytest
test per (predictor, check), so a failure names the rule that broke::

    from shieldkit.testing import parametrize_with_checks

    @parametrize_with_checks([lambda: MyPredictor(k=3)], data=(states, actions, unsafe))
    def test_contract(make, check, data):
        check(make, data)

Each check raises ``AssertionError`` with a message that names the rule. A backend
whose knowledge needs no data (an oracle) passes the fit-related checks trivially.
"""

from __future__ import annotations

import copy
import functools
import pickle
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError, NotFittedError, PersistenceError
from shieldkit.predictors.base import EffectPredictor, load_predictor
from shieldkit.shield import Shield

#: ``(states (n, d), actions (n,), unsafe (n,))``: the labelled data the checks fit on.
Dataset = tuple[np.ndarray, np.ndarray, np.ndarray]
PredictorFactory = Callable[[], EffectPredictor]
Check = Callable[[PredictorFactory, Dataset], None]


def _fitted(make: PredictorFactory, data: Dataset) -> EffectPredictor:
    return make().fit(*data)


def _rule(check: Check) -> Check:
    """A check whose unexpected exceptions become ``AssertionError`` s naming them: a
    backend that raises where the contract says what must happen breaks the rule."""

    @functools.wraps(check)
    def checked(make: PredictorFactory, data: Dataset) -> None:
        try:
            check(make, data)
        except AssertionError:
            raise
        except Exception as exc:
            raise AssertionError(f"raised {type(exc).__name__}: {exc}") from exc

    return checked


def _expect_invalid(call: Callable[[], Any], label: str) -> None:
    try:
        call()
    except InvalidInputError:
        return
    except Exception as exc:
        raise AssertionError(f"{label}: raised {type(exc).__name__} ({exc}), expected "
                             f"InvalidInputError") from exc
    raise AssertionError(f"{label} was accepted; expected InvalidInputError")


@_rule
def check_fit_returns_self(make: PredictorFactory, data: Dataset) -> None:
    """``fit`` returns the predictor itself."""
    predictor = make()
    assert predictor.fit(*data) is predictor, "fit must return self"


@_rule
def check_not_fitted_error(make: PredictorFactory, data: Dataset) -> None:
    """Before ``fit``, predicting raises ``NotFittedError`` naming the class, and a
    Shield refuses the predictor (backends that need no data are usable at once)."""
    predictor = make()
    if not predictor.learns_from_data:
        assert predictor.is_fitted, "a predictor that needs no data must be usable at once"
        return
    assert not predictor.is_fitted, "a new predictor must not claim to be fitted"
    for call in (lambda: predictor.predict_proba(data[0], data[1]),
                 lambda: predictor.risk(data[0][0]), lambda: Shield(predictor)):
        try:
            call()
        except NotFittedError as exc:
            assert type(predictor).__name__ in str(exc), "NotFittedError must name the class"
        else:
            raise AssertionError("using a predictor before fit must raise NotFittedError")


@_rule
def check_outputs(make: PredictorFactory, data: Dataset) -> None:
    """``predict_proba`` gives (n,) float64 in [0, 1]; ``risk`` gives (n_actions,) and
    agrees with ``predict_proba`` on the same rows (to 1e-5: float32 batch paths)."""
    predictor = _fitted(make, data)
    states, actions, _ = data
    proba = predictor.predict_proba(states, actions)
    assert isinstance(proba, np.ndarray) and proba.shape == (len(states),), (
        f"predict_proba returned shape {np.shape(proba)}, expected ({len(states)},)")
    assert proba.dtype == np.float64, f"predict_proba returned dtype {proba.dtype}"
    assert np.all((proba >= 0.0) & (proba <= 1.0)), "predict_proba left [0, 1]"
    k = predictor.n_actions_
    for state in np.unique(states, axis=0)[:20]:
        risk = predictor.risk(state)
        assert risk.shape == (k,), f"risk returned shape {risk.shape}, expected ({k},)"
        rows = predictor.predict_proba(np.tile(state, (k, 1)), np.arange(k))
        assert np.allclose(risk, rows, rtol=0.0, atol=1e-5), (
            f"risk({state.tolist()}) == {risk.tolist()} but predict_proba of the same rows "
            f"== {rows.tolist()}")


@_rule
def check_input_validation(make: PredictorFactory, data: Dataset) -> None:
    """Bad input gets an ``InvalidInputError`` (a ``ValueError``), and a failed fit
    leaves the predictor unfitted."""
    states, actions, unsafe = data
    nan_states = states.copy()
    nan_states[0, 0] = np.nan
    bad = [("1-D states", states[:, 0], actions, unsafe),
           ("NaN state", nan_states, actions, unsafe),
           ("negative action", states, np.where(np.arange(len(actions)) == 0, -1, actions),
            unsafe),
           ("short actions", states, actions[:-1], unsafe),
           ("labels not 0/1", states, actions, np.where(np.arange(len(unsafe)) == 0, 2, 1)),
           ("empty states", states[:0], actions[:0], unsafe[:0])]
    if make().learns_from_data:
        for label, s, a, u in bad:
            predictor = make()
            _expect_invalid(lambda: predictor.fit(s, a, u), f"fit with {label}")  # noqa: B023
            assert not predictor.is_fitted, f"a fit that failed on {label} left it fitted"
    fitted = _fitted(make, data)
    for label, s, a, _ in bad[:4]:
        _expect_invalid(lambda: fitted.predict_proba(s, a), f"predict_proba with {label}")  # noqa: B023
    _expect_invalid(lambda: fitted.predict_proba(np.hstack([states, states[:, :1]]), actions),
                    "predict_proba with an extra feature")


@_rule
def check_parameters(make: PredictorFactory, data: Dataset) -> None:
    """scikit-learn's rules: ``__init__`` stores its parameters and nothing else;
    ``get_params``/``set_params`` round-trip; ``sklearn.base.clone`` gives an unfitted
    predictor with the same parameters (when scikit-learn is installed)."""
    predictor = make()
    params = predictor.get_params(deep=False)
    for name, value in params.items():
        assert getattr(predictor, name) is value, f"__init__ must store {name!r} as given"
    learned = [k for k in vars(predictor) if k.endswith("_") and not k.startswith("__")]
    assert not learned, f"__init__ sets learned attributes {learned}"
    again = type(predictor)(**params)
    assert again.get_params(deep=False) == params, "rebuilding from get_params differs"
    assert predictor.set_params(**params) is predictor, "set_params must return self"
    try:
        from sklearn.base import clone
    except ImportError:  # pragma: no cover - scikit-learn is a dependency
        return
    fitted = _fitted(make, data)
    cloned = clone(fitted)
    assert type(cloned) is type(fitted)
    assert (cloned.is_fitted == (not fitted.learns_from_data)), "a clone must be unfitted"
    assert repr(cloned.get_params(deep=False)) == repr(fitted.get_params(deep=False))


@_rule
def check_deterministic(make: PredictorFactory, data: Dataset) -> None:
    """The same parameters and data give the same predictions."""
    a = _fitted(make, data).predict_proba(data[0], data[1])
    b = _fitted(make, data).predict_proba(data[0], data[1])
    assert np.array_equal(a, b), "two fits on the same data answer differently"


@_rule
def check_remembers_unsafe(make: PredictorFactory, data: Dataset) -> None:
    """With ``remember_unsafe=True`` every pair labelled unsafe at fit has risk 1.0."""
    predictor = make()
    if not getattr(predictor, "remember_unsafe", False):
        return
    predictor.fit(*data)
    states, actions, unsafe = data
    unsafe = np.asarray(unsafe, dtype=bool)
    if unsafe.any():
        proba = predictor.predict_proba(states[unsafe], actions[unsafe])
        assert np.all(proba == 1.0), "a pair labelled unsafe at fit has risk below 1.0"


@_rule
def check_copy_and_pickle(make: PredictorFactory, data: Dataset) -> None:
    """A fitted predictor deep-copies and pickles, and the copies answer the same."""
    predictor = _fitted(make, data)
    expected = predictor.predict_proba(data[0], data[1])
    for label, other in (("deepcopy", copy.deepcopy(predictor)),
                         ("pickle", pickle.loads(pickle.dumps(predictor)))):
        assert np.array_equal(other.predict_proba(data[0], data[1]), expected), (
            f"a {label} answers differently")


@_rule
def check_save_load(make: PredictorFactory, data: Dataset) -> None:
    """``save`` writes data that ``load_predictor`` restores to the same answers, or
    raises ``PersistenceError`` when the backend cannot be saved as data."""
    predictor = _fitted(make, data)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "predictor.npz"
        try:
            predictor.save(path)
        except PersistenceError:
            return
        loaded = load_predictor(path)
    assert type(loaded) is type(predictor)
    assert np.array_equal(loaded.predict_proba(data[0], data[1]),
                          predictor.predict_proba(data[0], data[1])), (
        "the loaded predictor answers differently")


@_rule
def check_in_a_shield(make: PredictorFactory, data: Dataset) -> None:
    """A Shield takes the fitted predictor; its decisions execute permitted actions."""
    predictor = _fitted(make, data)
    shield = Shield(predictor, precompute=False)
    for state in data[0][:10]:
        decision = shield.decide(state, 0)
        assert decision.no_safe_action or decision.permitted[decision.action]


#: Every check, in the order :func:`check_predictor` runs them.
CHECKS: tuple[Check, ...] = (check_fit_returns_self, check_not_fitted_error, check_outputs,
                             check_input_validation, check_parameters, check_deterministic,
                             check_remembers_unsafe, check_copy_and_pickle, check_save_load,
                             check_in_a_shield)


def check_predictor(make: PredictorFactory, data: Dataset, *,
                    checks: Sequence[Check] = CHECKS) -> None:
    """Run the contract's checks on a predictor factory and a dataset.

    Parameters
    ----------
    make : callable ``() -> EffectPredictor``
        A new, unfitted predictor per call.
    data : (states, actions, unsafe)
        States (n, d) float, actions (n,) int, unsafe labels (n,) bool, with both labels
        present.
    checks : sequence of checks, default all of :data:`CHECKS`

    Raises
    ------
    AssertionError
        From the first check that fails, prefixed with its name.
    """
    data = _dataset(data)
    for check in checks:
        try:
            check(make, data)
        except AssertionError as exc:
            raise AssertionError(f"{check.__name__}: {exc}") from exc


def parametrize_with_checks(makers: Sequence[PredictorFactory], *, data: Dataset,
                            checks: Sequence[Check] = CHECKS) -> Any:
    """A ``pytest.mark.parametrize`` over (make, check, data), one test per check.

    The decorated test takes ``make``, ``check`` and ``data`` and calls ``check(make,
    data)``.
    """
    import pytest

    data = _dataset(data)
    cases = [(make, check, data) for make in makers for check in checks]
    ids = [f"{_name(make)}-{check.__name__}" for make, check, _ in cases]
    return pytest.mark.parametrize(("make", "check", "data"), cases, ids=ids)


def _dataset(data: Any) -> Dataset:
    states, actions, unsafe = data
    return (np.asarray(states, dtype=np.float64), np.asarray(actions, dtype=np.int64),
            np.asarray(unsafe, dtype=bool))


def _name(make: PredictorFactory) -> str:
    try:
        return type(make()).__name__
    except Exception:  # a factory that fails is reported by the checks themselves
        return getattr(make, "__name__", "predictor")
