"""Drawing into RGB frames with numpy alone, and the pygame window of ``"human"`` mode.

The environments' ``render_mode="rgb_array"`` frames are drawn here with numpy (filled
rectangles, convex polygons, discs): no pygame, no matplotlib, a few hundred
microseconds a frame. Each shape touches only the pixels of its bounding box, so the
cost grows with the shape, not the frame. A pixel is painted when its centre lies inside
the shape (no anti-aliasing). ``"human"`` mode shows the same frames in a pygame-ce
window (:class:`Window`), imported when the first window opens.

Frames are ``uint8`` arrays of shape (height, width, 3), row 0 at the top (Gymnasium's
``rgb_array`` convention).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

Color = tuple[int, int, int]

RENDER_INSTALL = "pip install 'shieldkit[render]'"


def canvas(height: int, width: int, color: Color) -> np.ndarray:
    """A new frame of one colour, uint8 array (height, width, 3)."""
    frame = np.empty((height, width, 3), dtype=np.uint8)
    frame[...] = color
    return frame


def fill_rect(frame: np.ndarray, top: float, left: float, bottom: float, right: float,
              color: Color) -> None:
    """Paint the pixels whose centres lie in ``[top, bottom) x [left, right)`` (pixels,
    may reach outside the frame)."""
    height, width = frame.shape[:2]
    r0 = max(0, math.ceil(top - 0.5))
    r1 = min(height, math.ceil(bottom - 0.5))
    c0 = max(0, math.ceil(left - 0.5))
    c1 = min(width, math.ceil(right - 0.5))
    if r0 < r1 and c0 < c1:
        frame[r0:r1, c0:c1] = color


def fill_polygon(frame: np.ndarray, points: Sequence[tuple[float, float]],
                 color: Color) -> None:
    """Paint a convex polygon given by its corners ``(x, y)`` (pixels: x to the right,
    y down), in either winding order."""
    pts = np.asarray(points, dtype=np.float64)
    height, width = frame.shape[:2]
    c0 = max(0, math.floor(pts[:, 0].min()))
    c1 = min(width, math.ceil(pts[:, 0].max()) + 1)
    r0 = max(0, math.floor(pts[:, 1].min()))
    r1 = min(height, math.ceil(pts[:, 1].max()) + 1)
    if c0 >= c1 or r0 >= r1:
        return
    xs = np.arange(c0, c1, dtype=np.float64)[None, :] + 0.5
    ys = np.arange(r0, r1, dtype=np.float64)[:, None] + 0.5
    # The signed area fixes the winding, so that "inside" is the same side of every edge.
    x, y = pts[:, 0], pts[:, 1]
    sign = 1.0 if np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) >= 0 else -1.0
    inside = np.ones((r1 - r0, c1 - c0), dtype=bool)
    for (ax, ay), (bx, by) in zip(pts, np.roll(pts, -1, axis=0), strict=True):
        inside &= sign * ((bx - ax) * (ys - ay) - (by - ay) * (xs - ax)) >= 0.0
    frame[r0:r1, c0:c1][inside] = color


def fill_circle(frame: np.ndarray, cx: float, cy: float, radius: float, color: Color) -> None:
    """Paint a disc of centre ``(cx, cy)`` and ``radius`` (pixels)."""
    height, width = frame.shape[:2]
    c0 = max(0, math.floor(cx - radius))
    c1 = min(width, math.ceil(cx + radius) + 1)
    r0 = max(0, math.floor(cy - radius))
    r1 = min(height, math.ceil(cy + radius) + 1)
    if c0 >= c1 or r0 >= r1:
        return
    xs = np.arange(c0, c1, dtype=np.float64)[None, :] + 0.5 - cx
    ys = np.arange(r0, r1, dtype=np.float64)[:, None] + 0.5 - cy
    frame[r0:r1, c0:c1][xs * xs + ys * ys <= radius * radius] = color


def segment(frame: np.ndarray, start: tuple[float, float], end: tuple[float, float],
            thickness: float, color: Color) -> None:
    """Paint a straight line of ``thickness`` pixels from ``start`` to ``end`` (x, y)."""
    (ax, ay), (bx, by) = start, end
    length = math.hypot(bx - ax, by - ay)
    if length == 0.0:
        return
    # The unit normal, scaled to half the thickness.
    nx, ny = -(by - ay) / length * thickness / 2, (bx - ax) / length * thickness / 2
    fill_polygon(frame, [(ax + nx, ay + ny), (bx + nx, by + ny), (bx - nx, by - ny),
                         (ax - nx, ay - ny)], color)


def import_pygame() -> Any:
    """pygame-ce, or an ImportError that says how to install it."""
    try:
        import pygame
    except ImportError as error:
        raise ImportError(
            f"render_mode='human' needs pygame-ce: {RENDER_INSTALL}") from error
    return pygame


class Window:
    """A pygame window that shows RGB frames at most ``fps`` times a second.

    Works like the window of Gymnasium's classic-control environments: opened on the
    first :meth:`show`, events pumped on every frame (so that the window stays
    responsive), closed by :meth:`close`. Not picklable (it holds pygame objects); the
    environments drop it when they are copied, and the copy opens its own.

    Parameters
    ----------
    title : str
        The window's caption.
    fps : float
        Frames per second (the environment's ``metadata["render_fps"]``).
    """

    def __init__(self, title: str, fps: float) -> None:
        self.title = title
        self.fps = fps
        self._pygame = import_pygame()
        self._screen: Any = None
        self._clock: Any = None

    def show(self, frame: np.ndarray) -> None:
        """Display ``frame`` (uint8 array (height, width, 3)) and wait for the frame rate."""
        pygame = self._pygame
        height, width = frame.shape[:2]
        if self._screen is None:
            pygame.display.init()
            pygame.display.set_caption(self.title)
            self._screen = pygame.display.set_mode((width, height))
            self._clock = pygame.time.Clock()
        surface = pygame.image.frombuffer(np.ascontiguousarray(frame).tobytes(),
                                          (width, height), "RGB")
        self._screen.blit(surface, (0, 0))
        pygame.event.pump()
        self._clock.tick(self.fps)
        pygame.display.flip()

    @property
    def is_open(self) -> bool:
        """Whether the window is on screen."""
        return self._screen is not None

    def close(self) -> None:
        """Close the window (a later :meth:`show` opens a new one)."""
        if self._screen is not None:
            self._pygame.display.quit()
            self._pygame.quit()
            self._screen = None
            self._clock = None
