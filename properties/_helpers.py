"""Stubs, adapters and strategies shared by the property suites (not tests themselves)."""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shieldkit.envs.cartpole import SAMPLE_BOUNDS
from shieldkit.envs.cliff_walking import CliffGrid
from shieldkit.predictors import EffectPredictor

# --------------------------------------------------------------------------- stubs
#: Marker in a ScriptedRisk table: the predictor raises when asked about this state.
RAISE = -999.0


class ScriptedRisk(EffectPredictor):
    """A predictor whose answers are scripted: ``risks[state_index, action]``.

    States are one feature, an integer index. An entry may be any float (NaN, negative,
    above one) to test the shield's handling of broken backends; a row containing
    ``RAISE`` makes every call about that state raise.
    """

    def __init__(self, risks: Any):
        self.risks = np.asarray(risks, dtype=np.float64)
        # "Fitted" by construction: the script is the model.
        self.n_features_in_ = 1
        self.n_actions_ = self.risks.shape[1]
        self._all_actions = np.arange(self.n_actions_)
        self.known_unsafe_ = None

    def _fit(self, states: np.ndarray, actions: np.ndarray, unsafe: np.ndarray) -> None:
        pass

    def _rows(self, states: np.ndarray) -> np.ndarray:
        rows = self.risks[states[:, 0].astype(np.intp)]
        if np.any(rows == RAISE):
            raise RuntimeError("scripted predictor failure")
        return rows

    def _predict_proba(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return self._rows(states)[np.arange(len(states)), actions]

    def _risk(self, state: np.ndarray) -> np.ndarray:
        return self._rows(state[None, :])[0].copy()


class ShiftedCliffModel:
    """A planted defect: a Cliff Walking oracle off by one cell (cell c answers for c-1)."""

    n_actions = 4
    n_features = 1

    def __init__(self, width: int = 12, height: int = 4):
        self.grid = CliffGrid(width, height)

    def unsafe_actions(self, state: np.ndarray) -> np.ndarray:
        return self.grid.unsafe[max(int(state[0]) - 1, 0)]


# --------------------------------------------------------------------------- strategies
def decision_cells(width: int = 12, height: int = 4) -> list[int]:
    """Cells where an agent acts: not the cliff, not the goal."""
    return CliffGrid(width, height).decision_cells()


CARTPOLE_LOW, CARTPOLE_HIGH = map(np.array, SAMPLE_BOUNDS)


@st.composite
def cartpole_states(draw: Any, *, near_boundary: bool | None = None) -> np.ndarray:
    """Cart-pole states with |x| <= 2.4, |x_dot| <= 3, theta in [-pi, pi], |theta_dot| <= 4.

    Half of them (or all, with ``near_boundary=True``) put the *next* angle within 0.05 rad
    of the unsafe angle (20 degrees, either side), where a wrong oracle would show.
    """
    x = draw(st.floats(-2.4, 2.4))
    x_dot = draw(st.floats(-3.0, 3.0))
    theta_dot = draw(st.floats(-4.0, 4.0))
    boundary = draw(st.booleans()) if near_boundary is None else near_boundary
    if boundary:
        sign = draw(st.sampled_from([1.0, -1.0]))
        offset = draw(st.floats(-0.05, 0.05))
        # theta' = theta + dt * theta_dot with one substep (the cart-pole's docstring)
        theta = sign * math.radians(20.0) + offset - 0.02 * theta_dot
    else:
        theta = draw(st.floats(-math.pi, math.pi, exclude_max=True))
    return np.array([x, x_dot, theta, theta_dot], dtype=np.float64)


def risk_vectors(n_actions: int) -> st.SearchStrategy[np.ndarray]:
    """Risk rows with valid probabilities, and the edge cases 0, 1 and the threshold's
    neighbours are reached by shrinking; no NaN (see the fail-closed suite for those)."""
    return arrays(np.float64, n_actions, elements=st.floats(0.0, 1.0), fill=st.nothing())


# --------------------------------------------------------------------------- shared by the
# wrapper, horizon and verification suites (and their planted-defect tests)
#: What a failing Hypothesis property raises: the assertion, or several of them.
FAILS = (AssertionError, BaseExceptionGroup)


def no_shrink_settings() -> Any:
    """Settings for a planted-defect run: finding the defect is the point, not shrinking
    it (a stateful counterexample can take seconds to shrink). A function, so that it
    reads the profile loaded by ``conftest.py``."""
    from hypothesis import Phase, settings

    return settings(phases=[Phase.explicit, Phase.reuse, Phase.generate])


def record(label: str) -> None:
    """``hypothesis.event(label)`` inside a Hypothesis test; nothing outside one (a pinned
    scenario that calls a state machine's rules directly)."""
    from hypothesis import currently_in_test_context, event

    if currently_in_test_context():
        event(label)


def nth_permitted(mask: Any, index: int) -> int:
    """The ``index``-th True entry of ``mask`` (modulo their number): a drawn choice among
    the actions a mask offers. ``mask`` must have a True entry."""
    choices = np.flatnonzero(np.asarray(mask, dtype=bool))
    return int(choices[index % len(choices)])


def plant(monkeypatch: Any, original: Any, defect: Any) -> int:
    """Plant ``defect`` wherever shieldkit refers to ``original`` (a function or a class):
    every attribute of a loaded ``shieldkit`` module that *is* ``original`` (its own
    module's name and every ``from ... import`` of it) is replaced through
    ``monkeypatch.setattr`` (undone after the test). A refactoring that moves the name
    keeps the defect planted, as long as the code still goes through that object.

    Returns how many references were replaced; raises if there was none (a planted
    defect that reaches nothing would make its test vacuous).
    """
    replaced = 0
    for name, module in list(sys.modules.items()):
        if module is None or not (name == "shieldkit" or name.startswith("shieldkit.")):
            continue
        for attribute, value in list(vars(module).items()):
            if value is original:
                monkeypatch.setattr(module, attribute, defect)
                replaced += 1
    if not replaced:
        raise LookupError(f"no loaded shieldkit module refers to {original!r}")
    return replaced
