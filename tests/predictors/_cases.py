"""Shared data and backend cases for the predictor tests (the fixtures are in test_contract.py).

The data are every available (cell, action) pair of the 6x4 controlled Cliff Walking grid
(walls "blocked": 76 pairs, 12 of them unsafe), as cell indices (for the oracle and the
lookup table without a discretiser) or as the "local" encoding (4 features).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from sklearn.linear_model import LogisticRegression

from shieldkit.envs import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.predictors import (
    EffectPredictor,
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
    SklearnPredictor,
)

#: Small but exact enough: Adam separates the 6x4 data after about 300 epochs.
FAST_EPOCHS = 300


def cliff_data(width: int = 6, height: int = 4, encoding: str = "local",
               walls: str = "blocked") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(states, actions, unsafe) for every available (cell, action) of a grid."""
    grid = CliffGrid(width, height, walls)
    cells, actions = np.nonzero(grid.available)
    states = GridFeatures(width, height, encoding).transform(cells)
    return states, actions.astype(np.int64), grid.unsafe[cells, actions]


def local_cell(state: np.ndarray) -> int:
    """A plain callable discretiser for the "local" encoding (values 0..2, base 3)."""
    return int(state[0] * 27 + state[1] * 9 + state[2] * 3 + state[3])


@dataclass(frozen=True)
class Case:
    """One backend of the shared contract."""

    name: str
    make: Callable[[], EffectPredictor]
    encoding: str
    needs_fit: bool = True
    risk_atol: float = 0.0  # risk(state) against predict_proba on the same rows

    def data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return cliff_data(encoding=self.encoding)

    def fitted(self) -> EffectPredictor:
        predictor = self.make()
        if self.needs_fit:
            predictor.fit(*self.data())
        return predictor


CASES = [
    # The MLP's batches run in float32, single states in float64 (documented).
    Case("mlp", lambda: MLPPredictor(epochs=FAST_EPOCHS), "local", risk_atol=1e-5),
    Case("table-index", lambda: LookupTablePredictor(), "index"),
    Case("table-callable", lambda: LookupTablePredictor(discretizer=local_cell), "local"),
    Case("oracle", lambda: OraclePredictor(CliffWalkingModel(6, 4)), "index", needs_fit=False),
    Case("sklearn", lambda: SklearnPredictor(LogisticRegression()), "local", risk_atol=1e-12),
]
