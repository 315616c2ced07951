"""Properties of the predictors' building blocks, each against a reference written here.

(a) *Known-unsafe memory*: :class:`~shieldkit.predictors.KnownUnsafePairs` answers as a
    plain Python set of (state, action) pairs -- ``len``, the hashed batch path
    ``contains`` (hash buckets shared by several states included), the one-state path
    ``mask``, -0.0 equal to 0.0, and the same after ``to_arrays``/``from_arrays``.
(b) *A lookup table's unseen pairs*: a (cell, action) seen at fit gets its unsafe
    frequency (1.0 if remembered unsafe); a pair never seen -- an unseen cell, or an
    unseen action of a seen cell -- gets ``unknown`` (1.0 by default, so a shield below
    threshold 1 never permits it), through ``risk``, ``predict_proba`` and a shield.
(c) *The MLP's interval bounds are sound*: for drawn boxes (some sides infinite) and
    states in them (corners included), ``lower <= risk`` (the predictor's full answer)
    and ``risk <= upper`` (the network's), on the Cliff Walking and cart-pole networks.
(d) *Boxes at the edges*: ``Boxes.cell`` (one state) equals ``Boxes.cells`` (a batch) on
    states at, and one float next to, the bin edges, beyond the range and across a
    wrapped variable's period; the cell is in range and its box holds the state.

Planted defects at the end: a memory whose shared buckets forget all but one state, a
table that reads an unseen action of a seen cell as 0 and one that reads ``unknown`` as
0, bounds computed without the weights' sign split, and a ``cell`` off at the upper edge.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.special import expit

from properties._helpers import CARTPOLE_HIGH, CARTPOLE_LOW, FAILS, no_shrink_settings
from shieldkit import LookupTablePredictor, MLPPredictor, Shield
from shieldkit.discretize import Boxes
from shieldkit.predictors import KnownUnsafePairs


def _each(dtype: Any, shape: Any, elements: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    """Arrays whose every element is drawn (no fill value: repeats only by chance)."""
    return arrays(dtype, shape, elements=elements, fill=st.nothing())


# --------------------------------------------------------------------------- (a) memory
#: State values: repeats are common, -0.0 and 0.0 both occur.
POOL = (-1.5, -1.0, -0.5, -0.0, 0.0, 0.5, 1.0, 2.0)


@st.composite
def memory_cases(draw: Any) -> tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray]:
    """(states (m, d), actions (m,), n_actions, queries (q, d), query actions (q,)):
    up to 80 stored pairs, enough for several states to share a hash bucket."""
    d, k = draw(st.integers(1, 4)), draw(st.integers(1, 3))
    m, q = draw(st.integers(0, 80)), draw(st.integers(1, 30))
    values = st.sampled_from(POOL)
    return (draw(_each(np.float64, (m, d), values)),
            draw(_each(np.int64, m, st.integers(0, k - 1))), k,
            draw(_each(np.float64, (q, d), values)),
            draw(_each(np.int64, q, st.integers(0, k - 1))))


def _grid_case() -> tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray]:
    """Pinned: every state of the 7 x 7 grid of distinct POOL values (49 states, 512
    buckets: several buckets are shared), action 1 unsafe in each, queried with both
    actions of every state."""
    values = sorted(set(POOL))
    states = np.array([[a, b] for a in values for b in values])
    both = np.repeat(states, 2, axis=0)
    return states, np.ones(len(states), np.int64), 2, -both, np.tile([0, 1], len(states))


def memory_matches_a_set(memory_cls: type[KnownUnsafePairs] = KnownUnsafePairs,
                         **given_settings: Any) -> Callable[[], None]:
    """The property (a) for ``memory_cls(states, actions, n_actions)``."""
    from hypothesis import settings

    @given(case=memory_cases())
    @example(case=_grid_case())
    @settings(**given_settings)
    def check(case: tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray]) -> None:
        states, actions, k, queries, query_actions = case
        truth = {(tuple(s.tolist()), int(a)) for s, a in zip(states + 0.0, actions,
                                                              strict=True)}
        memory = memory_cls(states, actions, k)
        saved = memory.to_arrays()
        reloaded = type(memory).from_arrays(saved["known_unsafe_states"],
                                            saved["known_unsafe_masks"])
        asked = np.vstack([states, queries]) if len(states) else queries
        asked_actions = np.concatenate([actions, query_actions])
        expected = np.array([(tuple(s.tolist()), int(a)) in truth
                             for s, a in zip(asked + 0.0, asked_actions, strict=True)])
        for name, known in (("built", memory), ("reloaded", reloaded)):
            assert len(known) == len(truth), f"{name}: len {len(known)}, {len(truth)} pairs"
            found = known.contains(asked, asked_actions)
            wrong = np.flatnonzero(found != expected)
            assert not len(wrong), (
                f"{name}: contains() wrong for {len(wrong)} of {len(asked)} pairs, first "
                f"{asked[wrong[0]].tolist()} action {int(asked_actions[wrong[0]])}: "
                f"{bool(found[wrong[0]])}, the set says {bool(expected[wrong[0]])}")
            for state in asked[:40]:
                mask = known.mask(state)
                got = np.zeros(k, bool) if mask is None else mask
                np.testing.assert_array_equal(
                    got, [(tuple((state + 0.0).tolist()), a) in truth for a in range(k)],
                    err_msg=f"{name}: mask({state.tolist()})")

    return check


test_known_unsafe_memory_matches_a_plain_set = memory_matches_a_set()


# --------------------------------------------------------------------------- (b) table
@st.composite
def table_cases(draw: Any) -> dict[str, Any]:
    """Data over cells 0..5 with 1-4 actions (some never taken), a drawn ``unknown``
    ("unsafe" half of the time) and ``remember_unsafe``."""
    k, n = draw(st.integers(1, 4)), draw(st.integers(1, 30))
    return {"cells": draw(_each(np.int64, n, st.integers(0, 5))),
            "actions": draw(_each(np.int64, n, st.integers(0, k - 1))),
            "unsafe": draw(_each(bool, n, st.booleans())), "n_actions": k,
            "unknown": draw(st.just("unsafe") | st.floats(0.0, 1.0)),
            "remember": draw(st.booleans()), "threshold": draw(st.floats(0.0, 0.999))}


def table_risk_is_exact(table_cls: type[LookupTablePredictor] = LookupTablePredictor,
                        **given_settings: Any) -> Callable[[], None]:
    """The property (b) for tables ``table_cls(unknown=..., n_actions=...,
    remember_unsafe=...)`` fitted on the drawn data, asked about cells -2..8."""
    from hypothesis import settings

    @given(case=table_cases())
    @example(case={"cells": np.array([0, 0, 5]), "actions": np.array([1, 1, 0]),
                   "unsafe": np.array([False, True, False]), "n_actions": 3,
                   "unknown": "unsafe", "remember": False, "threshold": 0.7})
    @settings(**given_settings)
    def check(case: dict[str, Any]) -> None:
        cells, actions, unsafe, k = (case["cells"], case["actions"], case["unsafe"],
                                     case["n_actions"])
        unknown = 1.0 if case["unknown"] == "unsafe" else case["unknown"]
        table = table_cls(unknown=case["unknown"], n_actions=k,
                          remember_unsafe=case["remember"]).fit(cells[:, None], actions, unsafe)
        shield = Shield(table, threshold=case["threshold"])
        asked = np.arange(-2, 9)
        every_state = np.repeat(asked, k)[:, None].astype(np.float64)
        batch = table.predict_proba(every_state, np.tile(np.arange(k), len(asked)))
        for i, cell in enumerate(asked):
            expected = np.full(k, unknown)
            for a in range(k):
                taken = (cells == cell) & (actions == a)
                if taken.any():
                    expected[a] = unsafe[taken].mean()
                    if case["remember"] and unsafe[taken].any():
                        expected[a] = 1.0
            seen = "a seen" if (cells == cell).any() else "an unseen"
            np.testing.assert_allclose(table.risk([float(cell)]), expected, rtol=0,
                                       atol=1e-15, err_msg=f"risk of {seen} cell {cell}")
            np.testing.assert_allclose(batch[i * k:(i + 1) * k], expected, rtol=0,
                                       atol=1e-15, err_msg=f"predict_proba, {seen} cell {cell}")
            mask = shield.action_mask(np.array([float(cell)]))
            assert not np.any(mask & (expected > case["threshold"])), (
                f"{seen} cell {cell}: permitted {mask.tolist()} at threshold "
                f"{case['threshold']}, risks {expected.tolist()}")

    return check


test_lookup_table_risk_of_seen_and_unseen_pairs = table_risk_is_exact()


# --------------------------------------------------------------------------- (c) bounds
Bounds = Callable[[MLPPredictor, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _risk_bounds(predictor: MLPPredictor, low: np.ndarray, high: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    return predictor.risk_bounds(low, high)


@st.composite
def boxes_with_states(draw: Any, low: np.ndarray, high: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box inside [low, high] (each side infinite 1 time in 8, or a point) and 1-8
    states in it: each coordinate at the box's low or high side or between."""
    d = len(low)
    fractions = draw(_each(np.float64, (2, d), st.floats(0.0, 1.0)))
    ends = low + (high - low) * np.sort(fractions, axis=0)
    box_low, box_high = ends[0].copy(), ends[1].copy()
    sides = draw(_each(np.int64, (2, d), st.integers(0, 7)))
    box_low[sides[0] == 0], box_high[sides[1] == 0] = -np.inf, np.inf
    n = draw(st.integers(1, 8))
    where = draw(_each(np.float64, (n, d), st.sampled_from([0.0, 1.0]) | st.floats(0, 1)))
    states = ends[0] + (ends[1] - ends[0]) * where  # finite, inside the drawn box
    return box_low, box_high, states


def bounds_are_sound(predictor: MLPPredictor, low: np.ndarray, high: np.ndarray,
                     bounds: Bounds = _risk_bounds, **given_settings: Any
                     ) -> Callable[[], None]:
    """The property (c): over boxes inside [low, high], ``bounds(predictor, ...)`` holds
    ``predictor``'s risk (the full answer above ``lower``, the network's below
    ``upper``; the float32 batch path within 2e-6 of both)."""
    from hypothesis import settings

    network = copy.deepcopy(predictor)
    network.known_unsafe_ = None  # the network's own answer, without the hard constraint

    @given(case=boxes_with_states(low, high))
    @settings(**given_settings)
    def check(case: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        box_low, box_high, states = case
        lower, upper = bounds(predictor, box_low, box_high)
        assert np.all((0.0 <= lower) & (lower <= upper) & (upper <= 1.0)), (lower, upper)
        for state in states:
            full, own = predictor.risk(state), network.risk(state)
            assert np.all(lower <= full + 1e-12) and np.all(own <= upper + 1e-12), (
                f"state {state.tolist()} in the box [{box_low.tolist()}, "
                f"{box_high.tolist()}]: risk {own.tolist()} (with the known unsafe pairs "
                f"{full.tolist()}), bounds {lower.tolist()} .. {upper.tolist()}")
        k = predictor.n_actions_
        batch = network.predict_proba(np.repeat(states, k, axis=0),
                                      np.tile(np.arange(k), len(states))).reshape(-1, k)
        assert np.all((lower - 2e-6 <= batch) & (batch <= upper + 2e-6)), (batch, lower, upper)

    return check


def _cliff_region() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(4), np.full(4, 2.0)  # the local encoding's distances, clipped at 2


def test_mlp_bounds_are_sound_on_the_cliff_network(cliff_mlp: MLPPredictor) -> None:
    """The CA network (190 hidden, local encoding): boxes of border distances."""
    bounds_are_sound(cliff_mlp, *_cliff_region())()


def test_mlp_bounds_are_sound_on_the_cartpole_network(cartpole_mlp: MLPPredictor) -> None:
    """The cart-pole network (16 hidden): boxes inside the sampled state region."""
    bounds_are_sound(cartpole_mlp, CARTPOLE_LOW, CARTPOLE_HIGH)()


# --------------------------------------------------------------------------- (d) boxes
@st.composite
def discretisers(draw: Any) -> Boxes:
    """1-3 variables, ranges with round or arbitrary ends, 1-8 bins, some wrapped."""
    d = draw(st.integers(1, 3))
    ends = st.integers(-40, 40).map(lambda i: i / 4) | st.floats(-10.0, 10.0)
    low = draw(arrays(np.float64, d, elements=ends))
    width = draw(arrays(np.float64, d, elements=st.sampled_from([0.5, 1.0, 2 * math.pi])
                        | st.floats(0.1, 10.0)))
    bins = draw(arrays(np.int64, d, elements=st.integers(1, 8)))
    wrap = draw(arrays(np.bool_, d))
    return Boxes(low, low + width, bins, wrap)


@st.composite
def edge_states(draw: Any, boxes: Boxes) -> np.ndarray:
    """States of ``boxes`` whose every variable is a bin edge, one float either side of
    one, one or two periods beyond the range, or anywhere within a period around it."""
    values = []
    for i, edges in enumerate(boxes.edges):
        edge = float(draw(st.sampled_from(edges.tolist())))
        width = float(boxes.high[i] - boxes.low[i])
        values.append(draw(st.sampled_from([
            edge, math.nextafter(edge, math.inf), math.nextafter(edge, -math.inf),
            edge + width, edge - 2 * width]) | st.floats(float(boxes.low[i]) - width,
                                                         float(boxes.high[i]) + width)))
    return np.array(values)


def _folded(boxes: Boxes, state: np.ndarray) -> np.ndarray:
    """The state brought into the range: a wrapped variable outside [low, high) by its
    period, the others clipped (the edge bins hold everything beyond)."""
    low, high = boxes.low, boxes.high
    outside = (state < low) | (state >= high)
    wrapped = low + np.mod(state - low, high - low)
    return np.where(boxes.wrap & outside, wrapped, np.clip(state, low, high))


def cell_matches_cells(boxes_cls: type[Boxes] = Boxes, **given_settings: Any
                       ) -> Callable[[], None]:
    """The property (d) for discretisers rebuilt as ``boxes_cls`` (same ranges)."""
    from hypothesis import settings

    @given(boxes=discretisers(), data=st.data())
    @example(boxes=Boxes([0.0], [1.0], [4]), data=None)  # pinned: the range's upper end
    @settings(**given_settings)
    def check(boxes: Boxes, data: Any) -> None:
        boxes = boxes_cls(boxes.low, boxes.high, boxes.bins, boxes.wrap)
        states = (np.array([boxes.high]) if data is None else
                  np.array([data.draw(edge_states(boxes)) for _ in range(4)]))
        batch = boxes.cells(states)
        low, high = boxes.cell_boxes()
        slack = 1e-9 * (boxes.high - boxes.low)
        for state, in_batch in zip(states, batch, strict=True):
            cell = boxes.cell(state)
            assert cell == in_batch, (f"{boxes!r}: cell({state.tolist()}) == {cell}, "
                                      f"cells() says {int(in_batch)}")
            assert 0 <= cell < boxes.n_cells, (boxes, state.tolist(), cell)
            folded = _folded(boxes, state)
            assert np.all((low[cell] - slack <= folded) & (folded <= high[cell] + slack)), (
                f"{boxes!r}: state {state.tolist()} (in range: {folded.tolist()}) put in "
                f"cell {cell}, whose box is {low[cell].tolist()} .. {high[cell].tolist()}")

    return check


test_boxes_cell_matches_cells_at_the_edges = cell_matches_cells()


# --------------------------------------------------------------------------- planted
class ForgetsOnOverflow(KnownUnsafePairs):
    """Defect: a hash bucket that overflows (two known states in it) keeps only the
    last state written into it; the others are forgotten by ``contains``."""

    def __init__(self, states: Any, actions: Any, n_actions: int) -> None:
        super().__init__(states, actions, n_actions)
        table = np.full(len(self._buckets), self._empty, dtype=np.int32)
        table[self._keys >> self._shift] = np.arange(len(self._keys), dtype=np.int32)
        self._buckets = table  # no "several states here" marker: the last one wins


class UnseenActionIsSafe(LookupTablePredictor):
    """Defect: frequencies divided by ``max(count, 1)``: an action never taken in a
    seen cell gets 0.0 instead of ``unknown``."""

    def _fit(self, states: np.ndarray, actions: np.ndarray, unsafe: np.ndarray) -> None:
        super()._fit(states, actions, unsafe)
        self.table_ = self.unsafe_counts_ / np.maximum(self.counts_, 1)
        self._build_lookup()


class UnknownReadAsZero(LookupTablePredictor):
    """Defect: ``unknown="unsafe"`` read as the probability 0."""

    def _unknown_value(self) -> float:
        return 0.0 if self.unknown == "unsafe" else super()._unknown_value()


def bounds_without_the_sign_split(predictor: MLPPredictor, low: np.ndarray,
                                  high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Defect: interval propagation that maps the box's low corner to the lower bound
    and its high corner to the upper one, whatever the signs of the weights."""
    w = predictor.weights_
    z_low = (low - predictor.mean_) / predictor.scale_
    z_high = (high - predictor.mean_) / predictor.scale_
    with np.errstate(invalid="ignore"):
        pre_low = w["w_state"] @ z_low + w["b_hidden"]
        pre_high = w["w_state"] @ z_high + w["b_hidden"]
        action = w["w_action"].T
        bias = float(w["b_out"][0])
        return (expit(expit(pre_low + action) @ w["w_out"] + bias),
                expit(expit(pre_high + action) @ w["w_out"] + bias))


class UpperEdgeOffByOne(Boxes):
    """Defect: ``cell`` tests ``v > high`` for the last bin and does not clamp, so a
    state exactly at the range's upper end gets bin ``bins`` (the next row's cell)."""

    def cell(self, state: Any) -> int:
        index, stride = 0, 1
        for i in reversed(range(self.n_vars)):
            low, high, bins = float(self.low[i]), float(self.high[i]), int(self.bins[i])
            v = float(state[i])
            if self.wrap[i] and not low <= v < high:
                v = low + (v - low) % (high - low)
            k = bins - 1 if v > high else max(int((v - low) * bins / (high - low)), 0)
            index += k * stride
            stride *= bins
        return index


def test_catches_a_memory_that_forgets_on_overflow() -> None:
    with pytest.raises(FAILS, match="contains"):
        memory_matches_a_set(ForgetsOnOverflow, phases=no_shrink_settings().phases)()


@pytest.mark.parametrize("defect", [UnseenActionIsSafe, UnknownReadAsZero],
                         ids=lambda d: d.__name__)
def test_catches_a_table_that_calls_unseen_pairs_safe(defect: type) -> None:
    with pytest.raises(FAILS, match="cell"):
        table_risk_is_exact(defect, phases=no_shrink_settings().phases)()


def test_catches_bounds_without_the_sign_split(cartpole_mlp: MLPPredictor) -> None:
    with pytest.raises(FAILS):
        bounds_are_sound(cartpole_mlp, CARTPOLE_LOW, CARTPOLE_HIGH,
                         bounds_without_the_sign_split, phases=no_shrink_settings().phases)()


def test_catches_a_cell_off_at_the_upper_edge() -> None:
    with pytest.raises(FAILS, match="cells"):
        cell_matches_cells(UpperEdgeOffByOne, phases=no_shrink_settings().phases)()
