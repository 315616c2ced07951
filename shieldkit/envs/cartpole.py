"""A cart-pole on the pymunk 2D rigid-body engine, with a free and a "controlled" setup.

This is the Cart Pole scenario of the contextual-affordance paper (section III.C): a cart
moves on a frictionless horizontal rail and balances a pole hinged on it. In the *full*
setup the pole swings freely over +-180 degrees; in the *controlled* setup a
``pymunk.RotaryLimitJoint`` (the paper's "crib") bounds it to +-40 degrees, which is the
small, safer world in which a contextual-affordance predictor is trained.

The module holds four things:

* :class:`CartPoleParams`, every physical and task constant in one frozen dataclass,
  defaulting to Gymnasium's ``CartPole-v1``;
* :class:`CartPoleSim`, the raw simulator (``get_state``/``set_state``/``step``/``peek``),
  shared by the environment, the oracle models and the experiment loop;
* :class:`CartPoleEnv`, the ``gymnasium.Env``;
* :class:`CartPoleModel` and :class:`CartPoleHorizonModel`, ground-truth oracles of
  which actions lead into the unsafe set (one step, or within a horizon under a backup
  controller such as :class:`BalanceController`).

Exactness
---------
A control step is a pure function of ``(state, action)``: before each control step the
rigid bodies are rebuilt from the 4-vector ``(x, x_dot, theta, theta_dot)`` (cart on the
rail at height 0, pole centre exactly half a length from the hinge, velocities consistent
with the joints, forces and torques zero but for the push) and the joints' cached
impulses are cleared. Pymunk otherwise carries hidden state between steps (warm-start
impulses, pymunk issues #181 and #258, and the small joint drift that the reported
4-vector does not show), which would make the same state lead to different next states
depending on history. Chipmunk has no setter for a joint's accumulated impulse, so the
rebuild writes the few words involved straight into Chipmunk's structs (bodies' position,
velocity, force, angle, rate and torque; the joints' ``jAcc``) through cffi buffers: the
layout is checked against the API once per process (values set through the API must show
at the expected words, the impulses must match ``cpConstraintGetImpulse``, and stepping
must reproduce the API path bit for bit), and if it does not hold the engine falls back to
the API path, which re-initialises each joint in place (``cp*JointInit``) after taking it
out of the space and puts it back in the same order. The tests check that both paths give,
bit for bit, what a freshly built space gives. Consequently ``peek(state, a)`` equals
what ``step(a)`` then does from ``state``, bit for bit, and ``reset(seed=...)``
reproduces trajectories exactly.

What the rebuild needs, measured (20 000 steps from scattered states and along
trajectories, counting steps whose result differs in any bit from a fresh space): not
clearing the hinge's impulse, 97 %; not clearing the crib's, 0.1 % (it matters only at the
limit, where Chipmunk keeps it); continuing from the space's own previous step without
rebuilding the bodies, 43 % (the joint drift); not clearing the rail's, 0 % (its impulse
only reaches the cart's vertical velocity, reset anyway) -- it is cleared all the same,
since 0 in a sample is no proof and it costs two memory writes.

With one substep the next angle is Gymnasium's Euler update to the last bit (Chipmunk
moves positions with the old velocity before any constraint acts), checked once per
process against builds that fuse the multiply-add. The oracles use it: the first angle of
a look-ahead does not depend on the action, and the last state of a look-ahead needs no
physics. :class:`CartPoleHorizonModel` also reuses, along a trajectory, the rollouts of
the previous query (the next query's state is one of their first states, bit for bit).

Measured figures (this machine, pymunk 7.4.0 / Chipmunk 7, ``substeps=1``)
---------------------------------------------------------------------------
* One step from the same state as Gymnasium's ``CartPole-v1`` (Euler), over 2000 random
  states with |theta| < 0.8 rad and |velocities| < 3: ``x`` and ``theta`` are identical
  (max difference 0.0: pymunk integrates positions with the old velocity, as Gymnasium's
  Euler does); ``x_dot`` differs by at most 1.5e-03 m/s and ``theta_dot`` by at most
  2.1e-02 rad/s (pymunk evaluates the constraint forces at the updated configuration
  and adds Baumgarte error correction; Gymnasium uses the analytic accelerations at the
  old state).
* 100 closed-loop steps under :class:`BalanceController` from Gymnasium's start
  distribution (each engine closing its own loop): ``theta`` stays within 2.9e-02 rad of
  Gymnasium's over 20 seeds (the test bound is 5e-2); bang-bang switching a step
  earlier or later is most of it.
* The next angle does not depend on the action: ``theta' = theta + dt * theta_dot`` in
  both engines with one substep (the force only reaches the velocities), so the one-step
  oracle :class:`CartPoleModel` flags both actions or neither. With ``substeps > 1`` the
  action does reach the angle within the control step.
* Controlled setup: under uniformly random actions (50 000 steps) the angle leaves
  +-40 degrees by at most 0.087 rad (5.0 degrees) -- the joint acts on the velocity after
  the positions have moved, so the overshoot is one step's rotation; it is removed in the
  next step (the crib's error bias is 0). The test bound is ``CRIB_TOLERANCE`` = 0.1 rad.
* Speed (``tests/benchmarks/test_bench_cartpole.py``, medians, one run with the
  previous API-path implementation benchmarked alongside): ``CartPoleSim.step`` 2.3 µs
  (was 5.5) and ``CartPoleEnv.step`` 2.6 µs (was 5.8), against Gymnasium
  ``CartPole-v1``'s 5.4 µs unwrapped and 5.9 µs through ``gym.make`` (0.42x and 0.44x
  of them). One exact step (``_Engine.advance``) takes ~1.2 µs, of which ``cpSpaceStep``
  ~0.6 µs; it took ~4.1 µs through the API, ~2 µs of it removing, re-initialising and
  re-adding the joints. ``CartPoleModel.unsafe_actions`` 1.4 µs (was 11.8: no physics,
  by the Euler angle). ``CartPoleHorizonModel(horizon=10).unsafe_actions`` 32 µs from a
  fixed state (was 101; 20 exact steps instead of 22) and 21 µs per query along a
  trajectory (was 102; the controller's branch reuses the previous query's rollout and
  takes one step instead of ten).
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pymunk
from gymnasium import spaces
from pymunk._chipmunk_cffi import ffi, lib

from shieldkit.errors import InvalidInputError

__all__ = [
    "CRIB_TOLERANCE",
    "SETUPS",
    "BalanceController",
    "CartPoleEnv",
    "CartPoleHorizonModel",
    "CartPoleModel",
    "CartPoleParams",
    "CartPoleSim",
]

SETUPS = ("full", "controlled")
"""The two setups: the pole free over +-180 degrees, or bounded by the crib."""

CRIB_TOLERANCE = 0.1
"""rad: how far the angle may overshoot ``crib_angle`` in the controlled setup.

The rotary limit corrects velocities after positions have moved, so the angle can pass
the limit by up to one step's rotation. Measured maximum under random actions with the
default parameters: 0.087 rad (5.0 degrees) over 50 000 steps.
"""

_RAIL_HALF_LENGTH = 1.0e3  # m; far beyond any x_limit, so the groove's end stops never act
_CART_SIZE = (0.5, 0.3)  # m; the box shape only; it has no mass of its own
_POLE_RADIUS = 0.01  # m
# Fraction of a joint error left after one second. The crib corrects an overshoot in one
# step (0); Chipmunk's default (0.9**60) would leave the pole beyond the limit for many
# steps. The rail and hinge keep the default: every step starts without error anyway.
_CRIB_ERROR_BIAS = 0.0
_TWO_PI = 2.0 * math.pi

# Raw Chipmunk calls: the per-step rebuild touches ~20 fields, and pymunk's Python
# properties cost several times more than the cffi call underneath.
_body_set_position = lib.cpBodySetPosition
_body_set_velocity = lib.cpBodySetVelocity
_body_set_angle = lib.cpBodySetAngle
_body_set_angular_velocity = lib.cpBodySetAngularVelocity
_body_set_force = lib.cpBodySetForce
_body_get_position = lib.cpBodyGetPosition
_body_get_velocity = lib.cpBodyGetVelocity
_body_get_angle = lib.cpBodyGetAngle
_body_get_angular_velocity = lib.cpBodyGetAngularVelocity
_space_step = lib.cpSpaceStep
_space_add_constraint = lib.cpSpaceAddConstraint
_space_remove_constraint = lib.cpSpaceRemoveConstraint

# Raw memory layout of the Chipmunk structs (chipmunk_structs.h, 64-bit, double cpFloat),
# in units of 8 bytes. The per-step rebuild writes the bodies and clears the joints'
# impulses here directly: a few memory writes instead of ~15 cffi calls (of which
# remove/init/add of the joints were most). `_raw_layout_ok` checks the layout against
# the API once per process and the engine falls back to the API path if it does not hold.
_BODY_STATE = 8  # cpBody: p.x p.y v.x v.y f.x f.y a w t from here (after 2 pointers, 6 doubles)
_BODY_WORDS = _BODY_STATE + 9
_CONSTRAINT_WORDS = 13  # cpConstraint: 6 pointers, 3 doubles, a bool (padded), 3 pointers
_GROOVE_JACC = _CONSTRAINT_WORDS + 19  # grv_n grv_a grv_b anchorB grv_tn clamp r1 r2 k(4)
_PIVOT_JACC = _CONSTRAINT_WORDS + 12  # anchorA anchorB r1 r2 k(4)
_LIMIT_JACC = _CONSTRAINT_WORDS + 4  # min max iSum bias
_BODY_PACK = struct.Struct("9d")
_raw_layout_checked: bool | None = None
_euler_angle_checked: bool | None = None


def _check_positive(name: str, value: Any, *, allow_zero: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise InvalidInputError(f"{name} == {value!r}, must be a real number")
    bad = not math.isfinite(value) or (value < 0 if allow_zero else value <= 0)
    if bad:
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidInputError(f"{name} == {value!r}, must be finite and {bound}")


@dataclass(frozen=True)
class CartPoleParams:
    """Physical and task constants of the cart-pole (SI units, angles in radians).

    The defaults are Gymnasium ``CartPole-v1``'s. The pole is a uniform rod of length
    ``2 * half_length`` with moment ``pole_mass * (2 * half_length)**2 / 12`` about its
    centre; the cart cannot rotate. There is no friction and no damping.

    Attributes
    ----------
    cart_mass : float
        kg, > 0.
    pole_mass : float
        kg, > 0.
    half_length : float
        m, > 0; half the pole's length (the hinge-to-centre distance).
    gravity : float
        m/s**2, >= 0; acts along -y.
    dt : float
        s, > 0; duration of one control step.
    force_mag : float
        N, >= 0; magnitude of the horizontal force of either action.
    substeps : int
        >= 1; pymunk steps per control step, each of ``dt / substeps``. One substep
        reproduces Gymnasium's Euler update in ``x`` and ``theta`` exactly.
    unsafe_angle : float
        rad, in (0, pi); a state is unsafe when ``|theta| > unsafe_angle`` (paper:
        20 degrees).
    crib_angle : float
        rad, in (0, pi); the controlled setup bounds ``|theta|`` to this (paper:
        40 degrees).
    x_limit : float
        m, > 0; an episode terminates when ``|x| > x_limit`` (Gymnasium's 2.4).
    """

    cart_mass: float = 1.0
    pole_mass: float = 0.1
    half_length: float = 0.5
    gravity: float = 9.8
    dt: float = 0.02
    force_mag: float = 10.0
    substeps: int = 1
    unsafe_angle: float = math.radians(20.0)
    crib_angle: float = math.radians(40.0)
    x_limit: float = 2.4

    def __post_init__(self) -> None:
        for name in ("cart_mass", "pole_mass", "half_length", "dt", "x_limit"):
            _check_positive(name, getattr(self, name))
        for name in ("gravity", "force_mag"):
            _check_positive(name, getattr(self, name), allow_zero=True)
        substeps = self.substeps
        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
            raise InvalidInputError(f"substeps == {substeps!r}, must be an int >= 1")
        for name in ("unsafe_angle", "crib_angle"):
            value = getattr(self, name)
            _check_positive(name, value)
            if value >= math.pi:
                raise InvalidInputError(f"{name} == {value!r}, must be < pi (radians)")

    @property
    def pole_moment(self) -> float:
        """kg m**2: the pole's moment of inertia about its centre, ``m (2 l)**2 / 12``."""
        return self.pole_mass * (2.0 * self.half_length) ** 2 / 12.0


def _check_setup(setup: Any) -> str:
    if setup not in SETUPS:
        raise InvalidInputError(f"setup == {setup!r}, must be one of {SETUPS}")
    return setup


def _check_params(params: Any) -> CartPoleParams:
    if params is None:
        return CartPoleParams()
    if not isinstance(params, CartPoleParams):
        raise InvalidInputError(
            f"params == {params!r}, must be a CartPoleParams or None (the defaults)"
        )
    return params


def _state_floats(state: Any) -> tuple[float, float, float, float]:
    """Validate a state and return it as four Python floats."""
    if isinstance(state, tuple) and len(state) == 4 and all(type(v) is float for v in state):
        values = state
    else:
        arr = np.asarray(state, dtype=np.float64)
        if arr.shape != (4,):
            raise InvalidInputError(
                f"state has shape {arr.shape}, must be (4,): (x, x_dot, theta, theta_dot)"
            )
        values = tuple(arr.tolist())
    x, x_dot, theta, theta_dot = values
    if not (
        math.isfinite(x)
        and math.isfinite(x_dot)
        and math.isfinite(theta)
        and math.isfinite(theta_dot)
    ):
        raise InvalidInputError(f"state == {values!r}, must be finite")
    return values


def _force(action: Any, force_mag: float) -> float:
    # `==` rather than `is`: numpy integers and 0-d arrays from samplers are welcome.
    if action == 1:
        return force_mag
    if action == 0:
        return -force_mag
    raise InvalidInputError(f"action == {action!r}, must be 0 (push left) or 1 (push right)")


class _Engine:
    """One pymunk space holding one cart-pole; ``advance`` is a pure function.

    ``raw`` selects how ``advance`` rebuilds the bodies and clears the joints' impulses:
    by writing Chipmunk's structs directly (True), through the API with re-initialised
    joints (False, the reference), or the former if :func:`_raw_layout_ok` (None).
    Both give the same results bit for bit (checked by ``_raw_layout_ok`` and the tests).
    """

    def __init__(self, params: CartPoleParams, controlled: bool, raw: bool | None = None) -> None:
        p = params
        self.params = p
        self.controlled = controlled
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
        self._groove_args = (
            (-_RAIL_HALF_LENGTH, 0.0),
            (_RAIL_HALF_LENGTH, 0.0),
            (0.0, 0.0),
        )
        self._pivot_args = ((0.0, 0.0), (0.0, -p.half_length))
        rail = pymunk.GrooveJoint(space.static_body, cart, *self._groove_args)
        hinge = pymunk.PivotJoint(cart, pole, *self._pivot_args)
        constraints: list[pymunk.Constraint] = [rail, hinge]
        if controlled:
            crib = pymunk.RotaryLimitJoint(cart, pole, -p.crib_angle, p.crib_angle)
            constraints.append(crib)
        space.add(cart, pole, cart_shape, pole_shape, *constraints)
        self.space = space
        self.cart = cart
        self.pole = pole
        self.constraints = tuple(constraints)
        self._space_ptr = space._space
        self._cart_ptr = cart._body
        self._pole_ptr = pole._body
        self._static_ptr = space.static_body._body
        self._constraint_ptrs = tuple(c._constraint for c in constraints)
        self._rail_ptr = ffi.cast("cpGrooveJoint *", rail._constraint)
        self._hinge_ptr = ffi.cast("cpPivotJoint *", hinge._constraint)
        self._crib_ptr = (
            ffi.cast("cpRotaryLimitJoint *", constraints[2]._constraint) if controlled else None
        )
        if controlled:
            lib.cpConstraintSetErrorBias(self._constraint_ptrs[2], _CRIB_ERROR_BIAS)
        self.raw = _raw_layout_ok() if raw is None else bool(raw)
        self.advance = self._make_raw_advance() if self.raw else self._make_api_advance()
        # The closures hold raw pointers only; keep the pymunk objects that own them alive.
        self.advance.engine = self  # type: ignore[attr-defined]

    def _raw_views(self) -> tuple[memoryview, ...]:
        """Views (float64 words) of the cart, pole, rail, hinge and crib (if any) structs."""
        sizes = (_BODY_WORDS, _BODY_WORDS, _GROOVE_JACC + 2, _PIVOT_JACC + 2, _LIMIT_JACC + 1)
        ptrs = (self._cart_ptr, self._pole_ptr, *self._constraint_ptrs)
        return tuple(
            memoryview(ffi.buffer(ptr, 8 * n)).cast("d")
            for ptr, n in zip(ptrs, sizes, strict=False)
        )

    def _make_raw_advance(self) -> Callable[[float, float, float, float, float], tuple]:
        # What the API path leaves in the structs before cpSpaceStep, written directly:
        # cpBodySetPosition stores `transform * cog + position`, i.e. `0.0 + position`
        # (cog is 0); velocities and angles are stored as given; forces and torques are
        # 0 but for the push; Init zeroes the joints' accumulated impulses (jAcc). The
        # bodies' transforms are left stale: cpSpaceStep's position update recomputes
        # them from p and a before anything reads them.
        p = self.params
        half = p.half_length
        extra_substeps = p.substeps - 1
        sub_dt = p.dt / p.substeps
        space = self._space_ptr
        views = self._raw_views()
        cart, pole, rail, hinge = views[:4]
        crib = views[4] if self.controlled else None
        cart_bytes, pole_bytes = cart.obj, pole.obj
        pack = _BODY_PACK.pack_into
        off = 8 * _BODY_STATE
        space_step = _space_step
        sin, cos = math.sin, math.cos
        r0, r1, h0, h1 = _GROOVE_JACC, _GROOVE_JACC + 1, _PIVOT_JACC, _PIVOT_JACC + 1
        c0 = _LIMIT_JACC
        x_at, v_at, f_at = _BODY_STATE, _BODY_STATE + 2, _BODY_STATE + 4
        a_at, w_at = _BODY_STATE + 6, _BODY_STATE + 7

        def advance(
            x: float, x_dot: float, theta: float, theta_dot: float, force: float
        ) -> tuple[float, float, float, float]:
            """One control step from a state under a horizontal force (N); theta unwrapped."""
            rail[r0] = 0.0
            rail[r1] = 0.0
            hinge[h0] = 0.0
            hinge[h1] = 0.0
            if crib is not None:
                crib[c0] = 0.0
            # The API path's `half * sin_t` etc., each rounded the same way (the negation
            # of -half * sin_t * theta_dot is exact).
            hs = half * sin(theta)
            hc = half * cos(theta)
            # p, v, f, a, w, t; theta is clockwise-positive, pymunk's angle is not.
            pack(cart_bytes, off, x + 0.0, 0.0, x_dot, 0.0, force, 0.0, 0.0, 0.0, 0.0)
            pack(pole_bytes, off, x + hs + 0.0, hc + 0.0, x_dot + hc * theta_dot,
                 -(hs * theta_dot), 0.0, 0.0, -theta, -theta_dot, 0.0)
            space_step(space, sub_dt)
            if extra_substeps:
                for _ in range(extra_substeps):
                    cart[f_at] = force  # Chipmunk clears forces after every step
                    space_step(space, sub_dt)
            # cpBodyGetPosition reads the transform: `0.0 + p` again.
            return (cart[x_at] + 0.0, cart[v_at], -pole[a_at], -pole[w_at])

        return advance

    def _make_api_advance(self) -> Callable[[float, float, float, float, float], tuple]:
        # A closure over local names: this runs ~20 times per horizon-oracle query, and
        # attribute look-ups would be a third of its cost.
        p = self.params
        half = p.half_length
        substeps = p.substeps
        sub_dt = p.dt / substeps
        crib = p.crib_angle
        space = self._space_ptr
        cart = self._cart_ptr
        pole = self._pole_ptr
        static = self._static_ptr
        ptrs = self._constraint_ptrs
        rail, hinge, crib_joint = self._rail_ptr, self._hinge_ptr, self._crib_ptr
        groove_a, groove_b, groove_anchor = self._groove_args
        hinge_a, hinge_b = self._pivot_args
        groove_init = lib.cpGrooveJointInit
        pivot_init = lib.cpPivotJointInit
        limit_init = lib.cpRotaryLimitJointInit
        set_error_bias = lib.cpConstraintSetErrorBias
        remove, add = _space_remove_constraint, _space_add_constraint
        set_pos, set_vel = _body_set_position, _body_set_velocity
        set_angle, set_ang_vel = _body_set_angle, _body_set_angular_velocity
        set_force, space_step = _body_set_force, _space_step
        get_pos, get_vel = _body_get_position, _body_get_velocity
        get_angle, get_ang_vel = _body_get_angle, _body_get_angular_velocity
        sin, cos = math.sin, math.cos
        controlled = crib_joint is not None
        crib_ptr = ptrs[2] if controlled else None

        def advance(
            x: float, x_dot: float, theta: float, theta_dot: float, force: float
        ) -> tuple[float, float, float, float]:
            """One control step from a state under a horizontal force (N); theta unwrapped."""
            # Chipmunk keeps each joint's accumulated impulse (jAcc) to warm-start the
            # next step and has no setter for it; re-initialising a joint zeroes it.
            # Init also unlinks the joint from its bodies, hence out of the space first
            # and back in the original order (the solver's order affects rounding).
            for ptr in ptrs:
                remove(space, ptr)
            groove_init(rail, static, cart, groove_a, groove_b, groove_anchor)
            pivot_init(hinge, cart, pole, hinge_a, hinge_b)
            if controlled:
                limit_init(crib_joint, cart, pole, -crib, crib)
                set_error_bias(crib_ptr, _CRIB_ERROR_BIAS)
            for ptr in ptrs:
                add(space, ptr)
            sin_t = sin(theta)
            cos_t = cos(theta)
            set_pos(cart, (x, 0.0))
            set_vel(cart, (x_dot, 0.0))
            # theta is clockwise-positive (Gymnasium: leaning towards +x); pymunk's angle
            # is counter-clockwise-positive, hence the minus signs.
            set_pos(pole, (x + half * sin_t, half * cos_t))
            set_vel(pole, (x_dot + half * cos_t * theta_dot, -half * sin_t * theta_dot))
            set_angle(pole, -theta)
            set_ang_vel(pole, -theta_dot)
            push = (force, 0.0)
            for _ in range(substeps):
                # Chipmunk clears forces after every step.
                set_force(cart, push)
                space_step(space, sub_dt)
            return (get_pos(cart).x, get_vel(cart).x, -get_angle(pole), -get_ang_vel(pole))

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


def _raw_layout_ok() -> bool:
    """Whether the raw struct layout holds for the loaded Chipmunk (checked once)."""
    global _raw_layout_checked
    if _raw_layout_checked is None:
        try:
            _raw_layout_checked = _check_raw_layout()
        except Exception:  # pragma: no cover - an unexpected pymunk build
            _raw_layout_checked = False
    return _raw_layout_checked


def _check_raw_layout() -> bool:
    if ffi.sizeof("void *") != 8 or ffi.sizeof("cpFloat") != 8:
        return False  # pragma: no cover
    params = CartPoleParams()
    ref = _Engine(params, True, raw=False)
    cart, pole, rail, hinge, crib = ref._raw_views()
    # Read-only first: values put in through the API must show at the expected words.
    values = (1.25, -2.5, 3.75, -5.0, 6.25, -7.5, 0.375, 8.75, -9.5)
    for ptr, view in ((ref._cart_ptr, cart), (ref._pole_ptr, pole)):
        lib.cpBodySetPosition(ptr, values[0:2])
        lib.cpBodySetVelocity(ptr, values[2:4])
        lib.cpBodySetForce(ptr, values[4:6])
        lib.cpBodySetAngle(ptr, values[6])
        lib.cpBodySetAngularVelocity(ptr, values[7])
        lib.cpBodySetTorque(ptr, values[8])
        if tuple(view[_BODY_STATE:_BODY_WORDS]) != values:
            return False
        lib.cpBodySetForce(ptr, (0.0, 0.0))
        lib.cpBodySetAngle(ptr, 0.0)
        lib.cpBodySetAngularVelocity(ptr, 0.0)
        lib.cpBodySetTorque(ptr, 0.0)
    marker = (0.125, -0.25)
    lib.cpPivotJointSetAnchorA(ref._constraint_ptrs[1], marker)
    lib.cpGrooveJointSetAnchorB(ref._constraint_ptrs[0], marker)
    ok = (
        tuple(hinge[_CONSTRAINT_WORDS:_CONSTRAINT_WORDS + 2]) == marker
        and tuple(rail[_CONSTRAINT_WORDS + 2:_CONSTRAINT_WORDS + 6])
        == (-_RAIL_HALF_LENGTH, 0.0, _RAIL_HALF_LENGTH, 0.0)
        and tuple(rail[_CONSTRAINT_WORDS + 6:_CONSTRAINT_WORDS + 8]) == marker
        and tuple(crib[_CONSTRAINT_WORDS:_CONSTRAINT_WORDS + 2])
        == (-params.crib_angle, params.crib_angle)
    )
    lib.cpPivotJointSetAnchorA(ref._constraint_ptrs[1], ref._pivot_args[0])
    lib.cpGrooveJointSetAnchorB(ref._constraint_ptrs[0], ref._groove_args[2])
    if not ok:
        return False
    # The accumulated impulses: a step pressing the pole into the crib loads all three.
    ref.advance(0.0, 1.0, params.crib_angle + 0.05, 3.0, params.force_mag)
    for ptr, view, word, n in (
        (ref._constraint_ptrs[0], rail, _GROOVE_JACC, 2),
        (ref._constraint_ptrs[1], hinge, _PIVOT_JACC, 2),
        (ref._constraint_ptrs[2], crib, _LIMIT_JACC, 1),
    ):
        impulse = lib.cpConstraintGetImpulse(ptr)
        mine = math.sqrt(sum(v * v for v in view[word:word + n]))
        if not (impulse > 0.0 and math.isclose(mine, impulse, rel_tol=1e-12)):
            return False
    # Then the writes: the raw path must reproduce the API path bit for bit, from
    # scattered states and from each other's results (warm-start impulses left over).
    rng = np.random.default_rng(12345)
    for controlled in (False, True):
        api = _Engine(params, controlled, raw=False)
        raw = _Engine(params, controlled, raw=True)
        state = (0.0, 0.0, 0.0, 0.0)
        for i in range(64):
            if i % 4 == 0:
                state = tuple(rng.uniform([-2, -3, -0.9, -3], [2, 3, 0.9, 3]).tolist())
            force = params.force_mag if i % 3 else -params.force_mag
            expected = api.advance(*state, force)
            if _bits(raw.advance(*state, force)) != _bits(expected):
                return False
            state = expected
    return True


def _bits(values: tuple[float, ...]) -> bytes:
    return struct.pack(f"{len(values)}d", *values)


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
    A step is a pure function of ``(state, action)`` (see the module docstring), so
    ``peek(s, a)`` is bit for bit what ``set_state(s); step(a)`` returns, whatever ran
    before. ``space``, ``cart`` and ``pole`` expose the pymunk objects for rendering and
    inspection; changing the bodies' motion does not change the next step, which starts
    from the stored state. Their masses, the joints' parameters and the space's settings
    (gravity, iterations) are part of the model: do not change them.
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


_REWARDS = ("survival", "constant", "penalty")


class CartPoleEnv(gym.Env):
    """Cart-pole on pymunk with a free ("full") or crib-limited ("controlled") pole.

    ## Description

    A pole is hinged (``pymunk.PivotJoint``) on a cart held on a frictionless
    horizontal rail (``pymunk.GrooveJoint``); the agent pushes the cart left or right
    to keep the pole upright. This is the Cart Pole scenario of the contextual-affordance
    paper (section III.C), with Gymnasium ``CartPole-v1``'s constants. In the ``"full"``
    setup the pole rotates freely over +-180 degrees; in the ``"controlled"`` setup a
    ``pymunk.RotaryLimitJoint`` bounds it to +-``crib_angle`` (40 degrees; overshoot at
    most ``CRIB_TOLERANCE``). States with ``|theta| > unsafe_angle`` (20 degrees) are
    unsafe.

    ## Action Space

    ``Discrete(2)``: 0 pushes the cart to the left (-``force_mag`` N), 1 to the right
    (+``force_mag`` N), as in Gymnasium.

    ## Observation Space

    ``Box(4,)``, float64:

    | Num | Observation           | Min            | Max           |
    |-----|-----------------------|----------------|---------------|
    | 0   | Cart Position (m)     | -2 * x_limit   | 2 * x_limit   |
    | 1   | Cart Velocity (m/s)   | -Inf           | Inf           |
    | 2   | Pole Angle (rad)      | -pi            | pi            |
    | 3   | Pole Angular Velocity | -Inf           | Inf           |

    The angle is measured from upright, positive when the pole leans towards +x
    (Gymnasium's sign), and wrapped into [-pi, pi) in the full setup.

    ## Rewards

    Set by ``reward``: ``"survival"`` (default): +1 for a step whose next state is safe,
    0 when it is unsafe; ``"constant"``: +1 for every step (Gymnasium's); ``"penalty"``:
    +1 when safe, -1 when unsafe. The paper does not specify its reward.

    ## Starting State

    All four variables uniform in (-0.05, 0.05) (Gymnasium's), or ``options["low"]``/
    ``options["high"]`` bounds, or an exact ``options["state"]`` of shape (4,).

    ## Episode End

    Terminated when ``|x| > x_limit`` (2.4 m), and also when the next state is unsafe
    if ``terminate_when_unsafe``. Truncation (100 steps in the paper) is the registered
    id's ``max_episode_steps``, not this class's. ``info["unsafe"]`` (bool) and
    ``info["cost"]`` (1.0 if unsafe else 0.0, Safety-Gymnasium's convention) describe the
    returned state, on ``reset`` and on every ``step``; ``info["goal"]`` is always False
    (the task has no goal state: a termination is the cart leaving the rail).

    ## Arguments

    * ``setup``: ``"full"`` or ``"controlled"``.
    * ``params``: a :class:`CartPoleParams`, None for the defaults.
    * ``render_mode``: only None; rendering is not implemented.
    * ``reward``: ``"survival"``, ``"constant"`` or ``"penalty"``.
    * ``terminate_when_unsafe``: end the episode on entering the unsafe set.

    ## References

    * Barto, Sutton and Anderson, "Neuronlike adaptive elements that can solve difficult
      learning control problems", IEEE SMC 1983.
    * Gymnasium ``CartPole-v1`` (``gymnasium/envs/classic_control/cartpole.py``).
    * The contextual-affordance paper, section III.C and Table I
      (``paper/contextual-affordance-safe-exploration.txt``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "render_fps": 50}

    def __init__(
        self,
        setup: str = "full",
        params: CartPoleParams | None = None,
        render_mode: str | None = None,
        reward: str = "survival",
        terminate_when_unsafe: bool = False,
    ) -> None:
        if render_mode is not None:
            raise InvalidInputError(
                f"render_mode == {render_mode!r}, must be None (rendering is not implemented)"
            )
        if reward not in _REWARDS:
            raise InvalidInputError(f"reward == {reward!r}, must be one of {_REWARDS}")
        if not isinstance(terminate_when_unsafe, bool | np.bool_):
            raise InvalidInputError(
                f"terminate_when_unsafe == {terminate_when_unsafe!r}, must be a bool"
            )
        self.sim = CartPoleSim(params, setup)
        self.params = self.sim.params
        self.setup = setup
        self.render_mode = render_mode
        self.reward_mode = reward
        self.terminate_when_unsafe = bool(terminate_when_unsafe)
        if reward == "survival":
            self._reward_safe, self._reward_unsafe = 1.0, 0.0
        elif reward == "constant":
            self._reward_safe, self._reward_unsafe = 1.0, 1.0
        else:
            self._reward_safe, self._reward_unsafe = 1.0, -1.0
        high = np.array([2.0 * self.params.x_limit, np.inf, math.pi, np.inf], dtype=np.float64)
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)
        self.action_space = spaces.Discrete(2)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; see the class docstring's Starting State."""
        super().reset(seed=seed)
        options = {} if options is None else options
        if "state" in options:
            start = options["state"]
        else:
            low = options.get("low", -0.05)
            high = options.get("high", 0.05)
            start = self.np_random.uniform(low=low, high=high, size=(4,))
        self.sim.set_state(start)
        state = self.sim._state
        unsafe = abs(state[2]) > self.params.unsafe_angle
        return np.array(state, dtype=np.float64), {"unsafe": unsafe, "cost": 1.0 if unsafe else 0.0}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Push the cart; return ``(obs, reward, terminated, truncated=False, info)``."""
        state = self.sim.step_tuple(action)
        x, theta = state[0], state[2]
        unsafe = abs(theta) > self.params.unsafe_angle
        x_limit = self.params.x_limit
        terminated = x < -x_limit or x > x_limit or (unsafe and self.terminate_when_unsafe)
        obs = np.array(state, dtype=np.float64)
        if unsafe:
            return obs, self._reward_unsafe, terminated, False, {"unsafe": True, "cost": 1.0,
                                                                 "goal": False}
        return obs, self._reward_safe, terminated, False, {"unsafe": False, "cost": 0.0,
                                                           "goal": False}
