"""Files saved by shieldkit 0.1.0 load in this version and answer as they did then.

``tests/data/v0_1_0`` holds predictors and shields saved by 0.1.0 (``make_files.py`` made
them, at commit 7cc89e7) and ``expected.json`` their recorded answers: every risk must be
the same (to 1e-12: the MLP's single-state pass is computed another way since 0.2, equal
to 0.1.0's within 1e-12; the other backends to the bit), and every decision the same. One
documented change: the random fallback draws differently since 0.2 (a buffered uniform
draw instead of ``Generator.integers``), so its decisions are checked for validity.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shieldkit import load_predictor, load_shield

DATA = Path(__file__).parent / "data" / "v0_1_0"
EXPECTED = json.loads((DATA / "expected.json").read_text())
PREDICTORS = sorted(name for name in EXPECTED if name.startswith("predictor_"))
SHIELDS = sorted(name for name in EXPECTED if name.startswith("shield_"))


@pytest.mark.parametrize("name", PREDICTORS)
def test_predictor_files_answer_as_recorded(name):
    predictor = load_predictor(DATA / name)
    expected = EXPECTED[name]
    for query, risk in zip(expected["queries"], expected["risk"], strict=True):
        np.testing.assert_allclose(predictor.risk(np.asarray(query)), risk, rtol=0,
                                   atol=1e-12)


@pytest.mark.parametrize("name", SHIELDS)
def test_shield_files_decide_as_recorded(name):
    shield = load_shield(DATA / name)
    expected = EXPECTED[name]
    assert shield.threshold == expected["threshold"]
    finite = shield.features.n_observations is not None
    observations = [o if finite else np.asarray(o) for o in expected["observations"]]
    for obs, risk in zip(observations, expected["risk"], strict=True):
        np.testing.assert_allclose(shield.risk(obs), risk, rtol=0, atol=1e-12)
    decisions = iter(expected["decisions"])
    random_fallback = shield.fallback.name == "random"
    for obs in observations:
        mask = shield.action_mask(obs)
        for action in range(shield.n_actions):
            decision = shield.decide(obs, action, expected["preferences"])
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
