"""The oracle is exact: the oracle shield permits an action exactly when the
environment's own step from that state does not enter the unsafe set.

Cliff Walking: over every cell (Hypothesis draws cells and actions, and every cell and
action is also checked exhaustively); the truth is ``CliffWalkingEnv.step`` from that
cell (``info["unsafe"]``). Cart-pole: over continuous states with |x| <= 2.4,
|x_dot| <= 3, any angle and |theta_dot| <= 4, half of them with the next angle within
0.05 rad of 20 degrees; the truth is ``CartPoleEnv`` reset to the state and stepped
(``info["unsafe"]``, i.e. |theta'| > 20 deg), and also ``CartPoleSim.set_state``/``step``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given

from properties._checkers import (
    cartpole_oracle_exact,
    cartpole_oracle_shield,
    cliff_oracle_exact,
    cliff_oracle_shield,
)
from properties._helpers import cartpole_states, decision_cells
from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingEnv


# --------------------------------------------------------------------------- Cliff Walking
@pytest.mark.parametrize(("width", "height"), [(12, 4), (6, 4)])
def test_cliff_oracle_is_exact_on_every_decision_cell(width, height):
    """Every cell an agent can act in (not the cliff, not the goal), both grid sizes,
    off-grid moves blocked (the default): oracle shield == environment step."""
    cliff_oracle_exact(cliff_oracle_shield(width, height, "blocked"),
                       CliffWalkingEnv(width, height, "blocked"), decision_cells(width, height))


def test_cliff_oracle_is_exact_on_every_cell_with_stay_walls():
    """Every cell of the 12x4 grid, cliff cells and goal included, with Gymnasium's
    "stay" walls."""
    cliff_oracle_exact(cliff_oracle_shield(12, 4, "stay"), CliffWalkingEnv(12, 4, "stay"),
                       list(range(48)))


def test_cliff_oracle_is_exact_on_every_cell_with_blocked_walls():
    """Every cell of the 12x4 grid, cliff cells and goal included, blocked walls."""
    cliff_oracle_exact(cliff_oracle_shield(12, 4, "blocked"), CliffWalkingEnv(12, 4, "blocked"),
                       list(range(48)))


# --------------------------------------------------------------------------- cart-pole
def test_cartpole_one_step_oracle_is_exact():
    """``Shield(OraclePredictor(CartPoleModel()))`` against the full-setup environment."""
    from shieldkit.envs.cartpole import CartPoleModel

    cartpole_oracle_exact(cartpole_oracle_shield(CartPoleModel()))


def test_cartpole_one_step_oracle_is_exact_in_the_controlled_setup():
    """The same with the crib (controlled setup) on both sides."""
    from shieldkit.envs.cartpole import CartPoleModel

    cartpole_oracle_exact(cartpole_oracle_shield(CartPoleModel(setup="controlled")),
                          setup="controlled")


def test_cartpole_models_satisfy_the_safety_model_protocol():
    """``Shield(OraclePredictor(CartPoleModel()))`` works as it is (they have
    ``n_features``, the SafetyModel protocol's attribute)."""
    from shieldkit.envs.cartpole import CartPoleHorizonModel, CartPoleModel

    for model in (CartPoleModel(), CartPoleHorizonModel()):
        assert Shield(OraclePredictor(model)).risk(np.zeros(4)).shape == (2,)


def test_near_boundary_strategy_reaches_both_sides():
    """The cart-pole strategy does put next angles on both sides of 20 degrees (else the
    property above would not test the boundary)."""
    seen = set()

    @given(cartpole_states(near_boundary=True))
    def record(state):
        nxt = state[2] + 0.02 * state[3]
        seen.add(abs(nxt) > math.radians(20.0))

    record()
    assert seen == {True, False}
