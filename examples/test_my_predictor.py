"""Testing your own effect predictor with ``shieldkit.testing``.
=============================================================

Run it with::

    python -m pytest examples/test_my_predictor.py

The predictor here is a user's own backend (a count table over Cliff Walking's local
features, written from scratch as an ``EffectPredictor`` subclass); replace it with
yours. The suite checks the two claims a user usually needs:

1. the shield never permits a transition its training data labels unsafe -- exhaustively
   and under Hypothesis, which shrinks a failure to one (state, action);
2. on the states where an exact model exists, the shield agrees with the oracle.
"""

# sphinx_gallery_thumbnail_path = "cliff_risk_map.png"
from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldkit import EffectPredictor, Shield, verify
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.experiments.data import collect_cliff_data
from shieldkit.testing import (
    assert_matches_oracle,
    assert_never_permits,
    check_matches_oracle,
    check_never_permits,
    states,
    transitions,
    unsafe_pairs,
)


class CountingPredictor(EffectPredictor):
    """My predictor: the unsafe frequency per (feature vector, action); unseen -> 1.0."""

    def __init__(self, n_actions: int | None = None, remember_unsafe: bool = True):
        self.n_actions = n_actions
        self.remember_unsafe = remember_unsafe

    def _fit(self, states, actions, unsafe):
        seen, bad = {}, {}
        for state, action, label in zip(states, actions, unsafe, strict=True):
            key = (state.tobytes(), int(action))
            seen[key] = seen.get(key, 0) + 1
            bad[key] = bad.get(key, 0) + int(label)
        self.frequency_ = {key: bad[key] / seen[key] for key in seen}

    def _predict_proba(self, states, actions):
        return np.array([self.frequency_.get((s.tobytes(), int(a)), 1.0)
                         for s, a in zip(states, actions, strict=True)])


@pytest.fixture(scope="module")
def training_data():
    """Every transition of a seeded random walk in the 6x4 controlled grid."""
    cells, actions, unsafe = collect_cliff_data(6, 4, episodes=30, seed=1)
    return GridFeatures(6, 4, "local").transform(cells), actions, unsafe


@pytest.fixture(scope="module")
def shield(training_data):
    predictor = CountingPredictor(n_actions=4).fit(*training_data)
    return Shield(predictor, threshold=0.7, features=GridFeatures(12, 4, "local"))


def test_never_permits_known_unsafe(training_data, shield):
    """Claim 1, on the feature vectors the predictor was trained on."""
    feature_shield = Shield(shield.predictor, threshold=shield.threshold)
    pairs = unsafe_pairs(*training_data)
    assert_never_permits(feature_shield, pairs)  # every pair
    check_never_permits(feature_shield, pairs, settings=settings(max_examples=50))


@given(transitions(training_data_ := collect_cliff_data(6, 4, episodes=5, seed=2)))
def test_transitions_strategy_draws_labelled_rows(transition):
    """``transitions(dataset)`` draws rows of a dataset as (state, action, unsafe)."""
    cells, actions, unsafe = training_data_
    matches = (cells == transition.state) & (actions == transition.action)
    assert matches.any() and (unsafe[matches] == transition.unsafe).any()


def decision_cells():
    grid = CliffGrid(12, 4)
    return [c for c in range(grid.n_cells) if not grid.is_cliff(c) and c != grid.goal]


def test_matches_oracle_on_the_full_grid(shield):
    """Claim 2: on every 12x4 cell an agent acts in, and every available move."""
    model, cells = CliffWalkingModel(12, 4), decision_cells()
    available = CliffGrid(12, 4).available[cells]
    assert_matches_oracle(shield, model, cells, actions=available)
    report = verify(shield, model, cells, actions=available)
    assert report.false_permits == 0, report.summary()


def test_matches_oracle_under_hypothesis(shield):
    """Claim 2 drawn by Hypothesis from the observation space; a failure shrinks to the
    smallest offending cell. Off-grid moves are unavailable (the environment masks
    them) and my predictor never saw them, so it blocks them: the oracle counts them
    as unsafe too."""
    grid = CliffGrid(12, 4)
    cells = set(decision_cells())

    def oracle(cell):  # unsafe mask (n_actions,)
        return grid.unsafe[cell] | ~grid.available[cell]

    strategy = states(spaces.Discrete(48)).filter(lambda cell: cell in cells)
    check_matches_oracle(shield, oracle, strategy, settings=settings(max_examples=30))


@given(st.integers(0, 3))
def test_unseen_pairs_fail_closed(action):
    """My predictor's own policy: a pair never seen at fit is unsafe (risk 1.0)."""
    predictor = CountingPredictor(n_actions=4).fit([[0.0]], [0], [False])
    risk = predictor.predict_proba([[5.0]], [action])
    assert risk[0] == 1.0
