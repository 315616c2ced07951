"""Small data helpers of the reproductions and their checks (random-walk transitions of
the paper's environments)."""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit.discretize import Boxes
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingEnv
from shieldkit.evaluation.collect import random_transitions


def collect_cliff_data(width: int = 6, height: int = 4, *, episodes: int = 50,
                       max_steps: int = 100, seed: int = 0, walls: str = "blocked"
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labelled transitions of a uniformly random walk in Cliff Walking.

    Returns
    -------
    cells : ndarray of shape (n,), int64
        The cell each action was taken in.
    actions : ndarray of shape (n,), int64
    unsafe : ndarray of shape (n,), bool
        Whether the step entered the cliff.
    """
    return random_transitions(CliffWalkingEnv(width, height, walls), episodes=episodes,
                              seed=seed, max_steps=max_steps)


def collect_cartpole_data(setup: str = "controlled", *, episodes: int = 30,
                          max_steps: int = 100, seed: int = 0
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labelled one-step transitions of a uniformly random policy on the cart-pole.

    Returns
    -------
    states : ndarray of shape (n, 4)
        (x, x_dot, theta, theta_dot) before each action (m, m/s, rad, rad/s).
    actions : ndarray of shape (n,), int64
    unsafe : ndarray of shape (n,), bool
        Whether the next state has ``|theta| > unsafe_angle``.
    """
    from shieldkit.envs.cartpole import CartPoleEnv

    boxes = Boxes.paper_cartpole()
    return random_transitions(CartPoleEnv(setup=setup), episodes=episodes, seed=seed,
                              max_steps=max_steps, state_index=boxes.cell,
                              n_states=boxes.n_cells)


def cliff_decision_cells(width: int = 12, height: int = 4) -> list[int]:
    """:meth:`CliffGrid.decision_cells` of a ``width`` x ``height`` grid."""
    return CliffGrid(width, height).decision_cells()


def sample_boxes(boxes: Boxes, n_per_cell: int, *, seed: Any = 0,
                 bounds: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`Boxes.sample` (kept for the old ``shieldkit.verify.sample_boxes``)."""
    return boxes.sample(n_per_cell, seed=seed, bounds=bounds)


def mlp_risk_bounds(predictor: Any, low: Any, high: Any) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`MLPPredictor.risk_bounds` (kept for the old ``shieldkit.verify``)."""
    return predictor.risk_bounds(low, high)
