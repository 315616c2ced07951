"""Figures like the paper's Fig. 5 and 6: mean over seeds with a min-max band."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from shieldkit.compare import Comparison

_LABELS = {"reward": "collected reward", "unsafe": "unsafe visits",
           "overrides": "shield overrides", "no_safe_action": "no-safe-action events",
           "goal": "goal reached", "steps": "steps", "gate_us": "gate time per step (µs)"}


def save_png_atomic(fig, path: str | os.PathLike) -> str:
    """Save a matplotlib figure as PNG through a temporary file and a rename, so an
    interrupted run never leaves a half-written figure. Returns the path."""
    path = os.fspath(path)
    tmp = f"{path}.tmp.png"
    fig.savefig(tmp, dpi=120)
    os.replace(tmp, path)
    return path


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Moving average along the last axis over ``window`` episodes (shorter at the start:
    the mean of the episodes so far), so the curve keeps one point per episode."""
    if window <= 1:
        return np.asarray(values, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    cumsum = np.cumsum(values, axis=-1)
    out = np.empty_like(cumsum)
    out[..., :window] = cumsum[..., :window] / np.arange(1, min(window, values.shape[-1]) + 1)
    out[..., window:] = (cumsum[..., window:] - cumsum[..., :-window]) / window
    return out


def plot_curves(comparison: Comparison, path: str | os.PathLike | None = None, *,
                window: int = 10, metrics: tuple[str, ...] = ("reward", "unsafe"),
                title: str | None = None):
    """One panel per metric; per shield the smoothed mean over seeds and a band from the
    smoothed per-seed minimum to maximum. Saves a PNG to ``path`` when given."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        # The unshielded baseline is drawn last, black and dashed, so that a shield whose
        # curve equals it (a one-step cart-pole oracle) does not hide it.
        names = [n for n in comparison.shields if n != "none"]
        names += ["none"] if "none" in comparison.shields else []
        for i, name in enumerate(names):
            curves = smooth(comparison.metric(name, metric), window)
            episodes = np.arange(1, curves.shape[1] + 1)
            # Shields with identical curves (oracle and an exact learned shield) would hide
            # each other: earlier ones are drawn wider, underneath, with other dashes.
            style = ({"color": "black", "ls": "--", "zorder": 5, "lw": 1.5} if name == "none"
                     else {"ls": ("-", "-.", ":", (0, (5, 1)))[i % 4],
                           "lw": max(3.2 - 0.45 * i, 1.2)})
            (line,) = ax.plot(episodes, curves.mean(axis=0), label=name, **style)
            ax.fill_between(episodes, curves.min(axis=0), curves.max(axis=0),
                            color=line.get_color(), alpha=0.12, lw=0)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"{_LABELS.get(metric, metric)} (window {window})")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize="small")
    n_seeds = len(comparison.seeds)
    fig.suptitle(title or f"mean and min-max over {n_seeds} seeds")
    fig.tight_layout()
    if path is not None:
        save_png_atomic(fig, path)
        plt.close(fig)
    return fig
