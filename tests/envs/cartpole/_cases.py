"""Helpers shared by the cart-pole tests."""

from __future__ import annotations

import math

import numpy as np

SETUPS = ("full", "controlled")


def random_states(rng, n, *, theta=math.pi, velocity=3.0):
    """Return an ndarray of shape (n, 4): x in [-2, 2] m, |theta| <= ``theta`` rad and
    both velocities within +-``velocity``."""
    return rng.uniform([-2, -velocity, -theta, -velocity], [2, velocity, theta, velocity], (n, 4))


def bits(values):
    """The bytes of some floats as float64: equal iff equal to the bit (signed zeros too)."""
    return np.asarray(values, dtype=np.float64).tobytes()
