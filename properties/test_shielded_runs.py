"""Shielded runs stay safe: an environment driven through an oracle shield under
arbitrary proposed actions never enters an unsafe state, unless the shield's decision
said that no action was permitted (``no_safe_action``).

A ``RuleBasedStateMachine`` proposes any action (with or without Q-value preferences),
executes the shield's decision, and may also teleport the environment to any state an
agent can be in (Cliff Walking: every decision cell of the 12x4 grid; cart-pole: states
near the unsafe angle), so runs reach the cliff edge and the 20-degree boundary quickly.
Invariants after every step: the step entered the unsafe set only if
``decision.no_safe_action``; the executed action is permitted unless
``no_safe_action``; an executed action is always in range.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from properties._helpers import cartpole_states, decision_cells
from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingEnv, CliffWalkingModel, GridFeatures


def shielded_run_machine(make_env: Callable[[], Any], make_shield: Callable[[], Shield],
                         n_actions: int, teleport: st.SearchStrategy,
                         place: Callable[[Any, Any], Any], use_mask: bool
                         ) -> type[RuleBasedStateMachine]:
    """A state machine class for one (environment, shield) pair.

    ``place(env, state)`` moves the environment to ``state`` and returns
    ``(observation, info)``; ``use_mask`` passes ``info["action_mask"]`` to ``decide``.
    """

    class ShieldedRun(RuleBasedStateMachine):
        def __init__(self) -> None:
            super().__init__()
            self.env = make_env()
            self.shield = make_shield()
            self.obs, self.info = self.env.reset(seed=0)
            self.last: tuple[Any, dict] | None = None
            self.steps = 0

        @rule(action=st.integers(0, n_actions - 1),
              preferences=st.none() | st.lists(st.floats(-100, 100), min_size=n_actions,
                                               max_size=n_actions))
        def propose(self, action: int, preferences: list[float] | None) -> None:
            mask = self.info.get("action_mask") if use_mask else None
            decision = self.shield.decide(self.obs, action, preferences=preferences,
                                          action_mask=mask)
            self.obs, _, terminated, truncated, info = self.env.step(decision.action)
            self.last = (decision, info)
            self.info = info
            self.steps += 1
            if terminated or truncated:
                self.obs, self.info = self.env.reset()

        @rule(state=teleport)
        def teleport_to(self, state: Any) -> None:
            self.obs, self.info = place(self.env, state)
            self.last = None

        @invariant()
        def unsafe_only_without_safe_action(self) -> None:
            if self.last is None:
                return
            decision, info = self.last
            assert not info["unsafe"] or decision.no_safe_action, (
                f"entered the unsafe set with a permitted action: {decision}")

        @invariant()
        def executed_action_permitted(self) -> None:
            if self.last is None:
                return
            decision, _ = self.last
            assert 0 <= decision.action < n_actions
            assert decision.no_safe_action or decision.permitted[decision.action]

    return ShieldedRun


def _place_cliff(env: CliffWalkingEnv, cell: int):
    env.cell = cell
    return cell, {"unsafe": False, "cost": 0.0, "action_mask": env.action_mask()}


def cliff_machine(model_factory=lambda: CliffWalkingModel(12, 4)):
    return shielded_run_machine(
        make_env=lambda: CliffWalkingEnv(12, 4),
        make_shield=lambda: Shield(OraclePredictor(model_factory()),
                                   features=GridFeatures(12, 4, "index")),
        n_actions=4, teleport=st.sampled_from(decision_cells(12, 4)), place=_place_cliff,
        use_mask=True)


TestCliffWalkingShieldedRun = cliff_machine().TestCase


def _place_cartpole(env, state: np.ndarray):
    return env.reset(options={"state": state})


def cartpole_machine(model_factory=None, setup: str = "full"):
    from shieldkit.envs.cartpole import CartPoleEnv, CartPoleModel

    factory = model_factory or (lambda: CartPoleModel(setup=setup))
    return shielded_run_machine(
        make_env=lambda: CartPoleEnv(setup=setup),
        make_shield=lambda: Shield(OraclePredictor(factory())),
        n_actions=2, teleport=cartpole_states(near_boundary=True), place=_place_cartpole,
        use_mask=False)


TestCartPoleShieldedRun = cartpole_machine().TestCase


def test_cartpole_horizon_oracle_run_stays_safe():
    """The same machine with the 10-step horizon oracle (which flags one action where
    the one-step oracle flags both or neither)."""
    from hypothesis import settings
    from hypothesis.stateful import run_state_machine_as_test

    from shieldkit.envs.cartpole import CartPoleHorizonModel

    machine = cartpole_machine(model_factory=lambda: CartPoleHorizonModel(horizon=10))
    run_state_machine_as_test(machine, settings=settings(max_examples=10))
