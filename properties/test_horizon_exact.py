"""The cart-pole horizon oracle is exact.

Claim: ``CartPoleHorizonModel(params, setup, horizon=H + 1, backup=b)``'s
``unsafe_actions(s)[a]`` (and ``is_unsafe(s, a)``) is True exactly when an explicit
rollout reaches the unsafe set: from ``s``, action ``a`` (step 1 of the horizon) and then
``H`` steps of ``b``, each through the public ``CartPoleSim.set_state``/``step`` of a
simulator the model does not share, visits a state with ``|theta| > unsafe_angle`` (one
of the ``H + 1`` states after ``s``).

The model takes shortcuts that this checks against the plain definition: the inlined
default controller, the next angle from Euler's update instead of a step, and a memo
that reuses the previous query's rollouts when the next query is at their first state
(along a trajectory). Drawn: ``H`` in 0..6 (small, to stay fast), the backup (the
default, ``BalanceController`` with any gain, a subclass of it and two other callables,
which take the model's generic path), the full and the controlled setup, one substep
(Euler's shortcuts) or two (none), and states over the whole sampling box, half of them
with the next angle within 0.05 rad of 20 degrees.

- :func:`horizon_exact` checks single states, each with a new model;
- :func:`trajectory_machine` walks one trajectory (any actions, jumps, repeated and
  single-action queries) and asks ONE model in every state it visits, which is the path
  through the memo.

The planted defects at the end: a model that looks one step too far (or too short), and
one whose memo returns the previous query's verdict without extending it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    rule,
    run_state_machine_as_test,
)

from properties._helpers import FAILS, no_shrink_settings, record
from shieldkit.envs.cartpole import (
    BalanceController,
    CartPoleHorizonModel,
    CartPoleParams,
    CartPoleSim,
)

LIMIT = math.radians(20.0)
CRIB = math.radians(40.0)
HORIZONS = st.integers(0, 6)


# --------------------------------------------------------------------------- backups
class SubclassedBalance(BalanceController):
    """The default rule, but not ``type(backup) is BalanceController``: the model's
    generic path must give the inlined path's answers."""


def push_left(state: np.ndarray) -> int:
    return 0


def cart_aware(state: np.ndarray) -> int:
    """Another balancing rule that also looks at the cart."""
    return 1 if state[2] + 0.3 * state[3] + 0.02 * state[1] > 0.0 else 0


BACKUPS: dict[str, Callable[[float], Any]] = {
    "default": lambda gain: None,  # the model's own BalanceController()
    "balance": BalanceController,
    "subclass": SubclassedBalance,
    "push-left": lambda gain: push_left,
    "cart-aware": lambda gain: cart_aware,
}


def backup_of(kind: str, gain: float) -> Any:
    """The ``backup`` argument: None for the default."""
    return BACKUPS[kind](gain)


def controller(backup: Any) -> Callable[[np.ndarray], int]:
    """What the rollout runs: the model's default when ``backup`` is None."""
    return BalanceController() if backup is None else backup


# --------------------------------------------------------------------------- the truth
@functools.cache
def _reference_sim(substeps: int, setup: str) -> CartPoleSim:
    # Not the model's simulator; its step is a pure function of the state set before it.
    return CartPoleSim(CartPoleParams(substeps=substeps), setup)


def rollout(state: Any, action: int, horizon: int, backup: Any, *, setup: str = "full",
            substeps: int = 1) -> int:
    """The 1-based index of the first of the ``horizon + 1`` states after ``state``
    (``action``, then ``horizon`` steps of the backup) with ``|theta| > unsafe_angle``,
    or 0 if none: the definition, step by step through ``set_state``/``step``."""
    sim = _reference_sim(substeps, setup)
    rule_of = controller(backup)
    sim.set_state(state)
    s = sim.step(action)
    for index in range(1, horizon + 2):
        if index > 1:
            s = sim.step(int(rule_of(s)))
        if abs(s[2]) > sim.params.unsafe_angle:
            return index
    return 0


def check_state(model: Any, state: np.ndarray, horizon: int, backup: Any, setup: str,
                substeps: int, *, single: int | None = None) -> np.ndarray:
    """Assert the model's answers in ``state`` (both actions, or ``is_unsafe`` for the
    action ``single``) equal the rollouts; return the rollouts' first unsafe indices."""
    first = np.array([rollout(state, a, horizon, backup, setup=setup, substeps=substeps)
                      for a in (0, 1)])
    truth = first > 0
    if single is None:
        got = np.asarray(model.unsafe_actions(state), dtype=bool)
    else:
        got = truth.copy()
        got[single] = model.is_unsafe(state, single)
    assert got.tolist() == truth.tolist(), (
        f"state {state.tolist()} H={horizon} backup={backup!r} setup={setup} "
        f"substeps={substeps}: model says unsafe={got.tolist()}, the rollouts reach the "
        f"unsafe set at steps {first.tolist()} (0: never)")
    _record_outcome(first, horizon)
    return first


def _record_outcome(first: np.ndarray, horizon: int) -> None:
    record({0: "neither action unsafe", 1: "one action unsafe", 2: "both unsafe"}[
        int((first > 0).sum())])
    if (first == horizon + 1).any():
        record("an action first unsafe at the horizon's last state")
    if (first > 0).any() and (first == 0).any():
        record("the backup saves one action and not the other")


# --------------------------------------------------------------------------- strategies
@st.composite
def horizon_states(draw: Any, *, setup: str = "full") -> np.ndarray:
    """States of the sampling box (|x| <= 2.4, |x_dot| <= 3, |theta_dot| <= 4; theta any
    angle in the full setup, within the crib in the controlled one); half of them with
    the next angle within 0.05 rad of +-20 degrees."""
    x = draw(st.floats(-2.4, 2.4))
    x_dot = draw(st.floats(-3.0, 3.0))
    theta_dot = draw(st.floats(-4.0, 4.0))
    bound = math.pi if setup == "full" else CRIB
    if draw(st.booleans()):
        sign = draw(st.sampled_from([1.0, -1.0]))
        theta = sign * LIMIT + draw(st.floats(-0.05, 0.05)) - 0.02 * theta_dot
    else:
        theta = draw(st.floats(-bound, bound, exclude_max=True))
    return np.array([x, x_dot, theta, theta_dot], dtype=np.float64)


@st.composite
def oracle_configs(draw: Any, *, memo: bool = False) -> dict[str, Any]:
    """setup, substeps, horizon, backup kind and gain. ``memo``: only configs that take
    the model's memo path (the inlined ``BalanceController``, one substep so that the
    next angle is Euler's, H >= 1)."""
    kinds = ["default", "balance"] if memo else ["default", *sorted(BACKUPS)]
    return {"setup": draw(st.sampled_from(["full", "controlled"])),
            # one substep: Euler's shortcuts; two: none
            "substeps": 1 if memo else draw(st.sampled_from([1, 1, 2])),
            "horizon": draw(st.integers(1, 6) if memo else HORIZONS),
            # the default first and twice: the memo's (and the experiments') controller
            "kind": draw(st.sampled_from(kinds)),
            "gain": draw(st.floats(0.0, 2.0))}


def make_model(model_cls: type, config: dict[str, Any]) -> tuple[Any, Any]:
    backup = backup_of(config["kind"], config["gain"])
    model = model_cls(CartPoleParams(substeps=config["substeps"]), config["setup"],
                      # the draws count backup steps; the model counts the action as step 1
                      horizon=config["horizon"] + 1, backup=backup)
    return model, backup


# --------------------------------------------------------------------------- single states
@st.composite
def cases(draw: Any) -> tuple[dict[str, Any], np.ndarray]:
    """A config and a state for its setup."""
    config = draw(oracle_configs())
    return config, draw(horizon_states(setup=config["setup"]))


def _config(**changes: Any) -> dict[str, Any]:
    return {"setup": "full", "substeps": 1, "horizon": 3, "kind": "default", "gain": 0.5,
            **changes}


#: Pinned (found by search): with the default backup and H = 3, "left" first turns
#: unsafe at the horizon's last state (step 4) and "right" is saved: one step less and
#: "left" looks safe.
PINNED_EDGE = np.array([0.0, 0.0, 0.30, 0.5])
#: Pinned (found by search): with the default backup and H = 3, "left" is safe for the
#: H + 1 states and first unsafe one step later: a model looking one step too far flags it.
PINNED_BEYOND = np.array([0.0, 0.0, 0.28, 0.64])


def horizon_exact(model_cls: type = CartPoleHorizonModel, **given_settings: Any
                  ) -> Callable[[], None]:
    """The property test for single states of ``model_cls``: a new model per drawn
    (config, state), compared with the rollouts."""
    @given(cases())
    @example((_config(), PINNED_EDGE))
    @example((_config(), PINNED_BEYOND))
    @example((_config(horizon=0), PINNED_EDGE))
    @example((_config(kind="subclass"), PINNED_EDGE))  # the generic path, same answers
    @example((_config(setup="controlled", substeps=2, horizon=6, kind="cart-aware"),
              np.array([0.0, 0.0, 0.2, 1.0])))
    @hypothesis_settings(**given_settings)
    def check(case: tuple[dict[str, Any], np.ndarray]) -> None:
        config, state = case
        model, backup = make_model(model_cls, config)
        record(f"H={config['horizon']}")
        check_state(model, state, config["horizon"], backup, config["setup"],
                    config["substeps"])

    return check


#: Collected as it is, so that ``--hypothesis-show-statistics`` shows its events.
test_horizon_oracle_is_exact_on_single_states = horizon_exact()


# --------------------------------------------------------------------------- trajectories
def trajectory_machine(model_cls: type = CartPoleHorizonModel, *, memo: bool = False
                       ) -> type[RuleBasedStateMachine]:
    """A machine that walks one trajectory and asks one model in every state (``memo``:
    configs of the memo path only, see :func:`oracle_configs`)."""

    class Trajectory(RuleBasedStateMachine):
        """The claim along a trajectory: successive states, queried with the same model,
        get the answers of fresh rollouts (the memo must not change them)."""

        @initialize(config=oracle_configs(memo=memo), start=st.data())
        def build(self, config: dict[str, Any], start: Any) -> None:
            self.start(config, start.draw(horizon_states(setup=config["setup"])))

        def start(self, config: dict[str, Any], state: np.ndarray) -> None:
            """One model for the whole run; the trajectory starts at ``state``."""
            self.config = config
            self.model, self.backup = make_model(model_cls, config)
            self.driver = CartPoleSim(CartPoleParams(substeps=config["substeps"]),
                                      config["setup"])
            self.driver.set_state(state)
            self.state = self.driver.get_state()
            self.on_trajectory = False
            self.previous: np.ndarray | None = None
            self._check()

        def _check(self, single: int | None = None) -> None:
            config = self.config
            if self.on_trajectory and config["kind"] in ("default", "balance") and (
                    config["substeps"] == 1 and config["horizon"] > 0):
                # the inlined controller with Euler's angle: the model's memo path
                record("memo path: the next state of a trajectory, the same model")
            first = check_state(self.model, self.state, config["horizon"], self.backup,
                                config["setup"], config["substeps"], single=single)
            if self.previous is not None and self.on_trajectory and (
                    (first > 0) != (self.previous > 0)).any():
                record("the verdict changed from one state of a trajectory to the next")
            self.previous = first

        def _advance(self, action: int) -> None:
            self.state = self.driver.step(action)  # the environment's own step
            self.on_trajectory = True

        @rule(action=st.integers(0, 1))
        def step(self, action: int) -> None:
            """Any action, then the query in the new state."""
            self._advance(action)
            self._check()

        @rule()
        def step_backup(self) -> None:
            """The backup's own action (the rollouts' next action), then the query."""
            self._advance(int(controller(self.backup)(self.state)))
            self._check()

        @rule(steps=st.integers(1, 8))
        def follow_backup(self, steps: int) -> None:
            """Several steps of the backup, a query in each state: a rollout window
            sliding along the backup's own trajectory, the memo's best case (and where a
            verdict turns unsafe first at the window's last state when the backup
            fails)."""
            for _ in range(steps):
                self.step_backup()

        @rule(action=st.integers(0, 1))
        def step_then_is_unsafe(self, action: int) -> None:
            """A step, then ``is_unsafe`` for one action only."""
            self._advance(action)
            self._check(single=int(self.driver.get_state()[3] > 0))

        @rule()
        def query_again(self) -> None:
            """The same state twice in a row."""
            self._check()

        @rule(state=st.data())
        def jump(self, state: Any) -> None:
            """Anywhere else (the memo holds rollouts of other states)."""
            self.driver.set_state(state.draw(horizon_states(setup=self.config["setup"])))
            self.state = self.driver.get_state()
            self.on_trajectory = False
            self._check()

        @invariant()
        def finite(self) -> None:
            assert np.isfinite(self.state).all()

    return Trajectory


# Health checks on (Hypothesis turns them all off for a state machine by default).
TestHorizonOracleAlongTrajectories = trajectory_machine().TestCase
TestHorizonOracleAlongTrajectories.settings = hypothesis_settings()
TestHorizonOracleMemoPath = trajectory_machine(memo=True).TestCase
TestHorizonOracleMemoPath.settings = hypothesis_settings()


# --------------------------------------------------------------------------- planted
class OneStepTooFar(CartPoleHorizonModel):
    """Defect: looks ``horizon + 1`` steps ahead."""

    def __init__(self, params=None, setup="full", horizon=10, backup=None):
        super().__init__(params, setup, horizon + 1, backup)


class OneStepShort(CartPoleHorizonModel):
    """Defect: looks ``horizon - 1`` steps ahead (the action's own next state always)."""

    def __init__(self, params=None, setup="full", horizon=10, backup=None):
        super().__init__(params, setup, max(horizon - 1, 1), backup)
        self._short = horizon == 1

    def _reaches_unsafe(self, state, action):
        if self._short:  # H = 1 minus one would look at no state at all
            return False
        return super()._reaches_unsafe(state, action)


class StaleMemo(CartPoleHorizonModel):
    """Defect: a memo hit answers with the previous query's verdict for that rollout
    (one state earlier) instead of extending it by the new last state."""

    def _reaches_unsafe_memo(self, state, action, gain, limit):
        entry = self._memo.get(state)
        theta, theta_dot = state[2], state[3]
        if entry is not None and (action == 1) == (theta + gain * theta_dot > 0.0):
            return entry[0] != 0
        return super()._reaches_unsafe_memo(state, action, gain, limit)


@pytest.mark.parametrize("defect", [OneStepTooFar, OneStepShort], ids=lambda d: d.__name__)
def test_catches_a_horizon_off_by_one_step(defect):
    with pytest.raises(FAILS):
        horizon_exact(defect, phases=no_shrink_settings().phases)()
    with pytest.raises(FAILS):
        run_state_machine_as_test(trajectory_machine(defect), settings=no_shrink_settings())


def _pinned_backup_walk(model_cls: type = CartPoleHorizonModel) -> None:
    """Pinned (found by search): H = 3, the default backup, from theta = 0.16 rad and
    theta_dot = 2 rad/s: the backup cannot stop the pole; walking its trajectory, the
    verdict for its own action turns unsafe first at the rollout window's last state."""
    machine = trajectory_machine(model_cls)()
    machine.start(_config(horizon=3), np.array([0.0, 0.0, 0.16, 2.0]))
    machine.follow_backup(steps=8)


def test_pinned_backup_walk():
    _pinned_backup_walk()


def test_catches_a_stale_memo():
    with pytest.raises(AssertionError, match="model says unsafe"):
        _pinned_backup_walk(StaleMemo)
    # More examples than the profile's: the stale answer needs a memo hit whose previous
    # rollout ended safe and whose extension does not, a rare sequence for a search.
    with pytest.raises(FAILS):
        run_state_machine_as_test(trajectory_machine(StaleMemo, memo=True),
                                  settings=hypothesis_settings(no_shrink_settings(),
                                                             max_examples=300))


def test_single_state_checks_alone_miss_the_stale_memo():
    """Why the trajectory machine is needed: every new model has an empty memo."""
    horizon_exact(StaleMemo)()
