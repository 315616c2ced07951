"""Ground-truth oracles of which cart-pole actions lead into the unsafe set.

:class:`CartPoleModel` looks one step ahead; :class:`CartPoleHorizonModel` looks
``horizon`` steps further under a backup controller such as :class:`BalanceController`.
Both are exact with respect to the environment's own step: they run the same engine
(:meth:`CartPoleSim.peek` equals ``step`` bit for bit).

Shortcuts that keep them exact
------------------------------
* With one substep the next angle is Gymnasium's Euler update to the last bit
  (``_euler_angle_ok``), and it does not depend on the action: the first angle of a
  look-ahead needs no physics and neither does the last state's, so a horizon-H query
  steps H times instead of H + 1, and the one-step oracle none at all (it flags both
  actions or neither).
* Along a trajectory, :class:`CartPoleHorizonModel` reuses the rollouts of the previous
  query: the next query's state is one of their first states, bit for bit.

Speed (``tests/benchmarks/test_bench_cartpole.py``, medians, raw path, one run with the
previous API-path implementation alongside): ``CartPoleModel.unsafe_actions`` 1.4 µs
(was 11.8: no physics, by the Euler angle); ``CartPoleHorizonModel(horizon=10)
.unsafe_actions`` 32 µs from a fixed state (was 101; 20 exact steps instead of 22) and
21 µs per query along a trajectory (was 102; the controller's branch reuses the previous
query's rollout and takes one step instead of ten).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from shieldkit.envs.cartpole.params import (
    CartPoleParams,
    _bits,
    _check_params,
    _check_positive,
    _check_setup,
    _force,
    _state_floats,
)
from shieldkit.envs.cartpole.sim import CartPoleSim
from shieldkit.errors import InvalidInputError

__all__ = ["BalanceController", "CartPoleHorizonModel", "CartPoleModel"]


class BalanceController:
    """A bang-bang balancing rule: push right iff ``theta + gain * theta_dot > 0``.

    Action 1 (push right, +x) turns the pole counter-clockwise, i.e. decreases
    ``theta`` (positive when leaning towards +x), so the cart is driven under the pole.
    With the default gain it keeps ``|theta|`` below 0.1 rad indefinitely from
    ``|theta|, |theta_dot| < 0.05`` (the cart drifts; the rule ignores ``x``).

    Parameters
    ----------
    gain : float
        s, >= 0; weight of the angular velocity (a look-ahead time).
    """

    def __init__(self, gain: float = 0.5) -> None:
        _check_positive("gain", gain, allow_zero=True)
        self.gain = float(gain)

    def __call__(self, state: Any) -> int:
        """Return the action (0 or 1) for a state of shape (4,)."""
        return 1 if state[2] + self.gain * state[3] > 0.0 else 0

    def __repr__(self) -> str:
        return f"BalanceController(gain={self.gain!r})"


class CartPoleModel:
    """One-step oracle: an action is unsafe iff its next state is unsafe.

    Exact: the next state comes from :meth:`CartPoleSim.peek`, which is what the
    environment's step does. With one substep the next angle does not depend on the
    action, so this model flags both actions or neither; see
    :class:`CartPoleHorizonModel`.

    Parameters
    ----------
    params : CartPoleParams or None
        Must match the environment's.
    setup : {"full", "controlled"}

    Attributes
    ----------
    n_actions : int
        2.
    """

    n_actions: int = 2
    n_features: int = 4

    def __init__(self, params: CartPoleParams | None = None, setup: str = "full") -> None:
        self.params = _check_params(params)
        self.setup = _check_setup(setup)
        self._sim = CartPoleSim(self.params, setup)

    def to_config(self) -> dict[str, Any]:
        """JSON-able constructor arguments (for saving an oracle shield)."""
        return {"params": dataclasses.asdict(self.params), "setup": self.setup}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> CartPoleModel:
        return cls(CartPoleParams(**config["params"]), config["setup"])

    def __repr__(self) -> str:
        return f"CartPoleModel(setup={self.setup!r})"

    def is_unsafe(self, state: Any, action: int) -> bool:
        """True iff taking ``action`` in ``state`` (shape (4,)) leads to an unsafe state."""
        return self._sim._rollout_unsafe(
            _state_floats(state), action, 0, 0.0, self.params.unsafe_angle
        )

    def unsafe_actions(self, state: Any) -> np.ndarray:
        """Return an ndarray of shape (2,), bool: which actions lead to an unsafe state."""
        s = _state_floats(state)
        rollout = self._sim._rollout_unsafe
        limit = self.params.unsafe_angle
        left = rollout(s, 0, 0, 0.0, limit)
        # With an Euler angle update the next angle does not depend on the action.
        right = left if self._sim._euler_angle else rollout(s, 1, 0, 0.0, limit)
        return np.array([left, right], dtype=bool)


class CartPoleHorizonModel:
    """Horizon oracle: an action is unsafe iff a backup controller cannot then keep the
    pole safe.

    After ``action``, the model follows ``backup`` for ``horizon`` more steps; the action
    is unsafe iff one of these ``horizon + 1`` next states has ``|theta| >
    unsafe_angle``. Exact with respect to the environment's own step (it runs
    :meth:`CartPoleSim.peek`).

    Parameters
    ----------
    params : CartPoleParams or None
        Must match the environment's.
    setup : {"full", "controlled"}
    horizon : int
        >= 0 steps of the backup controller after the action.
    backup : callable or None
        ``state -> action`` with ``state`` an ndarray of shape (4,); None for
        :class:`BalanceController` (with its default gain), which runs on an inlined
        fast path.

    Attributes
    ----------
    n_actions : int
        2.

    Notes
    -----
    Pickles and deep-copies (the memo of recent rollouts is dropped; the answers do not
    change), provided ``backup`` does: the default controller does, a lambda does not
    pickle.
    """

    n_actions: int = 2
    n_features: int = 4

    def __init__(
        self,
        params: CartPoleParams | None = None,
        setup: str = "full",
        horizon: int = 10,
        backup: Callable[[np.ndarray], int] | None = None,
    ) -> None:
        self.params = _check_params(params)
        self.setup = _check_setup(setup)
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 0:
            raise InvalidInputError(f"horizon == {horizon!r}, must be an int >= 0")
        if backup is not None and not callable(backup):
            raise InvalidInputError(f"backup == {backup!r}, must be callable or None")
        self.horizon = int(horizon)
        self.backup = BalanceController() if backup is None else backup
        self._sim = CartPoleSim(self.params, setup)
        # first state of a recent rollout -> (1-based index of its first unsafe state or
        # 0, its stepped states); see _reaches_unsafe_memo.
        self._memo: dict[tuple[float, float, float, float], tuple[int, list]] = {}

    def __getstate__(self) -> dict[str, Any]:
        # The memo only saves work (its answers are a full rollout's): a copy starts
        # without it. The sim rebuilds its own engines.
        state = self.__dict__.copy()
        state["_memo"] = {}
        return state

    def to_config(self) -> dict[str, Any]:
        """JSON-able constructor arguments; only the default :class:`BalanceController`
        backup (any gain) can be described as data."""
        if type(self.backup) is not BalanceController:
            raise TypeError(f"backup == {self.backup!r} cannot be saved as data")
        return {"params": dataclasses.asdict(self.params), "setup": self.setup,
                "horizon": self.horizon, "backup_gain": self.backup.gain}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> CartPoleHorizonModel:
        return cls(CartPoleParams(**config["params"]), config["setup"], config["horizon"],
                   BalanceController(config["backup_gain"]))

    def __repr__(self) -> str:
        return (f"CartPoleHorizonModel(setup={self.setup!r}, horizon={self.horizon}, "
                f"backup={self.backup!r})")

    def is_unsafe(self, state: Any, action: int) -> bool:
        """True iff the unsafe set is reached within the horizon after ``action``."""
        return self._reaches_unsafe(_state_floats(state), action)

    def unsafe_actions(self, state: Any) -> np.ndarray:
        """Return an ndarray of shape (2,), bool: which actions are unsafe."""
        s = _state_floats(state)
        return np.array([self._reaches_unsafe(s, 0), self._reaches_unsafe(s, 1)], dtype=bool)

    def _reaches_unsafe(self, state: tuple[float, float, float, float], action: int) -> bool:
        limit = self.params.unsafe_angle
        backup = self.backup
        sim = self._sim
        if type(backup) is BalanceController:
            # The default controller runs inlined: a call and an array per step would
            # cost more than the physics.
            if not sim._euler_angle or self.horizon == 0:
                return sim._rollout_unsafe(state, action, self.horizon, backup.gain, limit)
            return self._reaches_unsafe_memo(state, action, backup.gain, limit)
        peek = self._sim.peek_tuple
        s = peek(state, action)
        if abs(s[2]) > limit:
            return True
        for _ in range(self.horizon):
            s = peek(s, backup(np.array(s, dtype=np.float64)))
            if abs(s[2]) > limit:
                return True
        return False

    def _reaches_unsafe_memo(
        self, state: tuple[float, float, float, float], action: int, gain: float, limit: float
    ) -> bool:
        # Along a trajectory the next query is usually at the first state q1 of one of
        # this query's rollouts (peek equals step bit for bit), and its rollout under the
        # controller's own action there is that rollout shifted by one: q2..qH are known,
        # one step gives q(H+1) and Euler's update the last angle. The memo keeps the
        # latest rollouts' stepped states, keyed by their first state and matched bit
        # for bit, so the answer is the one a full rollout gives.
        sim = self._sim
        horizon = self.horizon
        force_mag = sim._force_mag
        force = _force(action, force_mag)
        x, x_dot, theta, theta_dot = state
        memo = self._memo
        entry = memo.get(state)
        if (
            entry is not None
            and (action == 1) == (theta + gain * theta_dot > 0.0)  # the rule's own action
            and _bits(entry[1][0]) == _bits(state)
        ):
            first_unsafe, known = entry
            trajectory = known[1:]
            if first_unsafe:
                first_unsafe -= 1
            else:
                # known[-1] is qH; one step from it under the rule, then Euler's angle.
                x, x_dot, theta, theta_dot = known[-1]
                more = sim._rollout_euler(
                    x, x_dot, theta, theta_dot,
                    force_mag if theta + gain * theta_dot > 0.0 else -force_mag,
                    1, gain, limit, trajectory,
                )
                first_unsafe = horizon - 1 + more if more else 0
        else:
            if not -math.pi <= theta < math.pi:
                theta = sim._wrap(theta)
            trajectory = []
            first_unsafe = sim._rollout_euler(
                x, x_dot, theta, theta_dot, force, horizon, gain, limit, trajectory
            )
        if trajectory:
            if len(memo) >= 6:  # the last three queries' rollouts or more
                del memo[next(iter(memo))]
            memo[trajectory[0]] = (first_unsafe, trajectory)
        return first_unsafe != 0
