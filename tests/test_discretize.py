"""Tests of the BOXES discretiser."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shieldkit.discretize import Boxes
from shieldkit.errors import InvalidInputError

finite = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)


def test_paper_preset_has_720_cells():
    boxes = Boxes.paper_cartpole()
    assert boxes.n_cells == 720
    assert boxes.bins.tolist() == [1, 1, 90, 8]
    assert boxes.wrap.tolist() == [False, False, True, False]


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 20), st.just(4)), elements=finite))
def test_cell_and_cells_agree(states):
    boxes = Boxes.paper_cartpole()
    batch = boxes.cells(states)
    assert batch.dtype == np.int64
    assert batch.tolist() == [boxes.cell(s) for s in states]
    assert ((batch >= 0) & (batch < boxes.n_cells)).all()


def test_row_major_order():
    boxes = Boxes([0.0, 0.0, 0.0], [2.0, 3.0, 4.0], [2, 3, 4])
    for i in range(2):
        for j in range(3):
            for k in range(4):
                assert boxes.cell([i + 0.5, j + 0.5, k + 0.5]) == (i * 3 + j) * 4 + k
    grid = np.stack(np.meshgrid(*[np.arange(n) + 0.5 for n in (2, 3, 4)], indexing="ij"), -1)
    assert boxes.cells(grid.reshape(-1, 3)).tolist() == list(range(24))


def test_clipping_into_edge_bins():
    boxes = Boxes([-1.0], [1.0], [4])
    assert boxes.cell([-100.0]) == 0
    assert boxes.cell([100.0]) == 3
    assert boxes.cell([math.inf]) == 3
    assert boxes.cell([-math.inf]) == 0
    assert boxes.cell([1.0]) == 3
    assert boxes.cells([[-100.0], [100.0], [math.inf]]).tolist() == [0, 3, 3]


def test_wrapping_is_periodic():
    boxes = Boxes([-math.pi], [math.pi], [90], wrap=[True])
    for theta in (-3.0, -0.3, 0.0, 0.1, 2.9):
        expected = boxes.cell([theta])
        assert boxes.cell([theta + 2 * math.pi]) == expected
        assert boxes.cell([theta - 4 * math.pi]) == expected
    # pi itself is -pi after wrapping: the first bin, not the last.
    assert boxes.cell([math.pi]) == 0
    assert boxes.cells([[math.pi], [-math.pi]]).tolist() == [0, 0]


def test_edges():
    boxes = Boxes([0.0, -4.0], [1.0, 4.0], [1, 8])
    edges = boxes.edges
    assert [len(e) for e in edges] == [2, 9]
    np.testing.assert_allclose(edges[1], np.arange(-4.0, 4.01, 1.0))


def test_config_round_trip_through_json():
    boxes = Boxes.paper_cartpole()
    config = json.loads(json.dumps(boxes.to_config()))
    assert Boxes.from_config(config) == boxes
    assert Boxes.from_config(config) != Boxes([0.0], [1.0], [2])
    assert "bins=[1, 1, 90, 8]" in repr(boxes)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"low": [0.0, 0.0], "high": [1.0], "bins": [1, 1]}, "high has shape"),
        ({"low": [0.0], "high": [1.0], "bins": [1, 2]}, "bins has shape"),
        ({"low": [1.0], "high": [1.0], "bins": [1]}, r"low\[0\] == 1.0"),
        ({"low": [0.0], "high": [math.inf], "bins": [1]}, "must be finite"),
        ({"low": [0.0], "high": [1.0], "bins": [0]}, r"bins\[0\] == 0"),
        ({"low": [0.0], "high": [1.0], "bins": [1.5]}, r"bins\[0\] == 1.5"),
        ({"low": [0.0], "high": [1.0], "bins": [2], "wrap": [1]}, r"wrap\[0\] == 1"),
        ({"low": [], "high": [], "bins": []}, "low has shape"),
    ],
)
def test_invalid_construction(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        Boxes(**kwargs)


def test_invalid_states():
    boxes = Boxes.paper_cartpole()
    with pytest.raises(InvalidInputError, match="state has length 3"):
        boxes.cell([0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="NaN"):
        boxes.cell([0.0, 0.0, math.nan, 0.0])
    with pytest.raises(InvalidInputError, match=r"states has shape \(4,\)"):
        boxes.cells(np.zeros(4))
    with pytest.raises(InvalidInputError, match="NaN"):
        boxes.cells(np.full((2, 4), math.nan))
    with pytest.raises(InvalidInputError, match="lacks"):
        Boxes.from_config({"low": [0.0]})
