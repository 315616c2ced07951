"""Hypothesis profiles and shared, session-scoped fixtures for the property suites.

Profiles (choose with the environment variable ``HYPOTHESIS_PROFILE``, default ``ci``):

- ``ci``: few examples, derandomized, so that the whole folder runs in well under two
  minutes on a 2-core machine and a failure reproduces exactly on the next run;
- ``thorough``: many more examples and longer stateful runs, random seeds and the
  example database (for a nightly run, or before a release).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

# deadline=None everywhere: the first call of a predictor or of the pymunk engine warms
# caches and can take milliseconds; a deadline would make that flaky, and latency is
# measured by the benchmarks, not by these properties.
settings.register_profile(
    "ci",
    max_examples=40,
    stateful_step_count=25,
    deadline=None,
    derandomize=True,  # the same examples on every CI run: a red run reproduces exactly
    database=None,  # derandomized runs do not need (or update) the example database
    print_blob=True,
)
settings.register_profile(
    "thorough",
    max_examples=1000,
    stateful_step_count=50,  # Hypothesis's default; 100 trips large_base_example
    deadline=None,
    print_blob=True,
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


# --------------------------------------------------------------------------- Cliff Walking
@pytest.fixture(scope="session")
def cliff6_data():
    """Every transition of 50 seeded random episodes in the 6x4 controlled setup."""
    from shieldkit.experiments.data import collect_cliff_data

    return collect_cliff_data(6, 4, episodes=50, seed=0)


@pytest.fixture(scope="session")
def cliff_mlp(cliff6_data):
    """The default CA predictor's architecture (MLP, 190 hidden, 500 epochs, local
    encoding) fitted on ``cliff6_data``, the data the properties check against."""
    from shieldkit import MLPPredictor
    from shieldkit.envs import GridFeatures

    cells, actions, unsafe = cliff6_data
    return MLPPredictor(hidden=190, epochs=500, n_actions=4).fit(
        GridFeatures(6, 4, "local").transform(cells), actions, unsafe)


@pytest.fixture(scope="session")
def cliff_table(cliff6_data):
    """A lookup table over 6x4 cell indices."""
    from shieldkit import LookupTablePredictor

    cells, actions, unsafe = cliff6_data
    return LookupTablePredictor(n_actions=4).fit(cells[:, None], actions, unsafe)


# --------------------------------------------------------------------------- cart-pole
@pytest.fixture(scope="session")
def cartpole_data():
    """One-step labelled transitions of 10 random episodes in the controlled setup."""
    from shieldkit.experiments.data import collect_cartpole_data

    states, actions, unsafe = collect_cartpole_data("controlled", episodes=10, seed=0)
    assert unsafe.any() and not unsafe.all()
    return states, actions, unsafe


@pytest.fixture(scope="session")
def cartpole_mlp(cartpole_data):
    """A small MLP (16 hidden, 200 epochs: speed, not accuracy) on cart-pole data."""
    from shieldkit import MLPPredictor

    return MLPPredictor(hidden=16, epochs=200, seed=0, n_actions=2).fit(*cartpole_data)


@pytest.fixture(scope="session")
def cartpole_table(cartpole_data):
    """A lookup table over the paper's BOXES cells."""
    from shieldkit import LookupTablePredictor
    from shieldkit.discretize import Boxes

    return LookupTablePredictor(discretizer=Boxes.paper_cartpole(), n_actions=2).fit(
        *cartpole_data)


@pytest.fixture
def rng():
    return np.random.default_rng(0)
