"""The engine: one pymunk space holding one cart-pole, with an exact, pure step.

Exactness
---------
A control step is a pure function of ``(state, action)``: before each control step the
rigid bodies are rebuilt from the 4-vector ``(x, x_dot, theta, theta_dot)`` (cart on the
rail at height 0, pole centre exactly half a length from the hinge, velocities consistent
with the joints, forces and torques zero but for the push) and the joints' cached
impulses are cleared. Pymunk otherwise carries hidden state between steps (warm-start
impulses, pymunk issues #181 and #258, and the small joint drift that the reported
4-vector does not show), which would make the same state lead to different next states
depending on history. Consequently ``CartPoleSim.peek(state, a)`` equals what ``step(a)``
then does from ``state``, bit for bit, and ``reset(seed=...)`` reproduces trajectories
exactly.

What the rebuild needs, measured (20 000 steps from scattered states and along
trajectories, counting steps whose result differs in any bit from a fresh space): not
clearing the hinge's impulse, 97 %; not clearing the crib's, 0.1 % (it matters only at the
limit, where Chipmunk keeps it); continuing from the space's own previous step without
rebuilding the bodies, 43 % (the joint drift); not clearing the rail's, 0 % (its impulse
only reaches the cart's vertical velocity, reset anyway) -- it is cleared all the same,
since 0 in a sample is no proof.

Two paths
---------
Chipmunk warm-starts each joint from its accumulated impulse and pymunk has no setter for
it, so the *public path* (pymunk's public API only) removes the joints from the space and
adds freshly constructed ``GrooveJoint``/``PivotJoint``/``RotaryLimitJoint`` objects
(a new joint starts with zero impulse) in the same order (the solver's order affects
rounding), sets the bodies through their properties and calls ``Space.step``. The *raw
path* (``shieldkit.envs.cartpole._chipmunk``) writes the same words straight into
Chipmunk's structs. Both give, bit for bit, what a freshly built space gives (the tests
check it, and the raw path's self-check checks it against the public path once per
process). The raw path is taken when pymunk's private module imports, its version is in
the verified range and the self-check passes; otherwise the public path is, with one
``RuntimeWarning`` per process saying why. ``SHIELDKIT_PYMUNK_PUBLIC=1`` in the
environment forces the public path, silently.

With one substep the next angle is Gymnasium's Euler update to the last bit (Chipmunk
moves positions with the old velocity before any constraint acts), checked once per
process by ``_euler_angle_ok()`` against builds that fuse the multiply-add.

Speed (this machine, pymunk 7.4.0 / Munk2D 2.4.1, ``substeps=1``, both paths timed
interleaved in one run): one ``advance`` takes ~1.4 µs on the raw path (full setup; 1.5
controlled), of which ``cpSpaceStep`` ~0.6 µs, and ~23 µs on the public path (28
controlled), 17x (19x): ~3.5 µs per joint constructed (and freed), ~3.5 µs removing and
re-adding them, ~0.5 µs per body property set. Through the environment it is 2.8 µs
against 25 µs per ``CartPoleEnv.step`` (9x), and 36 µs against 480 µs per
``CartPoleHorizonModel(horizon=10)`` query (13x).
"""

from __future__ import annotations

import math
import os
import threading
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pymunk

from shieldkit.envs.cartpole import _chipmunk
from shieldkit.envs.cartpole.params import CartPoleParams

__all__ = ["PUBLIC_ENV", "raw_path_status"]

PUBLIC_ENV = "SHIELDKIT_PYMUNK_PUBLIC"
"""Environment variable: set to ``1`` to force the public pymunk path (no warning)."""

_RAIL_HALF_LENGTH = 1.0e3  # m; far beyond any x_limit, so the groove's end stops never act
_CART_SIZE = (0.5, 0.3)  # m; the box shape only; it has no mass of its own
_POLE_RADIUS = 0.01  # m
# Fraction of a joint error left after one second. The crib corrects an overshoot in one
# step (0); Chipmunk's default (0.9**60) would leave the pole beyond the limit for many
# steps. The rail and hinge keep the default: every step starts without error anyway.
_CRIB_ERROR_BIAS = 0.0

Advance = Callable[[float, float, float, float, float], tuple[float, float, float, float]]

# Once per process: whether the raw path is usable, and if not why; and whether that
# was said.
_raw_status: tuple[bool, str] | None = None
_warned = False
_choice_lock = threading.Lock()  # engines built in several threads still check/warn once


class _Engine:
    """One pymunk space holding one cart-pole; ``advance`` is a pure function.

    Parameters
    ----------
    params : CartPoleParams
    controlled : bool
        Whether the crib (``RotaryLimitJoint`` at +-``crib_angle``) is in the space.
    raw : bool or None
        How ``advance`` rebuilds the bodies and clears the joints' impulses: by writing
        Chipmunk's structs directly (True; raises ``RuntimeError`` where the private
        module is unavailable), through pymunk's public API with fresh joints (False,
        the reference), or the former where :func:`raw_path_status` allows it (None).
        Both give the same results bit for bit.

    Attributes
    ----------
    advance : callable
        ``advance(x, x_dot, theta, theta_dot, force) -> (x, x_dot, theta, theta_dot)``,
        in (m, m/s, rad, rad/s) and N; one control step, theta not wrapped.
    raw : bool
        Which path ``advance`` takes.
    space, cart, pole : pymunk objects
        Showing the last step (or :meth:`place`).

    Notes
    -----
    Pickles and copies as its constructor arguments: a copy is a new space with the
    bodies at rest (``advance`` needs nothing else).
    """

    def __init__(self, params: CartPoleParams, controlled: bool, raw: bool | None = None) -> None:
        p = params
        self.params = p
        self.controlled = controlled
        self._raw_request = raw
        space = pymunk.Space()
        space.gravity = (0.0, -p.gravity)
        cart = pymunk.Body(p.cart_mass, math.inf)  # infinite moment: the cart cannot tilt
        pole = pymunk.Body(p.pole_mass, p.pole_moment)
        cart_shape = pymunk.Poly.create_box(cart, _CART_SIZE)
        pole_shape = pymunk.Segment(pole, (0.0, -p.half_length), (0.0, p.half_length), _POLE_RADIUS)
        shape_filter = pymunk.ShapeFilter(group=1)  # same group: cart and pole never collide
        cart_shape.filter = shape_filter
        pole_shape.filter = shape_filter
        pole.position = (0.0, p.half_length)
        self.space = space
        self.cart = cart
        self.pole = pole
        # The public path replaces the joints every step, in this list.
        self._joints: list[pymunk.Constraint] = self._new_joints()
        space.add(cart, pole, cart_shape, pole_shape, *self._joints)
        if raw is None:
            self.raw = _choose_raw()
        elif raw:
            if _chipmunk.lib is None and (reason := _chipmunk.load()) is not None:
                raise RuntimeError(f"raw=True, but the raw Chipmunk path is unavailable: {reason}")
            self.raw = True
        else:
            self.raw = False
        if self.raw:
            self.advance = _chipmunk.make_raw_advance(p, space, cart, pole, self._joints)
        else:
            self.advance = self._make_public_advance()
        # The raw closure holds raw pointers only; keep the pymunk objects that own them
        # alive as long as it.
        self.advance.engine = self  # type: ignore[attr-defined]

    def __reduce__(self) -> tuple[Any, ...]:
        # The space holds cffi pointers, which cannot be pickled; rebuild it.
        return (type(self), (self.params, self.controlled, self._raw_request))

    @property
    def constraints(self) -> tuple[pymunk.Constraint, ...]:
        """The rail, the hinge and (controlled setup) the crib now in the space."""
        return tuple(self._joints)

    def _new_joints(self) -> list[pymunk.Constraint]:
        """Fresh joints, with zero accumulated impulses: rail, hinge, crib (controlled)."""
        p = self.params
        cart, pole = self.cart, self.pole
        joints: list[pymunk.Constraint] = [
            pymunk.GrooveJoint(self.space.static_body, cart, (-_RAIL_HALF_LENGTH, 0.0),
                               (_RAIL_HALF_LENGTH, 0.0), (0.0, 0.0)),
            pymunk.PivotJoint(cart, pole, (0.0, 0.0), (0.0, -p.half_length)),
        ]
        if self.controlled:
            crib = pymunk.RotaryLimitJoint(cart, pole, -p.crib_angle, p.crib_angle)
            crib.error_bias = _CRIB_ERROR_BIAS
            joints.append(crib)
        return joints

    def _make_public_advance(self) -> Advance:
        # A closure over local names: this runs ~20 times per horizon-oracle query, and
        # attribute look-ups would add to its cost.
        p = self.params
        half = p.half_length
        substeps = p.substeps
        sub_dt = p.dt / substeps
        space, cart, pole = self.space, self.cart, self.pole
        joints = self._joints
        new_joints = self._new_joints
        remove, add, space_step = space.remove, space.add, space.step
        sin, cos = math.sin, math.cos
        zero = (0.0, 0.0)

        def advance(
            x: float, x_dot: float, theta: float, theta_dot: float, force: float
        ) -> tuple[float, float, float, float]:
            """One control step from a state under a horizontal force (N); theta unwrapped."""
            # Chipmunk keeps each joint's accumulated impulse to warm-start the next step
            # and pymunk has no setter for it: swap in new joints, in the same order.
            remove(*joints)
            joints[:] = new_joints()
            add(*joints)
            sin_t = sin(theta)
            cos_t = cos(theta)
            cart.position = (x, 0.0)
            cart.velocity = (x_dot, 0.0)
            cart.torque = 0.0
            # theta is clockwise-positive (Gymnasium: leaning towards +x); pymunk's angle
            # is counter-clockwise-positive, hence the minus signs.
            pole.position = (x + half * sin_t, half * cos_t)
            pole.velocity = (x_dot + half * cos_t * theta_dot, -half * sin_t * theta_dot)
            pole.angle = -theta
            pole.angular_velocity = -theta_dot
            pole.force = zero
            pole.torque = 0.0
            push = (force, 0.0)
            for _ in range(substeps):
                cart.force = push  # Chipmunk clears forces after every step
                space_step(sub_dt)
            return (cart.position.x, cart.velocity.x, -pole.angle, -pole.angular_velocity)

        return advance

    def place(self, x: float, x_dot: float, theta: float, theta_dot: float) -> None:
        """Show a state in the bodies (for inspection); ``advance`` does not need it."""
        half = self.params.half_length
        sin_t, cos_t = math.sin(theta), math.cos(theta)
        self.cart.position = (x, 0.0)
        self.cart.velocity = (x_dot, 0.0)
        self.pole.position = (x + half * sin_t, half * cos_t)
        self.pole.velocity = (x_dot + half * cos_t * theta_dot, -half * sin_t * theta_dot)
        self.pole.angle = -theta
        self.pole.angular_velocity = -theta_dot


def raw_path_status() -> tuple[bool, str]:
    """Whether the raw Chipmunk path is usable in this process, and if not why.

    Computed once per process: ``_chipmunk.load()`` (version range and private
    import), then ``_chipmunk.check_raw_layout()``. :data:`PUBLIC_ENV` is not
    consulted here.

    Returns
    -------
    (bool, str)
        ``(True, "")``, or ``(False, reason)`` with a sentence saying why.
    """
    global _raw_status
    if _raw_status is not None:
        return _raw_status
    with _choice_lock:
        if _raw_status is None:
            _raw_status = _compute_raw_status()
    return _raw_status


def _compute_raw_status() -> tuple[bool, str]:
    """:func:`raw_path_status`'s work, done once: the guarded import, then the check."""
    reason = _chipmunk.load()
    if reason is None:
        try:
            ok = _chipmunk.check_raw_layout(_Engine)
        except Exception as exc:  # an unexpected pymunk build: say so, run publicly
            reason = f"the raw struct layout self-check raised {exc!r}"
        else:
            if not ok:
                reason = f"the raw struct layout self-check failed on pymunk {pymunk.version}"
    return (True, "") if reason is None else (False, reason)


def _choose_raw() -> bool:
    """The path a new engine takes: raw unless forced public or unusable (warned once)."""
    global _warned
    if os.environ.get(PUBLIC_ENV) == "1":
        return False
    ok, reason = raw_path_status()
    if ok or _warned:
        return ok
    with _choice_lock:
        if _warned:
            return ok
        _warned = True
        warnings.warn(
            f"shieldkit.envs.cartpole: the fast raw-Chipmunk path is off ({reason}); the "
            f"cart-pole steps through pymunk's public API instead, with the same results "
            f"bit for bit but ~10-20x slower per step. Set {PUBLIC_ENV}=1 to choose this "
            f"path without this warning.",
            RuntimeWarning,
            stacklevel=3,
        )
    return ok


_euler_angle_checked: bool | None = None


def _euler_angle_ok() -> bool:
    """Whether one pymunk step moves the angle by exactly ``theta + dt * theta_dot``.

    Chipmunk's position update is ``a + (w + w_bias) * dt`` with ``w_bias`` 0, before
    any constraint acts, so with one substep the next angle is Gymnasium's Euler update
    to the last bit -- unless the C compiler fused the multiply-add (FMA), which this
    checks once per process on states that would show it.
    """
    global _euler_angle_checked
    if _euler_angle_checked is None:
        ok = True
        rng = np.random.default_rng(54321)
        for dt, controlled in ((0.02, False), (0.02, True), (0.01, False), (1.0 / 60.0, True)):
            engine = _Engine(CartPoleParams(dt=dt), controlled)
            for x, x_dot, theta, theta_dot in rng.uniform(-3.0, 3.0, (200, 4)).tolist():
                new_theta = engine.advance(x, x_dot, theta, 10.0 * theta_dot, 10.0)[2]
                ok = ok and new_theta == theta + dt * (10.0 * theta_dot)
        _euler_angle_checked = ok
    return _euler_angle_checked
