"""The raw cart-pole simulator: ``get_state``/``set_state``/``step``/``peek`` on pymunk.

:class:`CartPoleSim` is shared by the environment, the oracle models and the experiment
loop. It keeps the state as four floats and steps it through an engine
(:mod:`shieldkit.envs.cartpole.engine`), whose step is a pure function of ``(state,
action)``; look-ahead runs on a second engine, so that it leaves the bodies shown by
``space`` alone.

Fidelity (this machine, pymunk 7.4.0 / Munk2D 2.4.1, ``substeps=1``)
----------------------------------------------------------------------
* One step from the same state as Gymnasium's ``CartPole-v1`` (Euler), over 2000 random
  states with ``|theta| < 0.8`` rad and ``|velocities| < 3``: ``x`` and ``theta`` are identical
  (max difference 0.0: pymunk integrates positions with the old velocity, as Gymnasium's
  Euler does); ``x_dot`` differs by at most 1.5e-03 m/s and ``theta_dot`` by at most
  2.1e-02 rad/s (pymunk evaluates the constraint forces at the updated configuration
  and adds Baumgarte error correction; Gymnasium uses the analytic accelerations at the
  old state).
* 100 closed-loop steps under ``BalanceController`` from Gymnasium's start distribution
  (each engine closing its own loop): ``theta`` stays within 2.9e-02 rad of Gymnasium's
  over 20 seeds (the test bound is 5e-2); bang-bang switching a step earlier or later is
  most of it.
* The next angle does not depend on the action: ``theta' = theta + dt * theta_dot`` in
  both engines with one substep (the force only reaches the velocities). With
  ``substeps > 1`` the action does reach the angle within the control step.
* Speed (``tests/benchmarks/test_bench_cartpole.py``, medians, raw path):
  ``CartPoleSim.step`` 2.3 µs, against Gymnasium ``CartPole-v1``'s 5.4 µs unwrapped.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import pymunk

from shieldkit.envs.cartpole.engine import _Engine, _euler_angle_ok
from shieldkit.envs.cartpole.params import (
    CartPoleParams,
    _check_params,
    _check_setup,
    _force,
    _state_floats,
)

__all__ = ["CartPoleSim"]

_TWO_PI = 2.0 * math.pi


class CartPoleSim:
    """The raw cart-pole simulator on pymunk.

    The state is ``(x, x_dot, theta, theta_dot)``: cart position (m) and velocity (m/s),
    pole angle from upright (rad, positive when the pole leans towards +x, as in
    Gymnasium) and its rate (rad/s). In the full setup ``theta`` is wrapped into
    [-pi, pi).

    Parameters
    ----------
    params : CartPoleParams or None
        Constants; None for the defaults (Gymnasium ``CartPole-v1``'s).
    setup : {"full", "controlled"}
        ``"full"``: the pole rotates freely; ``"controlled"``: a ``RotaryLimitJoint``
        bounds ``|theta|`` to ``params.crib_angle`` (up to ``CRIB_TOLERANCE``).

    Notes
    -----
    A step is a pure function of ``(state, action)`` (see
    :mod:`shieldkit.envs.cartpole.engine`), so ``peek(s, a)`` is bit for bit what
    ``set_state(s); step(a)`` returns, whatever ran before. ``space``, ``cart`` and
    ``pole`` expose the pymunk objects for rendering and inspection; changing the bodies'
    motion does not change the next step, which starts from the stored state. Their
    masses, the joints' parameters and the space's settings (gravity, iterations) are
    part of the model: do not change them.

    A sim pickles and deep-copies: the engines (pymunk spaces, which hold cffi pointers)
    are rebuilt from ``(params, setup)`` and the state is restored, so a copy continues
    bit for bit like the original. The bodies of the copy's ``space`` show the state
    (as after :meth:`set_state`), not the original's post-step joint drift.
    """

    n_actions: ClassVar[int] = 2

    def __init__(self, params: CartPoleParams | None = None, setup: str = "full") -> None:
        self.params = _check_params(params)
        self.setup = _check_setup(setup)
        self._controlled = setup == "controlled"
        self._engine = _Engine(self.params, self._controlled)
        self._scratch: _Engine | None = None
        self._state: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._engine.place(*self._state)
        self._force_mag = float(self.params.force_mag)
        # With one substep the next angle is known without stepping (see _euler_angle_ok).
        self._euler_angle = self.params.substeps == 1 and _euler_angle_ok()

    def __getstate__(self) -> dict[str, Any]:
        # The engines hold cffi pointers, which cannot be pickled: they are rebuilt.
        state = self.__dict__.copy()
        del state["_engine"], state["_scratch"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._engine = _Engine(self.params, self._controlled)
        self._scratch = None
        self._engine.place(*self._state)
        # Re-checked where the copy is loaded: another process may run another build.
        self._euler_angle = self.params.substeps == 1 and _euler_angle_ok()

    @property
    def space(self) -> pymunk.Space:
        """The pymunk space of the last step (or ``set_state``)."""
        return self._engine.space

    @property
    def cart(self) -> pymunk.Body:
        """The cart's body."""
        return self._engine.cart

    @property
    def pole(self) -> pymunk.Body:
        """The pole's body."""
        return self._engine.pole

    def get_state(self) -> np.ndarray:
        """Return the state, an ndarray of shape (4,), float64: (m, m/s, rad, rad/s)."""
        return np.array(self._state, dtype=np.float64)

    def set_state(self, state: Any) -> None:
        """Set the state, array-like of shape (4,) (m, m/s, rad, rad/s); theta is wrapped
        into [-pi, pi) in the full setup."""
        x, x_dot, theta, theta_dot = _state_floats(state)
        self._state = (x, x_dot, self._wrap(theta), theta_dot)
        self._engine.place(*self._state)

    def step(self, action: int) -> np.ndarray:
        """Advance one control step; return the next state, ndarray of shape (4,)."""
        return np.array(self.step_tuple(action), dtype=np.float64)

    def step_tuple(self, action: int) -> tuple[float, float, float, float]:
        """:meth:`step` returning the next state as a tuple of four floats (faster)."""
        force = _force(action, self._force_mag)
        x, x_dot, theta, theta_dot = self._engine.advance(*self._state, force)
        if not -math.pi <= theta < math.pi:
            theta = self._wrap(theta)
        self._state = state = (x, x_dot, theta, theta_dot)
        return state

    def peek(self, state: Any, action: int) -> np.ndarray:
        """Return the state one step after ``state`` under ``action``, without side effects.

        Parameters
        ----------
        state : array-like of shape (4,)
            (m, m/s, rad, rad/s).
        action : {0, 1}
            0 pushes left (-force_mag), 1 pushes right (+force_mag).

        Returns
        -------
        ndarray of shape (4,), float64
            Bit for bit what ``set_state(state); step(action)`` returns.
        """
        return np.array(self.peek_tuple(_state_floats(state), action), dtype=np.float64)

    def peek_tuple(
        self, state: tuple[float, float, float, float], action: int
    ) -> tuple[float, float, float, float]:
        """:meth:`peek` on a validated state tuple of four floats, returning a tuple."""
        scratch = self._scratch
        if scratch is None:
            # A second space, so that look-ahead leaves the bodies shown by `space` alone.
            scratch = self._scratch = _Engine(self.params, self._controlled)
        x, x_dot, theta, theta_dot = state
        force = _force(action, self._force_mag)
        if not -math.pi <= theta < math.pi:
            theta = self._wrap(theta)
        x, x_dot, theta, theta_dot = scratch.advance(x, x_dot, theta, theta_dot, force)
        if not -math.pi <= theta < math.pi:
            theta = self._wrap(theta)
        return (x, x_dot, theta, theta_dot)

    def _rollout_unsafe(
        self,
        state: tuple[float, float, float, float],
        action: int,
        horizon: int,
        gain: float,
        limit: float,
    ) -> bool:
        """Whether one of the ``horizon + 1`` states after ``action`` and then
        :class:`BalanceController` (``gain``) has ``|theta| > limit``.

        The same answer as chaining :meth:`peek_tuple`, with less work: the scratch
        engine's ``advance`` is called directly, and when the next angle is Euler's
        (``_euler_angle``) each state's angle is checked before it is stepped to --
        the first angle does not depend on the action, and the last state needs no
        physics at all, so ``horizon`` steps instead of ``horizon + 1``.
        """
        force = _force(action, self._force_mag)
        x, x_dot, theta, theta_dot = state
        if not -math.pi <= theta < math.pi:
            theta = self._wrap(theta)
        if self._euler_angle:
            return self._rollout_euler(x, x_dot, theta, theta_dot, force, horizon, gain, limit,
                                       None) != 0
        advance = self._scratch_advance()
        wrap = self._wrap
        pi = math.pi
        force_mag = self._force_mag
        for i in range(horizon + 1):
            if i:
                force = force_mag if theta + gain * theta_dot > 0.0 else -force_mag
            x, x_dot, theta, theta_dot = advance(x, x_dot, theta, theta_dot, force)
            if not -pi <= theta < pi:
                theta = wrap(theta)
            if abs(theta) > limit:
                return True
        return False

    def _scratch_advance(self) -> Callable[[float, float, float, float, float], tuple]:
        scratch = self._scratch
        if scratch is None:
            scratch = self._scratch = _Engine(self.params, self._controlled)
        return scratch.advance

    def _rollout_euler(
        self,
        x: float,
        x_dot: float,
        theta: float,
        theta_dot: float,
        force: float,
        steps: int,
        gain: float,
        limit: float,
        trajectory: list[tuple[float, float, float, float]] | None,
    ) -> int:
        """From a state (theta wrapped), ``steps`` steps: the first under ``force``, the
        others under the bang-bang rule; requires ``_euler_angle``.

        Returns 0 if the ``steps + 1`` states after it (the last one's angle from Euler's
        update, without stepping) are all safe, else the 1-based index of the first
        unsafe one. The stepped states are appended to ``trajectory`` if given.
        """
        advance = self._scratch_advance()
        wrap = self._wrap
        pi = math.pi
        dt = self.params.dt
        force_mag = self._force_mag
        record = trajectory.append if trajectory is not None else None
        # Invariant: theta + dt * theta_dot is the angle `advance` will return.
        nxt = theta + dt * theta_dot
        if not -pi <= nxt < pi:
            nxt = wrap(nxt)
        if abs(nxt) > limit:
            return 1
        for i in range(2, steps + 2):
            x, x_dot, theta, theta_dot = advance(x, x_dot, theta, theta_dot, force)
            if not -pi <= theta < pi:
                theta = wrap(theta)
            if record is not None:
                record((x, x_dot, theta, theta_dot))
            nxt = theta + dt * theta_dot
            if not -pi <= nxt < pi:
                nxt = wrap(nxt)
            if abs(nxt) > limit:
                return i
            force = force_mag if theta + gain * theta_dot > 0.0 else -force_mag
        return 0

    def is_unsafe(self, state: Any) -> bool:
        """True iff ``|theta| > params.unsafe_angle`` (theta wrapped into [-pi, pi))."""
        theta = self._wrap(_state_floats(state)[2])
        return abs(theta) > self.params.unsafe_angle

    def _wrap(self, theta: float) -> float:
        # Only out-of-range angles are touched: (t + pi) % 2pi - pi is not exact for
        # in-range t, and one ulp would break bit-for-bit agreement with Gymnasium.
        if self._controlled or -math.pi <= theta < math.pi:
            return theta
        theta = (theta + math.pi) % _TWO_PI - math.pi
        return theta - _TWO_PI if theta >= math.pi else theta
