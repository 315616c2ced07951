"""The cart-pole's constants and the checks of what a user passes in.

:class:`CartPoleParams` holds every physical and task constant (defaulting to Gymnasium's
``CartPole-v1``); :data:`SETUPS`, :data:`CRIB_TOLERANCE` and :data:`SAMPLE_BOUNDS` are the
module-level facts that other parts of shieldkit (verification, experiments, property
tests) import rather than restate. The private helpers validate setups, parameters,
states and actions at the public boundary, with messages that name the argument, give
the value and say what was expected.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldkit.errors import InvalidInputError

__all__ = ["CRIB_TOLERANCE", "SAMPLE_BOUNDS", "SETUPS", "CartPoleParams"]

SETUPS = ("full", "controlled")
"""The two setups: the pole free over +-180 degrees, or bounded by the crib."""

CRIB_TOLERANCE = 0.1
"""rad: how far the angle may overshoot ``crib_angle`` in the controlled setup.

The rotary limit corrects velocities after positions have moved, so the angle can pass
the limit by up to one step's rotation. Measured maximum under random actions with the
default parameters: 0.087 rad (5.0 degrees) over 50 000 steps; it is removed in the next
step (the crib's error bias is 0).
"""

SAMPLE_BOUNDS = ((-2.4, -3.0, -math.pi, -4.0), (2.4, 3.0, math.pi, 4.0))
"""``(low, high)``: the box of states from which checks of the cart-pole sample.

Each bound is a tuple of four floats for ``(x, x_dot, theta, theta_dot)`` in (m, m/s,
rad, rad/s). ``x`` spans the rail within Gymnasium's ``x_limit`` (2.4 m), the angle its
whole range [-pi, pi], and the velocities the range a balancing episode reaches
(``theta_dot`` as the paper's Table I bins it, [-4, 4] rad/s). Verification, the
experiments' certification and the property tests draw their states from this box;
import it from here instead of writing the numbers again.
"""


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


def _bits(values: tuple[float, ...]) -> bytes:
    """The bit patterns of some floats: equal iff the floats are the same, signed zeros
    and NaN payloads included (``==`` says ``-0.0 == 0.0``)."""
    return struct.pack(f"{len(values)}d", *values)
