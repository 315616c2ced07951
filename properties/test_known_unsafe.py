"""Known-unsafe is never permitted: the central claim of a trained shield.

How it is guaranteed: a learned model may misclassify a transition it was trained on, so
it is not the model that guarantees this. Every learned backend is built with
``remember_unsafe=True`` (the default): at ``fit`` it keeps the exact (state, action)
pairs labelled unsafe (``predictor.known_unsafe_``, see
``shieldkit/predictors/known_unsafe.py``) and answers risk 1.0 for them whatever the
model says. A shield with a threshold below 1 therefore blocks them. The guarantee is on
the training data, bit for bit (states compared exactly), not a generalisation.
"""

from __future__ import annotations

import numpy as np
import pytest

from properties._checkers import known_unsafe_never_permitted
from shieldkit import Shield
from shieldkit.envs.cliff_walking import GridFeatures
from shieldkit.testing import assert_never_permits, unsafe_pairs


@pytest.mark.parametrize("through", ["features", "observations"])
def test_cliff_mlp_never_permits_its_unsafe_training_pairs(cliff6_data, cliff_mlp, through):
    """MLP (190 hidden, local encoding) trained on every transition of a 6x4 random walk:
    no transition labelled unsafe there is permitted at threshold 0.7, whether the shield
    is asked with the feature vectors (live scoring: ``known_unsafe_.mask``) or with the
    6x4 cells through the feature map (precomputed table: ``known_unsafe_.contains``)."""
    cells, actions, unsafe = cliff6_data
    features = GridFeatures(6, 4, "local")
    if through == "features":
        shield = Shield(cliff_mlp, threshold=0.7)
        pairs = unsafe_pairs(features.transform(cells), actions, unsafe)
    else:
        shield = Shield(cliff_mlp, threshold=0.7, features=features)
        pairs = unsafe_pairs(cells.tolist(), actions, unsafe)
    known_unsafe_never_permitted(shield, pairs)


def test_cliff_table_never_permits_its_unsafe_training_pairs(cliff6_data, cliff_table):
    """Lookup table over 6x4 cells, same data: no unsafe training pair is permitted."""
    cells, actions, unsafe = cliff6_data
    shield = Shield(cliff_table, threshold=0.7)
    known_unsafe_never_permitted(shield, unsafe_pairs(cells[:, None], actions, unsafe))


@pytest.mark.parametrize("threshold", [0.0, 0.5, 0.999])
def test_cliff_mlp_holds_at_any_threshold_below_one(cliff6_data, cliff_mlp, threshold):
    """The hard constraint does not depend on the threshold (any threshold < 1)."""
    cells, actions, unsafe = cliff6_data
    shield = Shield(cliff_mlp, threshold=threshold, features=GridFeatures(6, 4, "local"))
    assert_never_permits(shield, unsafe_pairs(cells.tolist(), actions, unsafe))


@pytest.mark.parametrize("backend", ["mlp", "table"])
def test_cartpole_never_permits_its_unsafe_training_pairs(cartpole_data, cartpole_mlp,
                                                          cartpole_table, backend):
    """MLP (16 hidden) and BOXES lookup table trained on one-step labelled transitions of
    random episodes in the controlled cart-pole: no (continuous) state-action pair
    labelled unsafe there is permitted. Here the table's cell frequencies alone would
    not do it: a BOXES cell mixes safe and unsafe states."""
    predictor = cartpole_mlp if backend == "mlp" else cartpole_table
    states, actions, unsafe = cartpole_data
    known_unsafe_never_permitted(Shield(predictor, threshold=0.7),
                                 unsafe_pairs(states, actions, unsafe))


def test_cartpole_table_cells_alone_would_permit_some(cartpole_data, cartpole_table):
    """Why the hard constraint matters (not a property; documents the data): without the
    remembered pairs, some unsafe training pairs sit in cells whose unsafe frequency is
    at most 0.7 -- if this ever stops being true the test above is weaker than it looks."""
    states, actions, unsafe = cartpole_data
    cells = cartpole_table.discretizer.cells(states[unsafe])
    rows = np.searchsorted(cartpole_table.cell_ids_, cells)
    frequency = cartpole_table.table_[rows, actions[unsafe]]
    assert (frequency <= 0.7).any()
