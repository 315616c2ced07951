"""Shared fixtures for the gating micro-benchmarks.

Every benchmark calls ``tests.benchmarks.constants.measure``, which sets the
pytest-benchmark group (rows of one group are compared with each other) and marks the
group's baseline, so the report written by ``python -m tests.benchmarks.report`` can divide
each median by the baseline measured in the same run. Under ``--benchmark-disable`` (the
default in pyproject, how CI runs them) every benchmarked function runs once, as a plain
test.

Data: the learned predictors are fitted on the paper's controlled Cliff Walking grid
(6x4, every available (cell, action) pair of a non-cliff, non-goal cell, labelled by the
grid's exact transition table) and queried on the full 12x4 grid, as in the paper. The
lookup table is fitted on the full grid's pairs (a table does not generalise).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from shieldkit import LookupTablePredictor, MLPPredictor, OraclePredictor, SklearnPredictor
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.features import FeatureMap
from tests.benchmarks.constants import BATCH_SIZES, HEIGHT, WIDTH


def _pairs(grid: CliffGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every available (cell, action) of the cells an agent can stand in, and its label."""
    cells, actions = np.nonzero(grid.available)
    standable = np.array([not grid.is_cliff(c) and c != grid.goal for c in cells])
    cells, actions = cells[standable], actions[standable]
    return cells, actions, grid.unsafe[cells, actions]


@dataclass
class Backend:
    """A fitted predictor with the feature map that turns a 12x4 cell into its state."""

    name: str
    predictor: Any
    features: FeatureMap

    def state(self, cell: int) -> np.ndarray:
        return self.features(cell)


@pytest.fixture(scope="session")
def grid() -> CliffGrid:
    return CliffGrid(WIDTH, HEIGHT, "blocked")


@pytest.fixture(scope="session")
def mlp_kernel() -> str:
    """The MLP's single-state path, chosen (numba compiled) before anything is timed."""
    from shieldkit.predictors.mlp import inference_kernel

    return inference_kernel()


@pytest.fixture(scope="session")
def backends(grid, mlp_kernel) -> dict[str, Backend]:
    """The five backends, fitted once per session (the two MLPs take about 2 s); each
    MLP has answered one single-state query (numba's compilation is not timed)."""
    from sklearn.linear_model import LogisticRegression

    small = CliffGrid(6, 4, "blocked")
    cells6, actions6, unsafe6 = _pairs(small)
    cells12, actions12, unsafe12 = _pairs(grid)
    out = {}
    for encoding in ("local", "absolute"):
        fit_features = GridFeatures(6, 4, encoding)
        mlp = MLPPredictor(hidden=190, n_actions=4).fit(
            fit_features.transform(cells6), actions6, unsafe6)
        out[f"mlp-{encoding}"] = Backend(f"mlp-{encoding}", mlp,
                                         GridFeatures(WIDTH, HEIGHT, encoding))
    index = GridFeatures(WIDTH, HEIGHT, "index")
    table = LookupTablePredictor(n_actions=4).fit(index.transform(cells12), actions12,
                                                  unsafe12)
    out["table"] = Backend("table", table, index)
    out["oracle"] = Backend("oracle", OraclePredictor(CliffWalkingModel(WIDTH, HEIGHT)), index)
    local6 = GridFeatures(6, 4, "local")
    logreg = SklearnPredictor(LogisticRegression(max_iter=1000), n_actions=4).fit(
        local6.transform(cells6), actions6, unsafe6)
    out["sklearn-logreg"] = Backend("sklearn-logreg", logreg,
                                    GridFeatures(WIDTH, HEIGHT, "local"))
    for backend in out.values():
        backend.predictor.risk_unchecked(backend.state(0))
    return out


@pytest.fixture(scope="session")
def batch_cells(grid) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """(cells, actions) of each batch size: uniform over standable cells, seeded."""
    rng = np.random.default_rng(12345)
    standable = np.array([c for c in range(grid.n_cells)
                          if not grid.is_cliff(c) and c != grid.goal])
    return {n: (rng.choice(standable, n), rng.integers(0, 4, n)) for n in BATCH_SIZES}


@pytest.fixture(scope="session")
def gate_dict(grid) -> dict[int, tuple[bool, ...]]:
    """The dict-lookup baseline gate: cell -> permitted flags of the 4 actions."""
    return {c: tuple(not u for u in row) for c, row in enumerate(grid.unsafe.tolist())}
