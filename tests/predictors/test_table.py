"""LookupTablePredictor: frequencies, the unknown-pair policy, discretisers."""

from __future__ import annotations

import numpy as np
import pytest
from _cases import cliff_data, local_cell

from shieldkit.errors import InvalidInputError
from shieldkit.predictors import LookupTablePredictor


def _hand_data():
    # cell 0: action 1 three times (one unsafe), action 0 once (safe); cell 5: action 2 unsafe
    states = np.array([[0], [0], [0], [0], [5], [5]], dtype=np.float64)
    actions = np.array([1, 1, 1, 0, 2, 2])
    unsafe = np.array([0, 1, 0, 0, 1, 1])
    return states, actions, unsafe


def test_frequencies_and_counts():
    predictor = LookupTablePredictor(n_actions=4, remember_unsafe=False).fit(*_hand_data())
    assert predictor.cell_ids_.tolist() == [0, 5]
    assert predictor.counts_.tolist() == [[1, 3, 0, 0], [0, 0, 2, 0]]
    assert predictor.unsafe_counts_.tolist() == [[0, 1, 0, 0], [0, 0, 2, 0]]
    np.testing.assert_array_equal(predictor.risk([0]), [0.0, 1 / 3, 1.0, 1.0])
    np.testing.assert_array_equal(predictor.risk([5]), [1.0, 1.0, 1.0, 1.0])
    np.testing.assert_array_equal(predictor.predict_proba([[0], [0], [5]], [1, 0, 2]),
                                  [1 / 3, 0.0, 1.0])


def test_unknown_unsafe_fails_closed():
    predictor = LookupTablePredictor(n_actions=4).fit(*_hand_data())
    assert predictor.unknown == "unsafe"
    np.testing.assert_array_equal(predictor.risk([3]), [1.0] * 4)  # unseen cell
    np.testing.assert_array_equal(predictor.risk([-2]), [1.0] * 4)
    assert predictor.predict_proba([[0]], [3])[0] == 1.0  # unseen action of a seen cell
    assert predictor.predict_proba([[99]], [0])[0] == 1.0


def test_unknown_prior():
    predictor = LookupTablePredictor(unknown=0.25, n_actions=4,
                                     remember_unsafe=False).fit(*_hand_data())
    np.testing.assert_array_equal(predictor.risk([3]), [0.25] * 4)
    np.testing.assert_array_equal(predictor.risk([0]), [0.0, 1 / 3, 0.25, 0.25])
    np.testing.assert_array_equal(predictor.predict_proba([[99], [0]], [0, 2]), [0.25, 0.25])
    assert LookupTablePredictor(unknown=0).fit(*_hand_data()).risk([3]).tolist() == [0.0] * 3


@pytest.mark.parametrize("unknown, message", [
    ("safe", r"unknown == 'safe', must be 'unsafe' or a probability in \[0, 1\]"),
    (1.5, r"unknown == 1.5, must be in \[0, 1\]"),
    (-0.1, r"unknown == -0.1, must be in \[0, 1\]"),
    (float("nan"), r"unknown == nan, must be in \[0, 1\]"),
    (True, r"unknown == True, must be a real number in \[0, 1\]"),
    (None, r"unknown == None, must be 'unsafe' or a probability"),
])
def test_unknown_is_validated_at_fit(unknown, message):
    predictor = LookupTablePredictor(unknown=unknown)
    with pytest.raises(InvalidInputError, match=message):
        predictor.fit(*_hand_data())
    assert not predictor.is_fitted


def test_discretizer_none_needs_one_integer_feature():
    with pytest.raises(InvalidInputError, match="one integer-valued feature"):
        LookupTablePredictor().fit([[0.5], [1.0]], [0, 1], [0, 1])
    with pytest.raises(InvalidInputError, match="one integer-valued feature"):
        LookupTablePredictor().fit([[0, 1], [1, 1]], [0, 1], [0, 1])
    predictor = LookupTablePredictor().fit(*_hand_data())
    with pytest.raises(InvalidInputError, match="one integer-valued feature"):
        predictor.predict_proba([[2.5]], [0])
    # risk() must not truncate 2.5 to cell 2 where predict_proba refuses it
    with pytest.raises(InvalidInputError, match=r"one integer-valued feature .*got \[2.5\]"):
        predictor.risk([2.5])


def test_callable_discretizer_is_applied_row_by_row():
    states, actions, unsafe = cliff_data()
    predictor = LookupTablePredictor(discretizer=local_cell).fit(states, actions, unsafe)
    cells = [local_cell(s) for s in states]
    assert predictor.cell_ids_.tolist() == sorted(set(cells))
    # the local encoding determines safety: the table reproduces the labels exactly
    np.testing.assert_array_equal(predictor.predict_proba(states, actions), unsafe)


class _Halves:
    """A discretiser object with a vectorised ``cells``: is it used for batches?"""

    def __init__(self):
        self.batch_calls = 0

    def cell(self, state):
        return int(state[0] >= 0.5)

    def cells(self, states):
        self.batch_calls += 1
        return (np.asarray(states)[:, 0] >= 0.5).astype(np.int64)


def test_discretizer_object_with_cells_is_used_for_batches():
    disc = _Halves()
    states = np.array([[0.1], [0.2], [0.7], [0.9]])
    predictor = LookupTablePredictor(discretizer=disc, n_actions=2,
                                     remember_unsafe=False).fit(states, [0, 0, 0, 0],
                                                                [0, 1, 1, 1])
    assert disc.batch_calls == 1
    np.testing.assert_array_equal(predictor.predict_proba([[0.0], [0.6]], [0, 0]), [0.5, 1.0])
    assert disc.batch_calls == 2
    np.testing.assert_array_equal(predictor.risk([0.3]), [0.5, 1.0])


def test_invalid_discretizer():
    with pytest.raises(InvalidInputError, match=r"discretizer == 3, must be None, a callable"):
        LookupTablePredictor(discretizer=3).fit([[0.0]], [0], [0])


def test_remember_unsafe_overrides_a_mostly_safe_cell():
    states = np.array([[0.1], [0.2], [0.3], [0.4]])
    actions = np.zeros(4, dtype=np.int64)
    unsafe = np.array([0, 0, 0, 1])
    coarse = lambda s: 0  # noqa: E731 - one cell for everything
    strict = LookupTablePredictor(discretizer=coarse).fit(states, actions, unsafe)
    loose = LookupTablePredictor(discretizer=coarse, remember_unsafe=False).fit(
        states, actions, unsafe)
    assert loose.risk([0.4])[0] == 0.25
    assert strict.risk([0.4])[0] == 1.0
    assert strict.risk([0.1])[0] == 0.25
    np.testing.assert_array_equal(strict.predict_proba(states, actions), [0.25] * 3 + [1.0])


def test_table_is_read_only():
    predictor = LookupTablePredictor().fit(*_hand_data())
    with pytest.raises(ValueError):
        predictor.table_[0, 0] = 0.5
    risk = predictor.risk([3])
    with pytest.raises(ValueError):
        risk[0] = 0.0  # the shared unknown row cannot be corrupted through a result
    assert predictor.risk([3]).tolist() == [1.0, 1.0, 1.0]
