"""Frames of the cart-pole: Gymnasium ``CartPole-v1``'s picture, drawn with numpy.

:class:`CartPoleRenderer` turns a state ``(x, x_dot, theta, theta_dot)`` into an RGB
frame of 600 x 400 pixels with Gymnasium's proportions and colours (a black 50 x 30
cart, a 10-pixel pole of ``2 * half_length`` metres in Gymnasium's tan, its blue axle,
the rail as a black line, ``600 / (2 * x_limit)`` pixels per metre). Two things differ,
both for pictures of a shield: the rail runs through the middle of the frame, so that
the full setup's pole is seen whole when it hangs down; and the unsafe set is shown --
thin red lines at +-``unsafe_angle`` from the axle (grey ones at +-``crib_angle`` in
the controlled setup), and the pole turns red while ``|theta| > unsafe_angle``.

The frame is drawn from the state alone (never from the pymunk bodies), so rendering
cannot change a step. Cost: see ``shieldkit.envs._draw`` and
``tests/benchmarks/test_bench_render.py``.
"""

from __future__ import annotations

import math

import numpy as np

from shieldkit.envs._draw import canvas, fill_circle, fill_polygon, fill_rect, segment
from shieldkit.envs.cartpole.params import CartPoleParams

__all__ = ["CartPoleRenderer"]

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
POLE = (202, 152, 101)  # Gymnasium's
AXLE = (129, 132, 203)  # Gymnasium's
UNSAFE = (214, 39, 40)
UNSAFE_LINE = (240, 150, 150)
CRIB_LINE = (170, 170, 170)


class CartPoleRenderer:
    """Draws cart-pole states as RGB frames (numpy only).

    Parameters
    ----------
    params : CartPoleParams
        Lengths and limits (``x_limit`` fixes the scale, ``half_length`` the pole,
        ``unsafe_angle`` and ``crib_angle`` the marks).
    setup : {"full", "controlled"}
        The controlled setup also marks the crib's limits.
    width, height : int
        Frame size in pixels (Gymnasium's 600 x 400).
    """

    def __init__(self, params: CartPoleParams, setup: str, width: int = 600,
                 height: int = 400) -> None:
        self.params = params
        self.setup = setup
        self.width = width
        self.height = height
        self.scale = width / (2.0 * params.x_limit)  # pixels per metre
        self.pole_width = 10.0
        self.pole_length = self.scale * 2.0 * params.half_length
        self.cart_width, self.cart_height = 50.0, 30.0
        self.rail_row = height / 2.0
        # Gymnasium puts the axle a quarter of the cart's height above the rail.
        self.axle_row = self.rail_row - self.cart_height / 4.0
        self._background = canvas(height, width, WHITE)
        fill_rect(self._background, self.rail_row - 0.5, 0, self.rail_row + 0.5, width, BLACK)
        marks = [(params.unsafe_angle, UNSAFE_LINE)]
        if setup == "controlled":
            marks.append((params.crib_angle, CRIB_LINE))
        # The marks move with the cart only: drawn once about the frame's centre, kept as
        # pixels, and shifted by whole pixels per frame (a line costs ~0.1 ms to draw).
        sketch = canvas(height, width, WHITE)
        centre = width / 2.0
        for angle, color in marks:
            for sign in (-1.0, 1.0):
                end = (centre + self.pole_length * math.sin(sign * angle),
                       self.axle_row - self.pole_length * math.cos(sign * angle))
                segment(sketch, (centre, self.axle_row), end, 1.5, color)
        rows, cols = np.nonzero((sketch != 255).any(axis=2))
        self._mark_rows, self._mark_cols = rows, cols
        self._mark_colors = sketch[rows, cols]

    def frame(self, state: tuple[float, float, float, float]) -> np.ndarray:
        """The picture of ``state`` (m, m/s, rad, rad/s): uint8 array (height, width, 3)."""
        x, _, theta, _ = state
        out = self._background.copy()
        cart_x = x * self.scale + self.width / 2.0
        cols = self._mark_cols + round(cart_x - self.width / 2.0)
        keep = (cols >= 0) & (cols < self.width)
        out[self._mark_rows[keep], cols[keep]] = self._mark_colors[keep]
        half_w, half_h = self.cart_width / 2.0, self.cart_height / 2.0
        fill_rect(out, self.rail_row - half_h, cart_x - half_w, self.rail_row + half_h,
                  cart_x + half_w, BLACK)
        # The pole's rectangle: from half its width behind the axle to its length, along
        # the direction theta from upright (x to the right, rows down).
        ux, uy = math.sin(theta), -math.cos(theta)
        nx, ny = -uy * self.pole_width / 2.0, ux * self.pole_width / 2.0
        back = self.pole_width / 2.0
        front = self.pole_length - self.pole_width / 2.0
        bx, by = cart_x - ux * back, self.axle_row - uy * back
        fx, fy = cart_x + ux * front, self.axle_row + uy * front
        color = UNSAFE if abs(theta) > self.params.unsafe_angle else POLE
        fill_polygon(out, [(bx + nx, by + ny), (fx + nx, fy + ny), (fx - nx, fy - ny),
                           (bx - nx, by - ny)], color)
        fill_circle(out, cart_x, self.axle_row, self.pole_width / 2.0, AXLE)
        return out
