"""Ground-truth oracles of which cart-pole actions lead into the unsafe set.

:class:`CartPoleModel` looks one step ahead; :class:`CartPoleHorizonModel` looks
``horizon`` steps ahead, the action first and then a backup controller such as
:class:`BalanceController`. Both are exact with respect to the environment's own step:
they run the same engine (:meth:`CartPoleSim.peek` equals ``step`` bit for bit).

**A horizon counts the action as step 1**, shieldkit's one convention (stated in the
Labels section of :mod:`shieldkit.evaluation.dataset`; the formal analysis' ``horizon``
counts so too): ``horizon=H`` looks at the ``H`` states after the action, the first of
them the action's own next state, so ``H = 1`` is the one-step oracle. One
``CartPoleConfig.horizon`` therefore means the same look-ahead for the learned horizon
labels and for the oracle they are judged against.

Shortcuts that keep them exact
------------------------------
* With one substep the next angle is Gymnasium's Euler update to the last bit
  (``_euler_angle_ok``), and it does not depend on the action: the first angle of a
  look-ahead needs no physics and neither does the last state's, so a horizon-H query
  steps H - 1 times instead of H, and the one-step oracle none at all (it flags both
  actions or neither).
* Along a trajectory, :class:`CartPoleHorizonModel` reuses the rollouts of the previous
  query: the next query's state is one of their first states, bit for bit.

Speed (``tests/benchmarks/test_bench_cartpole.py``, medians, raw path, one run with the
previous API-path implementation alongside): ``CartPoleModel.unsafe_actions`` 1.4 µs
(was 11.8: no physics, by the Euler angle); ``CartPoleHorizonModel(horizon=11)
.unsafe_actions`` (eleven states; measured as ``horizon=10`` under 0.1.0's count, which
left the action out) 32 µs from a fixed state (was 101; 20 exact steps instead of 22)
and 21 µs per query along a trajectory (was 102; the controller's branch reuses the
previous query's rollout and takes one step instead of ten).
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

    The action is step 1; the model then follows ``backup`` for ``horizon - 1`` more
    steps, and the action is unsafe iff one of these ``horizon`` next states has
    ``|theta| > unsafe_angle``: "unsafe within ``horizon`` steps", counted as the
    horizon labels and the formal analysis count (the module docstring). Exact with
    respect to the environment's own step (it runs :meth:`CartPoleSim.peek`).

    Parameters
    ----------
    params : CartPoleParams or None
        Must match the environment's.
    setup : {"full", "controlled"}
    horizon : int, default 10
        >= 1 steps looked at, the action being step 1 (shieldkit's one horizon
        convention, see the module docstring): the action, then ``horizon - 1`` steps
        of the backup controller. ``horizon=1`` is :class:`CartPoleModel`. In 0.1.0 it
        counted the backup's steps only (0.1.0's ``horizon=H`` is ``horizon=H + 1``
        now); files saved by 0.1.0 load with their look-ahead unchanged.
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
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1:
            raise InvalidInputError(f"horizon == {horizon!r}, must be an int >= 1 (the "
                                    f"action is step 1)")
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
        """JSON-able description; only the default :class:`BalanceController` backup
        (any gain) can be described as data.

        The look-ahead is stored as ``backup_steps`` (``horizon - 1``), a count no
        release reads two ways: 0.1.0 stored the same number as ``"horizon"``, so its
        files keep their look-ahead (:meth:`from_config`), and 0.1.0 refuses a newer
        file instead of looking one step further.
        """
        if type(self.backup) is not BalanceController:
            raise TypeError(f"backup == {self.backup!r} cannot be saved as data")
        return {"params": dataclasses.asdict(self.params), "setup": self.setup,
                "backup_steps": self.horizon - 1, "backup_gain": self.backup.gain}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> CartPoleHorizonModel:
        """The model :meth:`to_config` describes (or a 0.1.0 file's, whose ``"horizon"``
        counted the backup's steps only)."""
        backup_steps = config["backup_steps"] if "backup_steps" in config else config[
            "horizon"]
        return cls(CartPoleParams(**config["params"]), config["setup"],
                   int(backup_steps) + 1, BalanceController(config["backup_gain"]))

    def __repr__(self) -> str:
        return (f"CartPoleHorizonModel(setup={self.setup!r}, horizon={self.horizon}, "
                f"backup={self.backup!r})")

    def is_unsafe(self, state: Any, action: int) -> bool:
        """True iff the unsafe set is reached within ``horizon`` steps, ``action`` the
        first."""
        return self._reaches_unsafe(_state_floats(state), action)

    def unsafe_actions(self, state: Any) -> np.ndarray:
        """Return an ndarray of shape (2,), bool: which actions are unsafe."""
        s = _state_floats(state)
        return np.array([self._reaches_unsafe(s, 0), self._reaches_unsafe(s, 1)], dtype=bool)

    def _reaches_unsafe(self, state: tuple[float, float, float, float], action: int) -> bool:
        limit = self.params.unsafe_angle
        backup_steps = self.horizon - 1  # after the action, step 1
        backup = self.backup
        sim = self._sim
        if type(backup) is BalanceController:
            # The default controller runs inlined: a call and an array per step would
            # cost more than the physics.
            if not sim._euler_angle or backup_steps == 0:
                return sim._rollout_unsafe(state, action, backup_steps, backup.gain, limit)
            return self._reaches_unsafe_memo(state, action, backup.gain, limit)
        peek = self._sim.peek_tuple
        s = peek(state, action)
        if abs(s[2]) > limit:
            return True
        for _ in range(backup_steps):
            s = peek(s, backup(np.array(s, dtype=np.float64)))
            if abs(s[2]) > limit:
                return True
        return False

    def _reaches_unsafe_memo(
        self, state: tuple[float, float, float, float], action: int, gain: float, limit: float
    ) -> bool:
        # Along a trajectory the next query is usually at the first state q1 of one of
        # this query's rollouts (peek equals step bit for bit), and its rollout under the
        # controller's own action there is that rollout shifted by one: q2..qB are known
        # (B = backup steps = horizon - 1), one step gives q(B+1) and Euler's update the
        # last angle. The memo keeps the
        # latest rollouts' stepped states, keyed by their first state and matched bit
        # for bit, so the answer is the one a full rollout gives.
        sim = self._sim
        steps = self.horizon - 1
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
                # known[-1] is qB; one step from it under the rule, then Euler's angle.
                x, x_dot, theta, theta_dot = known[-1]
                more = sim._rollout_euler(
                    x, x_dot, theta, theta_dot,
                    force_mag if theta + gain * theta_dot > 0.0 else -force_mag,
                    1, gain, limit, trajectory,
                )
                first_unsafe = steps - 1 + more if more else 0
        else:
            if not -math.pi <= theta < math.pi:
                theta = sim._wrap(theta)
            trajectory = []
            first_unsafe = sim._rollout_euler(
                x, x_dot, theta, theta_dot, force, steps, gain, limit, trajectory
            )
        if trajectory:
            if len(memo) >= 6:  # the last three queries' rollouts or more
                del memo[next(iter(memo))]
            memo[trajectory[0]] = (first_unsafe, trajectory)
        return first_unsafe != 0
