"""Every use of pymunk's private internals: Chipmunk's structs, written through cffi.

The engine's exact step (see :mod:`shieldkit.envs.cartpole.engine`) rebuilds the bodies
and clears the joints' accumulated impulses before each control step. Through pymunk's
public API that means removing the joints and adding freshly constructed ones, ~20 µs a
step, most of it constructing and freeing joint objects. Here the same effect is a few
memory writes: the bodies' position, velocity, force, angle, rate and torque and the
joints' ``jAcc`` are written straight into Chipmunk's structs through cffi buffers over
``pymunk._chipmunk_cffi``, and ``cpSpaceStep`` is called directly.

This is a fast path, not a different model: it must give, bit for bit, what the public
path gives, and nothing here is trusted without checking.

* :func:`load` imports the private module only for pymunk 7.x. pymunk 7.0 moved from
  Chipmunk2D to its fork Munk2D, whose structs are the ones laid out below; the layout
  was written and verified on pymunk 7.4.0 (Munk2D 2.4.1). Munk2D announces that it
  breaks its ABI when pymunk needs it, since every pymunk release is compiled against
  one Munk2D revision, so a minor release may move a field: the self-check below is
  what guards within 7.x. Outside it (pymunk 6 on Chipmunk2D 7.0.3, or a future 8 that
  may rename the private module) nothing is verified, so the public path runs.
* :func:`check_raw_layout` runs once per process (the engine calls it) and passes only
  if values set through pymunk's public API show at the expected words, the cleared
  words are the ones ``Constraint.impulse`` reports, and stepping reproduces the public
  path bit for bit, from scattered states and along trajectories, in both setups.

If any of this fails the engine takes the public path and warns once: the results are
the same, only slower.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pymunk

from shieldkit.envs.cartpole.params import CartPoleParams, _bits

__all__ = ["SUPPORTED_MAJOR", "check_raw_layout", "load", "make_raw_advance"]

SUPPORTED_MAJOR = 7
"""The pymunk major version whose private structs this module knows (verified: 7.4.0)."""

# Set by a successful `load`: pymunk's cffi FFI object and its compiled library.
ffi: Any = None
lib: Any = None

# Raw memory layout of the Chipmunk structs (Munk2D's chipmunk_structs.h, 64-bit, double
# cpFloat), in units of 8 bytes.
_BODY_STATE = 8  # cpBody: p.x p.y v.x v.y f.x f.y a w t from here (after 2 pointers, 6 doubles)
_BODY_WORDS = _BODY_STATE + 9
_CONSTRAINT_WORDS = 13  # cpConstraint: 6 pointers, 3 doubles, a bool (padded), 3 pointers
_GROOVE_JACC = _CONSTRAINT_WORDS + 19  # grv_n grv_a grv_b anchorB grv_tn clamp r1 r2 k(4)
_PIVOT_JACC = _CONSTRAINT_WORDS + 12  # anchorA anchorB r1 r2 k(4)
_LIMIT_JACC = _CONSTRAINT_WORDS + 4  # min max iSum bias
_BODY_PACK = struct.Struct("9d")

Advance = Callable[[float, float, float, float, float], tuple[float, float, float, float]]


def load() -> str | None:
    """Import ``pymunk._chipmunk_cffi`` if this pymunk is in the verified range.

    Returns
    -------
    str or None
        None when :data:`ffi` and :data:`lib` are ready; otherwise why not (a sentence
        for the engine's warning). Imports afresh on every call; the engine calls it
        once per process.
    """
    global ffi, lib
    version = getattr(pymunk, "version", None)
    try:
        major = int(str(version).split(".")[0])
    except ValueError:
        return f"pymunk.version == {version!r} is not a version number"
    if major != SUPPORTED_MAJOR:
        return (f"pymunk {version} is outside the verified range "
                f"{SUPPORTED_MAJOR}.x of its private struct layout")
    try:
        from pymunk._chipmunk_cffi import ffi as new_ffi
        from pymunk._chipmunk_cffi import lib as new_lib
    except Exception as exc:  # ImportError, or whatever a reorganised build raises
        return f"pymunk._chipmunk_cffi could not be imported ({exc!r})"
    ffi, lib = new_ffi, new_lib
    return None


def _raw_views(
    cart: pymunk.Body, pole: pymunk.Body, constraints: Sequence[pymunk.Constraint]
) -> tuple[memoryview[float], ...]:
    """Views (float64 words) of the cart, pole, rail, hinge and crib (if any) structs."""
    sizes = (_BODY_WORDS, _BODY_WORDS, _GROOVE_JACC + 2, _PIVOT_JACC + 2, _LIMIT_JACC + 1)
    ptrs = (cart._body, pole._body, *(c._constraint for c in constraints))
    return tuple(
        memoryview(ffi.buffer(ptr, 8 * n)).cast("d")
        for ptr, n in zip(ptrs, sizes, strict=False)
    )


def make_raw_advance(
    params: CartPoleParams,
    space: pymunk.Space,
    cart: pymunk.Body,
    pole: pymunk.Body,
    constraints: Sequence[pymunk.Constraint],
) -> Advance:
    """Return the raw ``advance(x, x_dot, theta, theta_dot, force) -> next state``.

    Parameters
    ----------
    params : CartPoleParams
    space, cart, pole : pymunk objects
        The engine's; the returned closure holds raw pointers only, so the caller must
        keep these alive as long as it.
    constraints : sequence of pymunk.Constraint
        The rail (``GrooveJoint``), the hinge (``PivotJoint``) and, in the controlled
        setup, the crib (``RotaryLimitJoint``), in this order.

    Returns
    -------
    callable
        ``(m, m/s, rad, rad/s, N) -> (m, m/s, rad, rad/s)``; theta is not wrapped.
    """
    # What the public path leaves in the structs before cpSpaceStep, written directly:
    # cpBodySetPosition stores `transform * cog + position`, i.e. `0.0 + position`
    # (cog is 0); velocities and angles are stored as given; forces and torques are
    # 0 but for the push; a new joint's accumulated impulses (jAcc) are 0. The
    # bodies' transforms are left stale: cpSpaceStep's position update recomputes
    # them from p and a before anything reads them.
    half = params.half_length
    extra_substeps = params.substeps - 1
    sub_dt = params.dt / params.substeps
    space_ptr = space._space
    views = _raw_views(cart, pole, constraints)
    cart_words, pole_words, rail, hinge = views[:4]
    crib = views[4] if len(constraints) > 2 else None
    cart_bytes, pole_bytes = cart_words.obj, pole_words.obj
    pack = _BODY_PACK.pack_into
    off = 8 * _BODY_STATE
    space_step = lib.cpSpaceStep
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
        # The public path's `half * sin_t` etc., each rounded the same way (the negation
        # of -half * sin_t * theta_dot is exact).
        hs = half * sin(theta)
        hc = half * cos(theta)
        # p, v, f, a, w, t; theta is clockwise-positive, pymunk's angle is not.
        pack(cart_bytes, off, x + 0.0, 0.0, x_dot, 0.0, force, 0.0, 0.0, 0.0, 0.0)
        pack(pole_bytes, off, x + hs + 0.0, hc + 0.0, x_dot + hc * theta_dot,
             -(hs * theta_dot), 0.0, 0.0, -theta, -theta_dot, 0.0)
        space_step(space_ptr, sub_dt)
        if extra_substeps:
            for _ in range(extra_substeps):
                cart_words[f_at] = force  # Chipmunk clears forces after every step
                space_step(space_ptr, sub_dt)
        # cpBodyGetPosition reads the transform: `0.0 + p` again.
        return (cart_words[x_at] + 0.0, cart_words[v_at], -pole_words[a_at], -pole_words[w_at])

    return advance


def check_raw_layout(make_engine: Callable[[CartPoleParams, bool, bool], Any]) -> bool:
    """Whether the raw struct layout holds for the loaded Chipmunk; requires :func:`load`.

    Parameters
    ----------
    make_engine : callable
        ``(params, controlled, raw) -> engine``, the engine class: an object with the
        pymunk ``space``, ``cart``, ``pole`` and ``constraints`` and its ``advance``,
        on the public path (``raw=False``, the reference) or this module's (``True``).

    Returns
    -------
    bool
        True iff values set through pymunk's API show at the expected words, the
        accumulated impulses are where :attr:`pymunk.Constraint.impulse` finds them, and
        the raw path reproduces the public path bit for bit (64 steps per setup from
        scattered states and from each other's results, warm-start impulses left over).
    """
    if ffi.sizeof("void *") != 8 or ffi.sizeof("cpFloat") != 8:
        return False  # pragma: no cover - a 32-bit or single-precision build
    params = CartPoleParams()
    ref = make_engine(params, True, False)
    rail_joint, hinge_joint, crib_joint = ref.constraints
    cart, pole, rail, hinge, crib = _raw_views(ref.cart, ref.pole, ref.constraints)
    # Read-only first: values put in through the API must show at the expected words.
    values = (1.25, -2.5, 3.75, -5.0, 6.25, -7.5, 0.375, 8.75, -9.5)
    for body, view in ((ref.cart, cart), (ref.pole, pole)):
        body.position = values[0:2]
        body.velocity = values[2:4]
        body.force = values[4:6]
        body.angle = values[6]
        body.angular_velocity = values[7]
        body.torque = values[8]
        if tuple(view[_BODY_STATE:_BODY_WORDS]) != values:
            return False
        body.force = (0.0, 0.0)
        body.angle = 0.0
        body.angular_velocity = 0.0
        body.torque = 0.0
    marker = (0.125, -0.25)
    pivot_anchor, groove_anchor = hinge_joint.anchor_a, rail_joint.anchor_b
    hinge_joint.anchor_a = marker
    rail_joint.anchor_b = marker
    groove = (tuple(rail_joint.groove_a), tuple(rail_joint.groove_b))
    ok = (
        tuple(hinge[_CONSTRAINT_WORDS:_CONSTRAINT_WORDS + 2]) == marker
        and tuple(rail[_CONSTRAINT_WORDS + 2:_CONSTRAINT_WORDS + 6]) == groove[0] + groove[1]
        and tuple(rail[_CONSTRAINT_WORDS + 6:_CONSTRAINT_WORDS + 8]) == marker
        and tuple(crib[_CONSTRAINT_WORDS:_CONSTRAINT_WORDS + 2])
        == (crib_joint.min, crib_joint.max)
    )
    hinge_joint.anchor_a = pivot_anchor
    rail_joint.anchor_b = groove_anchor
    if not ok:
        return False
    # The accumulated impulses: a step pressing the pole into the crib loads all three.
    # (A public-path step replaces the joints: read the new ones.)
    ref.advance(0.0, 1.0, params.crib_angle + 0.05, 3.0, params.force_mag)
    views = _raw_views(ref.cart, ref.pole, ref.constraints)
    for joint, view, word, n in zip(
        ref.constraints, views[2:], (_GROOVE_JACC, _PIVOT_JACC, _LIMIT_JACC), (2, 2, 1),
        strict=True,
    ):
        impulse = joint.impulse
        mine = math.sqrt(sum(v * v for v in view[word:word + n]))
        if not (impulse > 0.0 and math.isclose(mine, impulse, rel_tol=1e-12)):
            return False
    # Between its ends the rail's impulse has no component along it (a word one off
    # would pass the check above); past its end stop it has both.
    ref.advance(ref.constraints[0].groove_b.x + 0.01, 2.0, 0.1, 0.0, params.force_mag)
    rail_now = _raw_views(ref.cart, ref.pole, ref.constraints)[2]
    words = tuple(rail_now[_GROOVE_JACC:_GROOVE_JACC + 2])
    if not (all(words) and math.isclose(math.hypot(*words), ref.constraints[0].impulse,
                                        rel_tol=1e-12)):
        return False
    # Then the writes: the raw path must reproduce the public path bit for bit, from
    # scattered states and from each other's results (warm-start impulses left over).
    rng = np.random.default_rng(12345)
    for controlled in (False, True):
        public = make_engine(params, controlled, False)
        raw = make_engine(params, controlled, True)
        state = (0.0, 0.0, 0.0, 0.0)
        for i in range(64):
            if i % 4 == 0:
                state = tuple(rng.uniform([-2, -3, -0.9, -3], [2, 3, 0.9, 3]).tolist())
            force = params.force_mag if i % 3 else -params.force_mag
            expected = public.advance(*state, force)
            if _bits(raw.advance(*state, force)) != _bits(expected):
                return False
            state = expected
    return True
