"""Files saved by shieldkit 0.1.0 load in this version and answer as they did then.

``tests/data/v0_1_0`` holds predictors and shields saved by 0.1.0 (``make_files.py`` made
them, at commit 7cc89e7) and ``expected.json`` their recorded answers: every risk must be
the same (the lookup table and the oracles to the bit; the MLP within the forward-error
bound of its float32 batch path, ``tests/_support/float_error.py``, since BLAS sums in an
order that depends on the CPU and the thread count), and every decision the same where
the risks are further from the threshold than that bound (all of them, checked). One
documented change: the random fallback draws differently since 0.2 (a buffered uniform
draw instead of ``Generator.integers``), so its decisions are checked for validity.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shieldkit import load_predictor, load_shield
from shieldkit.predictors import MLPPredictor
from tests._support.float_error import FLOAT32, FLOAT64, risk_error

DATA = Path(__file__).parent / "data" / "v0_1_0"
EXPECTED = json.loads((DATA / "expected.json").read_text())
PREDICTORS = sorted(name for name in EXPECTED if name.startswith("predictor_"))
SHIELDS = sorted(name for name in EXPECTED if name.startswith("shield_"))


def _single_state_error(predictor, state):
    """0 for the table and oracle backends (exact), the float64 forward-error bound of
    the network for the MLP (recorded by 0.1.0 in float64 too: twice the bound)."""
    if not isinstance(predictor, MLPPredictor):
        return 0.0
    actions = np.arange(predictor.n_actions_)
    states = np.tile(np.asarray(state, dtype=np.float64), (len(actions), 1))
    return 2 * risk_error(predictor, states, actions, FLOAT64)


def _rounding_error(shield, obs):
    """How far a precomputed shield's risks may be from another machine's: twice the
    float32 bound for an MLP (its table is built by float32 batches), 0 otherwise."""
    predictor = shield.predictor
    if not isinstance(predictor, MLPPredictor):
        return np.zeros(shield.n_actions)
    state = np.asarray(shield.features.transform(np.atleast_1d(obs)), dtype=np.float64)
    actions = np.arange(shield.n_actions)
    states = np.tile(state.reshape(1, -1), (len(actions), 1))
    unit = FLOAT32 if shield.is_precomputed else FLOAT64
    return 2 * risk_error(predictor, states, actions, unit)


@pytest.mark.parametrize("name", PREDICTORS)
def test_predictor_files_answer_as_recorded(name):
    predictor = load_predictor(DATA / name)
    expected = EXPECTED[name]
    for query, risk in zip(expected["queries"], expected["risk"], strict=True):
        query = np.asarray(query)
        error = np.abs(predictor.risk(query) - np.asarray(risk))
        assert np.all(error <= _single_state_error(predictor, query)), (name, query, error)


@pytest.mark.parametrize("name", SHIELDS)
def test_shield_files_decide_as_recorded(name):
    shield = load_shield(DATA / name)
    expected = EXPECTED[name]
    assert shield.threshold == expected["threshold"]
    finite = shield.features.n_observations is not None
    observations = [o if finite else np.asarray(o) for o in expected["observations"]]
    for obs, risk in zip(observations, expected["risk"], strict=True):
        got, risk = shield.risk(obs), np.asarray(risk)
        tolerance = _rounding_error(shield, obs)
        assert np.all(np.abs(got - risk) <= tolerance), (name, obs, got - risk, tolerance)
        # a decision could differ only where a risk is within that error of the threshold
        if np.any(tolerance):
            assert np.all(np.abs(risk - shield.threshold) > tolerance), (name, obs)
    decisions = iter(expected["decisions"])
    random_fallback = shield.fallback.name == "random"
    for obs in observations:
        mask = shield.action_mask(obs)
        for action in range(shield.n_actions):
            decision = shield.decide(obs, action, preferences=expected["preferences"])
            recorded = next(decisions)
            if random_fallback:
                assert decision.no_safe_action or mask[decision.action]
                assert decision.overridden == (not mask[action] and decision.action != action)
            else:
                assert [decision.action, decision.overridden,
                        decision.no_safe_action] == recorded, (name, obs, action)


def test_every_saved_file_is_checked():
    files = {p.name for p in DATA.glob("*.npz")}
    assert files == set(PREDICTORS) | set(SHIELDS)
