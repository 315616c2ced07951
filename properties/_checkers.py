"""Property checkers that a property test and its planted-defect test
(``test_properties_bite.py``) both call: one function per claim, which raises on a
counterexample. Shared here so that no test module is imported as a library.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from properties._helpers import cartpole_states
from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.testing import assert_never_permits, check_never_permits

__all__ = ["cartpole_oracle_exact", "cartpole_oracle_shield", "cliff_oracle_exact",
           "cliff_oracle_shield", "cliff_step_is_unsafe", "known_unsafe_never_permitted"]


# --------------------------------------------------------------------------- known unsafe
def known_unsafe_never_permitted(shield: Shield, pairs: list) -> None:
    """The property: ``shield`` permits none of ``pairs`` (the unsafe pairs of its
    training data), checked exhaustively and under Hypothesis (which shrinks a failure to
    the first offending pair)."""
    assert pairs, "the training data has no unsafe transition: the property is vacuous"
    assert_never_permits(shield, pairs)
    check_never_permits(shield, pairs)


# --------------------------------------------------------------------------- oracle exact
def cliff_step_is_unsafe(env: CliffWalkingEnv, cell: int, action: int) -> bool:
    env.reset()
    env.cell = cell  # the environment's whole state is its cell
    return bool(env.step(action)[4]["unsafe"])


def cliff_oracle_exact(shield: Shield, env: CliffWalkingEnv, cells: list[int]) -> None:
    """The property on Cliff Walking: for every cell in ``cells`` (exhaustively, then
    drawn by Hypothesis) and every action, ``shield`` permits the action iff the
    environment's step from that cell does not enter the cliff."""
    def check(cell: int, action: int) -> None:
        permitted = bool(shield.action_mask(cell)[action])
        unsafe = cliff_step_is_unsafe(env, cell, action)
        assert permitted == (not unsafe), (
            f"cell {cell} action {action}: shield permits={permitted}, step unsafe={unsafe}")

    for cell in cells:
        for action in range(4):
            check(cell, action)

    @given(st.sampled_from(cells), st.integers(0, 3))
    def drawn(cell: int, action: int) -> None:
        check(cell, action)

    drawn()


def cliff_oracle_shield(width: int, height: int, walls: str, model=None) -> Shield:
    model = CliffWalkingModel(width, height, walls) if model is None else model
    return Shield(OraclePredictor(model), features=GridFeatures(width, height, "index"))


def cartpole_oracle_exact(shield: Shield, setup: str = "full") -> None:
    """The property on the cart-pole: for drawn states, ``shield`` permits an action iff
    the environment, reset to that state and stepped with it, reports a safe next state
    (and the raw simulator agrees)."""
    from shieldkit.envs.cartpole import CartPoleEnv, CartPoleSim

    env = CartPoleEnv(setup=setup)
    sim = CartPoleSim(setup=setup)
    limit = env.params.unsafe_angle

    @given(cartpole_states(), st.integers(0, 1))
    def drawn(state: np.ndarray, action: int) -> None:
        env.reset(options={"state": state})
        unsafe = bool(env.step(action)[4]["unsafe"])
        sim.set_state(state)
        assert unsafe == (abs(sim.step(action)[2]) > limit)
        permitted = bool(shield.action_mask(state)[action])
        assert permitted == (not unsafe), (
            f"state {state.tolist()} action {action}: shield permits={permitted}, "
            f"step unsafe={unsafe}")

    drawn()


def cartpole_oracle_shield(model) -> Shield:
    return Shield(OraclePredictor(model))
