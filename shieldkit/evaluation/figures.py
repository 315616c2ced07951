"""Figures like the paper's Fig. 5 and 6: mean over seeds with a min-max band.

Figures are drawn on a ``matplotlib.figure.Figure`` with the Agg canvas: nothing here
selects a backend or touches pyplot's global state, so drawing never changes the user's
matplotlib setup, and it works without a display.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldkit._io import atomic_write

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_LABELS = {"reward": "collected reward", "unsafe": "unsafe visits",
           "overrides": "shield overrides", "no_safe_action": "no-safe-action events",
           "goal": "goal reached", "steps": "steps", "gate_us": "gate time per step (µs)"}


def new_figure(**kwargs: Any) -> Figure:
    """A ``Figure`` attached to the Agg canvas (no pyplot, no display, no backend change)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(**kwargs)
    FigureCanvasAgg(figure)
    return figure


def save_png(figure: Figure, path: str | os.PathLike, *, dpi: int = 120) -> Path:
    """Save ``figure`` as a PNG, atomically (an interrupted run leaves no torn figure)."""
    return atomic_write(path, lambda handle: figure.savefig(handle, format="png", dpi=dpi))


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Moving average along the last axis over ``window`` episodes (shorter at the start:
    the mean of the episodes so far), so the curve keeps one point per episode."""
    values = np.asarray(values, dtype=np.float64)
    if window <= 1:
        return values
    cumsum = np.cumsum(values, axis=-1)
    out = np.empty_like(cumsum)
    out[..., :window] = cumsum[..., :window] / np.arange(1, min(window, values.shape[-1]) + 1)
    out[..., window:] = (cumsum[..., window:] - cumsum[..., :-window]) / window
    return out


def plot_curves(runs: dict[str, dict[str, np.ndarray]], path: str | os.PathLike | None = None,
                *, window: int = 10, metrics: Sequence[str] = ("reward", "unsafe"),
                title: str | None = None, baseline: str = "none") -> Figure:
    """One panel per metric; per shield the smoothed mean over seeds and a band from the
    smoothed per-seed minimum to maximum.

    Parameters
    ----------
    runs : dict
        ``runs[shield][metric]``: array of shape (n_seeds, n_episodes).
    path : path-like, optional
        Where to save a PNG.
    window : int
        Smoothing window in episodes.
    metrics : sequence of str
    title : str, optional
    baseline : str
        The unshielded run's name, drawn last, black and dashed.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = new_figure(figsize=(5.5 * len(metrics), 4))
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    # The baseline is drawn last so that a shield whose curve equals it (a one-step
    # cart-pole oracle) does not hide it.
    names = [n for n in runs if n != baseline] + ([baseline] if baseline in runs else [])
    n_seeds = 0
    for ax, metric in zip(axes, metrics, strict=True):
        for i, name in enumerate(names):
            curves = smooth(runs[name][metric], window)
            n_seeds = curves.shape[0]
            episodes = np.arange(1, curves.shape[1] + 1)
            # Shields with identical curves (oracle and an exact learned shield) would hide
            # each other: earlier ones are drawn wider, underneath, with other dashes.
            style = ({"color": "black", "ls": "--", "zorder": 5, "lw": 1.5} if name == baseline
                     else {"ls": ("-", "-.", ":", (0, (5, 1)))[i % 4],
                           "lw": max(3.2 - 0.45 * i, 1.2)})
            (line,) = ax.plot(episodes, curves.mean(axis=0), label=name, **style)
            ax.fill_between(episodes, curves.min(axis=0), curves.max(axis=0),
                            color=line.get_color(), alpha=0.12, lw=0)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"{_LABELS.get(metric, metric)} (window {window})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small")
    fig.suptitle(title or f"mean and min-max over {n_seeds} seeds")
    fig.tight_layout()
    if path is not None:
        save_png(fig, path)
    return fig
