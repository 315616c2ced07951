"""Fixtures of the predictor tests: one parametrised ``case`` per backend."""

from __future__ import annotations

import pytest
from _cases import CASES, Case

from shieldkit.predictors import EffectPredictor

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
