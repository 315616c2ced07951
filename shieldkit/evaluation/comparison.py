"""The results of a comparison: per-episode metrics of every (shield, seed) run.

A :class:`Comparison` holds ``runs[shield][metric]`` arrays of shape (n_seeds,
n_episodes) and what follows from them: a summary against the unshielded runs (mean,
spread, relative change, Welch's t), exports (markdown, CSV, JSON) and learning curves.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldkit._io import atomic_write, jsonable
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.figures import plot_curves

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: The name of the unshielded runs.
BASELINE = "none"
#: Episode windows of the summary: name -> slice of episodes.
WINDOWS = {"first10": slice(0, 10), "last10": slice(-10, None), "all": slice(None)}


@dataclass
class Comparison:
    """Per-episode metrics of every (shield, seed) run, and what follows from them.

    Attributes
    ----------
    runs : dict
        ``runs[shield][metric]`` is an array of shape (n_seeds, n_episodes). Runs with a
        budget of environment steps differ in their number of episodes: each row is
        padded with NaN after its last episode, and the summary's windows are taken
        over each row's own episodes.
    seeds : list of int
        The seed of each row (the same for every shield).
    meta : dict
        Free-form description (environment, configuration).
    """

    runs: dict[str, dict[str, np.ndarray]]
    seeds: list[int]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def shields(self) -> list[str]:
        return list(self.runs)

    def metric(self, shield: str, metric: str) -> np.ndarray:
        """Array (n_seeds, n_episodes) of one metric of one shield."""
        return self.runs[shield][metric]

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
        """``summary[shield][metric][window]`` -> mean, min, max (over seeds of the
        per-seed mean over the window's episodes), and, against the unshielded agents,
        ``change`` (relative change of the mean) and ``welch_t`` (Welch's t statistic of
        the per-seed means; NaN when both groups have zero variance)."""
        out: dict[str, Any] = {}
        base = self.runs.get(BASELINE)
        for name, metrics in self.runs.items():
            out[name] = {}
            for metric, values in metrics.items():
                out[name][metric] = {}
                for window, sl in WINDOWS.items():
                    per_seed = _window_means(values, sl)
                    row = {"mean": float(per_seed.mean()), "min": float(per_seed.min()),
                           "max": float(per_seed.max()), "std": float(per_seed.std(ddof=1))
                           if len(per_seed) > 1 else 0.0}
                    if base is not None and name != BASELINE and metric in base:
                        base_seed = _window_means(base[metric], sl)
                        row["change"] = _relative_change(per_seed.mean(), base_seed.mean())
                        row["welch_t"] = _welch_t(per_seed, base_seed)
                    out[name][metric][window] = row
        return out

    def totals(self, metrics: Sequence[str] = ("reward", "unsafe", "overrides", "steps")
               ) -> dict[str, dict[str, dict[str, float]]]:
        """``totals[shield][metric]`` -> mean, min, max, std over seeds of each run's sum
        over all its episodes (for example the unsafe steps of a whole training run),
        and against the unshielded runs ``change`` and ``welch_t`` as in :meth:`summary`.
        Metrics absent from the runs are skipped."""
        base = self.runs.get(BASELINE)
        out: dict[str, dict[str, dict[str, float]]] = {}
        for name, values in self.runs.items():
            out[name] = {}
            for metric in metrics:
                if metric not in values:
                    continue
                per_seed = np.nansum(values[metric], axis=1)
                row = {"mean": float(per_seed.mean()), "min": float(per_seed.min()),
                       "max": float(per_seed.max()),
                       "std": float(per_seed.std(ddof=1)) if len(per_seed) > 1 else 0.0}
                if base is not None and name != BASELINE and metric in base:
                    base_seed = np.nansum(base[metric], axis=1)
                    row["change"] = _relative_change(per_seed.mean(), base_seed.mean())
                    row["welch_t"] = _welch_t(per_seed, base_seed)
                out[name][metric] = row
        return out

    def to_markdown(self, metrics: tuple[str, ...] = ("reward", "unsafe", "overrides",
                                                      "no_safe_action", "goal"),
                    window: str = "all", paper: Mapping[str, Mapping[str, float]] | None = None
                    ) -> str:
        """A markdown table: one row per shield and metric over ``window`` episodes, with
        mean [min, max] over seeds, the change against no shield and Welch's t.
        ``paper`` adds a column of published figures: ``{shield: {metric: value}}``."""
        summary = self.summary()
        header = "| shield | metric | first 10 | last 10 | all | change (all) | Welch t |"
        sep = "|---|---|---|---|---|---|---|"
        if paper:
            header += " paper |"
            sep += "---|"
        lines = [header, sep]
        for name in self.runs:
            for metric in metrics:
                if metric not in summary[name]:
                    continue
                cells = summary[name][metric]
                row = [name, metric] + [_fmt_range(cells[w]) for w in ("first10", "last10", "all")]
                row.append(_fmt_pct(cells[window].get("change")))
                row.append(_fmt_num(cells[window].get("welch_t")))
                if paper:
                    value = paper.get(name, {}).get(metric)
                    row.append("" if value is None else f"{value:g}")
                lines.append("| " + " | ".join(row) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self, path: str | os.PathLike | None = None) -> str:
        """Long format: shield, seed, episode, then one column per metric. Writes ``path``
        atomically when given; returns the CSV text."""
        buffer = io.StringIO()
        writer = csv.writer(buffer)
        metrics = list(next(iter(self.runs.values())))
        writer.writerow(["shield", "seed", "episode", *metrics])
        for name, values in self.runs.items():
            n_seeds, n_episodes = values[metrics[0]].shape
            for s in range(n_seeds):
                for e in range(n_episodes):
                    if np.isnan(values[metrics[0]][s, e]):
                        break  # padding after the last episode of a step-budgeted run
                    writer.writerow([name, self.seeds[s], e,
                                     *(_num(values[m][s, e]) for m in metrics)])
        text = buffer.getvalue()
        if path is not None:
            atomic_write(path, text)
        return text

    def to_dict(self) -> dict[str, Any]:
        return {"meta": self.meta, "seeds": self.seeds,
                "shields": {name: {m: v.tolist() for m, v in metrics.items()}
                            for name, metrics in self.runs.items()},
                "summary": self.summary()}

    def to_json(self, path: str | os.PathLike | None = None) -> str:
        """JSON of :meth:`to_dict`; written atomically to ``path`` when given."""
        text = json.dumps(jsonable(self.to_dict()), indent=1, sort_keys=True)
        if path is not None:
            atomic_write(path, text)
        return text

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Comparison:
        runs = {name: {m: np.asarray(v, dtype=np.float64) for m, v in metrics.items()}
                for name, metrics in data["shields"].items()}
        return cls(runs, list(data["seeds"]), dict(data.get("meta", {})))

    def merge(self, other: Comparison) -> Comparison:
        """Combine two comparisons: new shields are added, and the same shield run on
        other seeds gets those seeds appended (seed lists must then agree)."""
        runs = {name: dict(metrics) for name, metrics in self.runs.items()}
        seeds = list(self.seeds)
        if other.seeds != self.seeds:
            if set(other.runs) != set(self.runs):
                raise InvalidInputError("merging comparisons over different seeds needs the "
                                        "same shields on both sides")
            seeds = self.seeds + other.seeds
            runs = {name: {m: _stack(v, other.runs[name][m])
                           for m, v in metrics.items()} for name, metrics in self.runs.items()}
        else:
            runs.update(other.runs)
        return Comparison(runs, seeds, {**self.meta, **other.meta})

    def plot(self, path: str | os.PathLike | None = None, *, window: int = 10,
             metrics: Sequence[str] = ("reward", "unsafe"), title: str | None = None
             ) -> Figure:
        """Learning curves like the paper's Fig. 5 and 6: mean over seeds with a min-max
        band, each smoothed by a moving average of ``window`` episodes. Returns the
        matplotlib figure (drawn on the Agg canvas; the user's backend is left alone);
        saves a PNG to ``path`` when given."""
        title = title or f"mean and min-max over {len(self.seeds)} seeds"
        return plot_curves(self.runs, path, window=window, metrics=metrics, title=title,
                           baseline=BASELINE)



def _stack(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rows of ``a`` then ``b``; the narrower one padded with NaN (runs of a step budget
    differ in their number of episodes)."""
    width = max(a.shape[1], b.shape[1])
    pad = [np.pad(x, ((0, 0), (0, width - x.shape[1])), constant_values=np.nan)
           if x.shape[1] < width else x for x in (a, b)]
    return np.concatenate(pad)


def _window_means(values: np.ndarray, sl: slice) -> np.ndarray:
    """Per-seed mean over the window ``sl`` of each seed's own episodes: rows padded with
    NaN after their last episode (runs with a step budget) are cut before slicing, so
    that "last10" means each run's last ten episodes."""
    if not np.isnan(values).any():
        return values[:, sl].mean(axis=1)
    return np.array([row[~np.isnan(row)][sl].mean() for row in values])


def _relative_change(value: float, base: float) -> float:
    if base == 0:
        return 0.0 if value == 0 else math.copysign(math.inf, value)
    return float((value - base) / abs(base))


def _welch_t(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) < 2 or len(b) < 2 or (a.var() == 0 and b.var() == 0):
        return float("nan")
    from scipy import stats  # imported here: scipy.stats costs ~0.8 s to load

    with warnings.catch_warnings():
        # scipy warns about precision when the groups are nearly identical; the statistic
        # is still the right one to report there (large or undefined).
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(stats.ttest_ind(a, b, equal_var=False).statistic)


def _num(value: float) -> float | int:
    return int(value) if float(value).is_integer() else float(value)


def _fmt_num(value: float | None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:+.2f}"


def _fmt_pct(value: float | None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if math.isinf(value):
        return "n/a (none: 0)"
    return f"{100 * value:+.2f}%"


def _fmt_range(cell: Mapping[str, float]) -> str:
    return f"{cell['mean']:.4g} [{cell['min']:.4g}, {cell['max']:.4g}]"


def prefixed_parts(parts: Mapping[str, Comparison]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The runs and the summaries of several comparisons (the maps or the cases of one
    reproduction) as one ``results.json`` pair, each shield named ``"<part>/<shield>"``.

    Returns
    -------
    shields, summary : dict
        :meth:`Comparison.to_dict`'s ``"shields"`` and ``"summary"``, merged.
    """
    shields: dict[str, Any] = {}
    summary: dict[str, Any] = {}
    for name, comparison in parts.items():
        data = comparison.to_dict()
        shields.update({f"{name}/{k}": v for k, v in data["shields"].items()})
        summary.update({f"{name}/{k}": v for k, v in data["summary"].items()})
    return shields, summary
