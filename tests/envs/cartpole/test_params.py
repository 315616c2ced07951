"""Tests of the cart-pole's constants and their validation."""

from __future__ import annotations

import math

import pytest

from shieldkit.envs.cartpole import SAMPLE_BOUNDS, SETUPS, CartPoleParams
from shieldkit.errors import InvalidInputError


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"substeps": 0}, "substeps == 0"),
        ({"substeps": 1.5}, "substeps == 1.5"),
        ({"cart_mass": -1.0}, "cart_mass == -1.0"),
        ({"dt": math.nan}, "dt == nan"),
        ({"gravity": -9.8}, "gravity == -9.8"),
        ({"crib_angle": 4.0}, "crib_angle == 4.0"),
        ({"unsafe_angle": 0.0}, "unsafe_angle == 0.0"),
        ({"x_limit": "2"}, "x_limit == '2'"),
    ],
)
def test_params_validation(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        CartPoleParams(**kwargs)


def test_defaults_are_gymnasium_cartpole_v1():
    params = CartPoleParams()
    assert (params.cart_mass, params.pole_mass, params.half_length) == (1.0, 0.1, 0.5)
    assert (params.gravity, params.dt, params.force_mag, params.x_limit) == (9.8, 0.02, 10.0, 2.4)
    assert params.pole_moment == pytest.approx(0.1 * 1.0**2 / 12)
    assert SETUPS == ("full", "controlled")


def test_sample_bounds():
    """The box checks sample from: (x, x_dot, theta, theta_dot) within the rail's limit,
    the whole angle range and the velocities of Table I."""
    low, high = SAMPLE_BOUNDS
    assert low == (-2.4, -3.0, -math.pi, -4.0)
    assert high == (2.4, 3.0, math.pi, 4.0)
    assert all(type(v) is float for v in low + high)
    assert high[0] == CartPoleParams().x_limit
