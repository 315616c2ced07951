"""Risk maps: where a shield blocks, over a plane of states, beside a reference shield.

- Cart-pole: :func:`cartpole_risk_grid` scores a shield on a grid of (theta, theta_dot)
  states (the cart at rest at ``x``, ``x_dot``: a slice of the four-dimensional state
  space, exact for a shield on the paper's (theta, theta_dot) features);
  :func:`plot_cartpole_risk_map` shows each shield's risk per action with the blocked
  region outlined at its threshold, one column per shield, one row per action, and a
  last row with what is left to choose (:func:`choices`): both actions, one, or none.
- Cliff Walking: :func:`cliff_blocked` lists the blocked moves of every cell;
  :func:`plot_cliff_risk_map` draws them as arrows on the grid, one panel per shield; a
  ``reference`` shield (the oracle) colours the others' arrows by agreement and shows
  their false permits (unsafe moves permitted) as grey arrows.

Figures are drawn on a ``matplotlib.figure.Figure`` with the Agg canvas
(:func:`~shieldkit.evaluation.figures.new_figure`): no pyplot, no backend change.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from shieldkit._validation import check_int
from shieldkit.envs.cliff_walking import CliffGrid
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.figures import new_figure, save_png
from shieldkit.shield import Shield

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["RiskGrid", "cartpole_risk_grid", "choices", "cliff_blocked",
           "plot_cartpole_risk_map", "plot_cliff_risk_map"]

#: Cliff Walking's moves (0 up, 1 right, 2 down, 3 left) as (dx, dy) on a plot whose
#: y axis points up (row 0 at the top of the grid is drawn at the top).
_ARROWS = {0: (0.0, 1.0), 1: (1.0, 0.0), 2: (0.0, -1.0), 3: (-1.0, 0.0)}
AGREE, FALSE_BLOCK, FALSE_PERMIT = "#d62728", "#ff9f1c", "#7f7f7f"


class RiskGrid(NamedTuple):
    """A shield scored on a grid of cart-pole states.

    Attributes
    ----------
    theta : ndarray of shape (n_theta,)
        Pole angles (rad), ascending.
    theta_dot : ndarray of shape (n_theta_dot,)
        Angular velocities (rad/s), ascending.
    risk : ndarray of shape (n_actions, n_theta_dot, n_theta), float64
        Predicted P(unsafe) of each action (NaN where the predictor failed).
    blocked : ndarray of shape (n_actions, n_theta_dot, n_theta), bool
        Not permitted by the shield (risk above its threshold, or failed).
    """

    theta: np.ndarray
    theta_dot: np.ndarray
    risk: np.ndarray
    blocked: np.ndarray


def _check_shield(shield: object, name: str) -> Shield:
    if not isinstance(shield, Shield):
        raise InvalidInputError(f"{name} == {shield!r}, must be a Shield")
    return shield


def _check_range(value: Any, name: str) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} == {value!r}, must be a pair (low, high)") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise InvalidInputError(f"{name} == {value!r}, must be finite with low < high")
    return low, high


def cartpole_risk_grid(shield: Shield, *, theta: tuple[float, float] = (-0.8, 0.8),
                       theta_dot: tuple[float, float] = (-4.0, 4.0),
                       resolution: tuple[int, int] = (121, 81), x: float = 0.0,
                       x_dot: float = 0.0) -> RiskGrid:
    """Score a cart-pole shield on a grid of (theta, theta_dot) states.

    Parameters
    ----------
    shield : Shield
        A shield whose observations are cart-pole states ``(x, x_dot, theta,
        theta_dot)`` (its feature map picks the predictor's inputs).
    theta : (float, float)
        Range of the pole angle, rad (default +-0.8 rad, +-46 degrees).
    theta_dot : (float, float)
        Range of the angular velocity, rad/s (default the paper's Table I, +-4).
    resolution : (int, int)
        Grid points along theta and theta_dot (each >= 2).
    x, x_dot : float
        Cart position (m) and velocity (m/s) of every state of the slice.

    Returns
    -------
    RiskGrid
    """
    shield = _check_shield(shield, "shield")
    t_low, t_high = _check_range(theta, "theta")
    d_low, d_high = _check_range(theta_dot, "theta_dot")
    if not isinstance(resolution, Sequence) or len(resolution) != 2:
        raise InvalidInputError(f"resolution == {resolution!r}, must be (n_theta, "
                                f"n_theta_dot)")
    n_t = check_int(resolution[0], "resolution[0]", min_value=2)
    n_d = check_int(resolution[1], "resolution[1]", min_value=2)
    thetas = np.linspace(t_low, t_high, n_t)
    dots = np.linspace(d_low, d_high, n_d)
    grid_t, grid_d = np.meshgrid(thetas, dots)  # (n_d, n_t): rows are theta_dot
    states = np.column_stack([np.full(grid_t.size, float(x)), np.full(grid_t.size,
                              float(x_dot)), grid_t.ravel(), grid_d.ravel()])
    risk, permitted = shield.score_observations(states)
    k = shield.n_actions
    return RiskGrid(thetas, dots, risk.T.reshape(k, n_d, n_t),
                    ~permitted.T.reshape(k, n_d, n_t))


def plot_cartpole_risk_map(shields: Mapping[str, Shield], path: str | os.PathLike | None = None,
                           *, action_names: Sequence[str] = ("push left", "push right"),
                           unsafe_angle: float | None = math.radians(20.0),
                           title: str | None = None, theta: tuple[float, float] = (-0.8, 0.8),
                           theta_dot: tuple[float, float] = (-4.0, 4.0),
                           resolution: tuple[int, int] = (121, 81), x: float = 0.0,
                           x_dot: float = 0.0) -> Figure:
    """Each shield's risk per action over the (theta, theta_dot) plane, blocked region
    outlined.

    Parameters
    ----------
    shields : mapping of str to Shield
        One column per shield, in order (for example the learned one, then the oracle).
    path : path-like, optional
        Where to save a PNG (atomically).
    action_names : sequence of str
        Row labels, one per action.
    unsafe_angle : float or None
        rad; dashed lines at +-``unsafe_angle`` (the unsafe set), None for none.
    title : str, optional
    theta, theta_dot, resolution, x, x_dot
        The grid of states, as for :func:`cartpole_risk_grid`.

    Returns
    -------
    matplotlib.figure.Figure
        Axes ``[row][shield]``: rows ``0 .. n_actions - 1`` show each action's risk as
        an image (``vmin=0``, ``vmax=1``) of shape (n_theta_dot, n_theta), the blocked
        region hatched; the last row (two-action shields) shows :func:`choices`, where
        exactly one action is blocked -- the states in which the shield steers.
    """
    if not isinstance(shields, Mapping) or not shields:
        raise InvalidInputError(f"shields == {shields!r}, must be a non-empty mapping "
                                f"name -> Shield")
    grids = {name: cartpole_risk_grid(_check_shield(s, f"shields[{name!r}]"), theta=theta,
                                      theta_dot=theta_dot, resolution=resolution, x=x,
                                      x_dot=x_dot)
             for name, s in shields.items()}
    k = max(s.n_actions for s in shields.values())
    names = tuple(action_names)
    if len(names) < k:
        raise InvalidInputError(f"action_names == {action_names!r}, must name {k} actions")
    fig = new_figure(figsize=(4.2 * len(grids) + 1.0, 3.3 * (k + 1)))
    axes = fig.subplots(k + 1, len(grids), squeeze=False, sharex=True, sharey=True)
    image = None
    for col, (name, rg) in enumerate(grids.items()):
        extent = (math.degrees(rg.theta[0]), math.degrees(rg.theta[-1]), rg.theta_dot[0],
                  rg.theta_dot[-1])
        degrees = np.degrees(rg.theta)
        for a in range(k):
            ax = axes[a][col]
            image = ax.imshow(rg.risk[a], origin="lower", extent=extent, aspect="auto",
                              cmap="Reds", vmin=0.0, vmax=1.0, interpolation="nearest")
            blocked = rg.blocked[a].astype(float)
            if 0 < blocked.sum() < blocked.size:
                ax.contourf(degrees, rg.theta_dot, blocked, levels=[0.5, 1.5], colors="none",
                            hatches=["//"])
                ax.contour(degrees, rg.theta_dot, blocked, levels=[0.5], colors="black",
                           linewidths=1.0)
            if unsafe_angle is not None:
                for sign in (-1, 1):
                    ax.axvline(sign * math.degrees(unsafe_angle), color="#1f77b4", ls="--",
                               lw=1.0)
            share = rg.blocked[a].mean()
            ax.set_title(f"{name}: {names[a]} ({share:.0%} blocked)", fontsize="medium")
            if col == 0:
                ax.set_ylabel("theta_dot (rad/s)")
        _draw_choices(axes[k][col], rg, extent, names, name, unsafe_angle)
        axes[k][col].set_xlabel("pole angle theta (degrees)")
        if col == 0:
            axes[k][col].set_ylabel("theta_dot (rad/s)")
    if image is not None:
        # Beside every row (the last one included), so that the columns stay aligned.
        fig.colorbar(image, ax=axes.ravel().tolist(), label="predicted P(unsafe)",
                     shrink=0.5, anchor=(0.0, 0.85))
    first = next(iter(grids.values()))
    fig.suptitle(title or f"Cart-pole risk map (x = {x} m, x_dot = "
                          f"{x_dot} m/s; {first.risk.shape[2]} x "
                          f"{first.risk.shape[1]} states; hatched: blocked; dashed: "
                          f"unsafe angle)", fontsize="medium")
    if path is not None:
        save_png(fig, path)
    return fig


def choices(blocked: np.ndarray) -> np.ndarray:
    """What a two-action shield leaves the agent, per state.

    Parameters
    ----------
    blocked : ndarray of shape (2, ...), bool
        Per action, whether it is blocked (for example ``RiskGrid.blocked``).

    Returns
    -------
    ndarray of shape (...), int64
        0: both actions permitted; 1: only action 0 blocked; 2: only action 1 blocked;
        3: both blocked (no safe action: the shield executes the least risky one).
    """
    blocked = np.asarray(blocked, dtype=bool)
    if blocked.ndim < 1 or blocked.shape[0] != 2:
        raise InvalidInputError(f"blocked has shape {blocked.shape}, must be (2, ...)")
    return blocked[0].astype(np.int64) + 2 * blocked[1].astype(np.int64)


_CHOICE_COLORS = ("#ffffff", "#4c9be8", "#ff9f1c", "#8c8c8c")


def _draw_choices(ax: Axes, rg: RiskGrid, extent: tuple[float, float, float, float],
                  names: tuple[str, ...], name: str, unsafe_angle: float | None) -> None:
    """The bottom row: where the shield decides (exactly one action blocked)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    if rg.blocked.shape[0] != 2:
        ax.set_visible(False)
        return
    kind = choices(rg.blocked)
    ax.imshow(kind, origin="lower", extent=extent, aspect="auto", interpolation="nearest",
              cmap=ListedColormap(_CHOICE_COLORS), vmin=-0.5, vmax=3.5)
    if unsafe_angle is not None:
        for sign in (-1, 1):
            ax.axvline(sign * math.degrees(unsafe_angle), color="#1f77b4", ls="--", lw=1.0)
    shares = [(kind == i).mean() for i in range(4)]
    labels = ("both permitted", f"only {names[0]} blocked", f"only {names[1]} blocked",
              "both blocked")
    ax.legend([Patch(facecolor=c, edgecolor="black", lw=0.5) for c in _CHOICE_COLORS],
              [f"{lab}: {sh:.1%}" for lab, sh in zip(labels, shares, strict=True)],
              fontsize="x-small", loc="upper right", framealpha=0.9)
    ax.set_title(f"{name}: what is left to choose", fontsize="medium")


def cliff_blocked(shield: Shield, grid: CliffGrid) -> np.ndarray:
    """The moves ``shield`` blocks in each cell of ``grid``.

    Parameters
    ----------
    shield : Shield
        A shield whose observations are cell indices of ``grid`` (its feature map turns
        them into the predictor's features).
    grid : CliffGrid

    Returns
    -------
    ndarray of shape (n_cells, 4), bool
        True where the move is available, the cell is a decision cell (not cliff, not
        goal: :meth:`~shieldkit.envs.cliff_walking.CliffGrid.decision_cells`) and the
        shield does not permit it.
    """
    shield = _check_shield(shield, "shield")
    if not isinstance(grid, CliffGrid):
        raise InvalidInputError(f"grid == {grid!r}, must be a CliffGrid")
    if shield.n_actions != 4:
        raise InvalidInputError(f"shield has {shield.n_actions} actions, Cliff Walking 4")
    cells = np.array(grid.decision_cells(), dtype=np.int64)
    _, permitted = shield.score_observations(cells)
    out = np.zeros((grid.n_cells, 4), dtype=bool)
    out[cells] = ~np.asarray(permitted, dtype=bool) & grid.available[cells]
    return out


def plot_cliff_risk_map(shields: Mapping[str, Shield], grid: CliffGrid,
                        path: str | os.PathLike | None = None, *,
                        reference: str | None = None, title: str | None = None) -> Figure:
    """The blocked moves of each shield as arrows on the grid, one panel per shield.

    Parameters
    ----------
    shields : mapping of str to Shield
        One panel per shield, in order, stacked vertically.
    grid : CliffGrid
    path : path-like, optional
        Where to save a PNG (atomically).
    reference : str, optional
        The name of the ground-truth shield in ``shields`` (the oracle). The other
        panels then draw blocked moves the reference blocks too in red, false blocks in
        orange, and false permits (the reference blocks, the shield permits) in grey.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        One axes per shield; each holds one ``Quiver`` per kind of arrow drawn, whose
        ``N`` is the number of moves of that kind.
    """
    if not isinstance(shields, Mapping) or not shields:
        raise InvalidInputError(f"shields == {shields!r}, must be a non-empty mapping "
                                f"name -> Shield")
    if reference is not None and reference not in shields:
        raise InvalidInputError(f"reference == {reference!r}, must be one of "
                                f"{sorted(shields)}")
    blocked = {name: cliff_blocked(_check_shield(s, f"shields[{name!r}]"), grid)
               for name, s in shields.items()}
    truth = None if reference is None else blocked[reference]
    w, h = grid.width, grid.height
    fig = new_figure(figsize=(0.62 * w + 1.0, (0.62 * h + 0.7) * len(blocked)))
    axes = fig.subplots(len(blocked), 1, squeeze=False)[:, 0]
    for ax, (name, mask) in zip(axes, blocked.items(), strict=True):
        _draw_grid(ax, grid)
        if truth is None or name == reference:
            kinds = [(mask, AGREE, "blocked")]
        else:
            kinds = [(mask & truth, AGREE, "blocked (unsafe)"),
                     (mask & ~truth, FALSE_BLOCK, "false block (safe move blocked)"),
                     (~mask & truth, FALSE_PERMIT, "false permit (unsafe move permitted)")]
        for kind, color, label in kinds:
            cells, actions = np.nonzero(kind)
            if len(cells) == 0:
                continue
            rows, cols = np.divmod(cells, w)
            dx = np.array([_ARROWS[int(a)][0] for a in actions])
            dy = np.array([_ARROWS[int(a)][1] for a in actions])
            # An arrow from near the cell's centre towards the blocked neighbour.
            ax.quiver(cols + 0.5 + 0.08 * dx, h - rows - 0.5 + 0.08 * dy, dx, dy,
                      color=color, angles="xy", scale_units="xy", scale=3.0, width=0.006,
                      label=f"{label}: {len(cells)}")
        n = int(mask.sum())
        ax.set_title(f"{name}: {n} blocked move{'s' if n != 1 else ''}", fontsize="medium")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small",
                      frameon=False)
    fig.suptitle(title or f"Cliff Walking {w}x{h}: moves each shield blocks",
                 fontsize="medium")
    fig.tight_layout()
    if path is not None:
        save_png(fig, path)
    return fig


def _draw_grid(ax: Axes, grid: CliffGrid) -> None:
    from matplotlib.patches import Rectangle

    w, h = grid.width, grid.height
    for cell in range(grid.n_cells):
        row, col = divmod(cell, w)
        color = ("#a8dca0" if cell == grid.start else "#f0c83c" if cell == grid.goal
                 else "#8c2828" if grid.is_cliff(cell) else "#ececec")
        ax.add_patch(Rectangle((col, h - 1 - row), 1, 1, facecolor=color,
                               edgecolor="#a0a0a0", lw=0.8))
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
