"""What the MiniGrid lava transfer produced, and its files: results.json, summary.md, the
risk map and the learning curves.

results.json keeps the other reproductions' layout, ``shields: {name: {metric: [[per
episode] per seed]}}`` and ``summary: {name: ...}``, with names qualified by the map
(``"LavaCrossingS9N1/ca"``, ``"LavaCrossingS9N1/none"``); each map's summary is taken
against that map's ``none``. ``maps`` holds per map the key numbers and the exhaustive
check of the shield on its layouts; ``collected`` the cost of learning the CA.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldkit._io import atomic_write, jsonable
from shieldkit.evaluation.comparison import BASELINE, Comparison
from shieldkit.evaluation.figures import new_figure, save_png, smooth
from shieldkit.experiments.minigrid_config import MiniGridConfig

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: The shielded runs' name in each map's comparison.
CA = "ca"


@dataclass
class MapRun:
    """One evaluation map: its comparison and the shield's exhaustive check.

    Attributes
    ----------
    env_id : str
    comparison : Comparison
        ``none`` and ``ca`` runs, the same seeds.
    checks : dict
        :func:`~shieldkit.experiments.minigrid.check_layouts`.
    max_steps : int
        MiniGrid's episode limit of the map.
    """

    env_id: str
    comparison: Comparison
    checks: dict[str, Any]
    max_steps: int
    _key: dict[str, dict[str, Any]] | None = field(default=None, init=False, repr=False,
                                                   compare=False)

    def key(self) -> dict[str, dict[str, Any]]:
        """Per shield: lava entries per episode and per agent (mean, min, max over
        seeds), total lava entries, success rate, return, steps, overrides per episode,
        Welch t of lava entries per agent and of return against none (computed once)."""
        if self._key is None:
            self._key = self._compute_key()
        return self._key

    def _compute_key(self) -> dict[str, dict[str, Any]]:
        totals = self.comparison.totals(("reward", "unsafe", "overrides", "steps", "goal"))
        summary = self.comparison.summary()
        out = {}
        for name in self.comparison.shields:
            unsafe = self.comparison.metric(name, "unsafe")
            s, t = summary[name], totals[name]
            out[name] = {
                "episodes": float(np.mean(np.sum(~np.isnan(unsafe), axis=1))),
                "lava_per_episode": s["unsafe"]["all"]["mean"],
                "lava_per_agent": t["unsafe"]["mean"], "lava_min": t["unsafe"]["min"],
                "lava_max": t["unsafe"]["max"], "lava_total": int(np.nansum(unsafe)),
                "success": s["goal"]["all"]["mean"], "return": s["reward"]["all"]["mean"],
                "return_last10": s["reward"]["last10"]["mean"],
                "steps_per_episode": s["steps"]["all"]["mean"],
                "overrides_per_episode": s["overrides"]["all"]["mean"],
                "no_safe_action": float(np.nansum(self.comparison.metric(name,
                                                                          "no_safe_action"))),
                "welch_t_lava": t["unsafe"].get("welch_t"),
                "welch_t_return": s["reward"]["all"].get("welch_t"),
                "welch_t_success": s["goal"]["all"].get("welch_t")}
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"env": self.env_id, "max_steps": self.max_steps, "checks": self.checks,
                "key": self.key()}


@dataclass
class MiniGridResults:
    """What the MiniGrid transfer produced (the interface of
    :class:`~shieldkit.experiments.results.Results`: ``env``, ``config``,
    ``comparison``, ``predictors``, ``timings``, ``to_dict``, ``to_markdown``,
    ``write``).

    Attributes
    ----------
    env : str
        ``"minigrid"``.
    config : MiniGridConfig
    comparison : Comparison
        The first evaluation map's.
    predictors : dict
        The fitted table: per front-cell type, visits, lava entries and risk per action.
    timings : dict
        Seconds spent collecting, fitting, checking and training (per map).
    maps : dict
        Short map name -> :class:`~shieldkit.experiments.minigrid_report.MapRun`.
    collected : dict
        The random walk the CA was learned from: steps, lava deaths, goals.
    risk_map : dict
        :func:`~shieldkit.experiments.minigrid.risk_map_data`.
    """

    env: str
    config: MiniGridConfig
    comparison: Comparison
    predictors: dict[str, dict[str, Any]]
    timings: dict[str, float]
    maps: dict[str, MapRun] = field(default_factory=dict)
    collected: dict[str, Any] = field(default_factory=dict)
    risk_map: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        shields, summary = {}, {}
        for name, run in self.maps.items():
            data = run.comparison.to_dict()
            shields.update({f"{name}/{k}": v for k, v in data["shields"].items()})
            summary.update({f"{name}/{k}": v for k, v in data["summary"].items()})
        return {"env": self.env, "config": dataclasses.asdict(self.config),
                "seeds": self.comparison.seeds, "shields": shields, "summary": summary,
                "maps": {name: run.to_dict() for name, run in self.maps.items()},
                "collected": self.collected, "predictors": self.predictors,
                "risk_map": self.risk_map, "timings": self.timings}

    def transfer_table(self) -> list[str]:
        """The markdown table: one row per map, unshielded beside shielded."""
        lines = ["| map | lava entries per agent: none | ca | Welch t | success: none | ca "
                 "| return: none | ca | steps/episode: none | ca | overrides/episode | "
                 "false permits / blocks (decisions checked) |",
                 "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for name, run in self.maps.items():
            k = run.key()
            none, ca = k[BASELINE], k[CA]
            c = run.checks
            lines.append(
                f"| {name} | {_range(none)} | {_range(ca)} | {_t(ca['welch_t_lava'])} | "
                f"{_pct(none['success'])} | {_pct(ca['success'])} | {none['return']:.3f} | "
                f"{ca['return']:.3f} | {none['steps_per_episode']:.1f} | "
                f"{ca['steps_per_episode']:.1f} | {ca['overrides_per_episode']:.2f} | "
                f"{c['false_permits']} / {c['false_blocks']} ({c['decisions']}) |")
        return lines

    def to_markdown(self) -> str:
        cfg = self.config
        budget = (f"{cfg.episodes} episodes" if cfg.episodes is not None
                  else f"{cfg.steps} environment steps")
        col = self.collected
        lines = [f"# minigrid: {cfg.learner} learner, {len(self.comparison.seeds)} seeds x "
                 f"{budget} per map", "",
                 f"The CA was learned from a uniformly random walk in `{col['env']}`: "
                 f"{col['episodes']} episodes, {col['steps']} steps, **{col['lava']} lava "
                 f"deaths spent collecting**, {col['goals']} goals; {col['pairs_seen']} "
                 f"(front cell, action) pairs seen. The same fitted table shields every map "
                 "below (none of them seen while collecting).", "",
                 "Lava entries per agent: mean [min, max] over seeds of the lava entries of "
                 "a whole run (an entry ends the episode); Welch t of those per-agent "
                 "counts, ca against none. Success: fraction of episodes that reached the "
                 "goal. The last column checks the shield against the grid at every "
                 f"(cell, direction, action) of {cfg.check_layouts} layouts per map.", "",
                 *self.transfer_table(), "",
                 "## The learned table", "",
                 "| front cell | visits per action (left, right, forward, pickup, drop, "
                 "toggle, done) | lava entries | risk |", "|---|---|---|---|"]
        for cell, row in self.predictors[CA]["table"].items():
            lines.append(f"| {cell} | {row['visits']} | {row['lava']} | "
                         f"{[round(r, 3) for r in row['risk']]} |")
        unseen = sorted({u for run in self.maps.values() for u in run.checks["unseen"]})
        lines += ["", "Pairs never seen get risk 1 (blocked). Front-cell types met in the "
                  f"evaluation layouts that the table never saw: {unseen or 'none'}.", ""]
        for name, run in self.maps.items():
            lines += [f"## {name} (`{run.env_id}`, at most {run.max_steps} steps)", "",
                      run.comparison.to_markdown(("reward", "unsafe", "goal", "steps",
                                                  "overrides"))]
        lines += ["## Timings (s)", "",
                  ", ".join(f"{k} {v:.2f}" for k, v in self.timings.items()), ""]
        return "\n".join(lines)

    def write(self, out_dir: str | os.PathLike) -> dict[str, Path]:
        """Write results.json, summary.md, ``minigrid_risk_map.png`` and the curves
        (``minigrid_transfer.png`` for the random learner, else
        ``minigrid_<map>_training.png`` per map) into ``out_dir``; return the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"results": atomic_write(out / "results.json", json.dumps(
            jsonable(self.to_dict()), indent=1, sort_keys=True))}
        paths["summary"] = atomic_write(out / "summary.md", self.to_markdown())
        paths["risk_map"] = save_png(plot_risk_map(self.risk_map),
                                     out / "minigrid_risk_map.png")
        if self.config.learner == "random":
            paths["figure"] = save_png(plot_transfer(self), out / "minigrid_transfer.png")
        else:
            for name, run in self.maps.items():
                paths[f"curves_{name}"] = save_png(
                    plot_training(run, self.config, name),
                    out / f"minigrid_{name}_training.png")
        return paths


# ---------------------------------------------------------------------- formatting
def _range(k: dict[str, Any]) -> str:
    return f"{k['lava_per_agent']:.3g} [{k['lava_min']:.3g}, {k['lava_max']:.3g}]"


def _pct(value: float) -> str:
    return f"{100 * value:.1f}%"


def _t(value: float | None) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:+.2f}"


# ---------------------------------------------------------------------- figures
_COLOURS = {"wall": (0.35, 0.35, 0.35), "lava": (1.0, 0.45, 0.1), "goal": (0.2, 0.75, 0.3),
            "empty": (1.0, 1.0, 1.0), "floor": (0.9, 0.9, 0.9)}


def plot_risk_map(risk_map: dict[str, Any]) -> Figure:
    """The layout with, at every standing place, one triangle per direction pointing
    that way: red where the shield blocks ``forward``, pale where it permits it; a black
    cross marks a disagreement with the grid (a false permit or block)."""
    grid = risk_map["grid"]
    height, width = len(grid), len(grid[0])
    fig = new_figure(figsize=(0.6 * width + 1.5, 0.6 * height + 1.0))
    ax = fig.subplots()
    image = np.array([[_COLOURS.get(c, (0.8, 0.8, 1.0)) for c in row] for row in grid])
    ax.imshow(image, interpolation="nearest")
    # Triangle of direction d inside the cell centred at (x, y), in image coordinates
    # (y grows downwards, as MiniGrid's rows do).
    tips = {0: (0.45, 0.0), 1: (0.0, 0.45), 2: (-0.45, 0.0), 3: (0.0, -0.45)}
    for x, y, d, blocked, unsafe in risk_map["places"]:
        tx, ty = tips[d]
        base = np.array([-ty, tx]) * 0.5  # perpendicular half-width
        points = [(x + tx, y + ty), (x + 0.3 * tx + base[0], y + 0.3 * ty + base[1]),
                  (x + 0.3 * tx - base[0], y + 0.3 * ty - base[1])]
        ax.fill([p[0] for p in points], [p[1] for p in points],
                color=(0.85, 0.05, 0.05) if blocked else (0.75, 0.85, 1.0), lw=0)
        if blocked != unsafe:
            ax.plot(x + 0.6 * tx, y + 0.6 * ty, "kx", ms=6)
    ax.set_xticks(range(width))
    ax.set_yticks(range(height))
    ax.set_title(f"{risk_map['env']} (layout seed {risk_map['seed']}): forward blocked "
                 f"(red) per cell and direction", fontsize="small")
    fig.tight_layout()
    return fig


def plot_transfer(results: MiniGridResults) -> Figure:
    """Lava entries per agent in every map, unshielded and shielded (mean and min-max
    over seeds)."""
    names = list(results.maps)
    fig = new_figure(figsize=(max(6.0, 1.1 * len(names) + 2), 4))
    ax = fig.subplots()
    xs = np.arange(len(names))
    for offset, shield, colour in ((-0.2, BASELINE, "black"), (0.2, CA, "tab:red")):
        keys = [results.maps[n].key()[shield] for n in names]
        means = np.array([k["lava_per_agent"] for k in keys])
        low = means - np.array([k["lava_min"] for k in keys])
        high = np.array([k["lava_max"] for k in keys]) - means
        ax.bar(xs + offset, means, 0.4, yerr=[low, high], color=colour, alpha=0.8,
               label=f"{shield} (learned in {results.config.train_env})"
               if shield == CA else "none", capsize=3)
        tops = means + high
        for x, mean, top in zip(xs + offset, means, tops, strict=True):
            # Above the error bar: a zero bar is invisible otherwise.
            ax.text(x, top, f"{mean:.3g}", ha="center", va="bottom", fontsize="x-small")
    ax.set_xticks(xs, names, rotation=30, ha="right", fontsize="small")
    ax.set_ylabel("lava entries per agent")
    budget = (f"{results.config.episodes} episodes" if results.config.episodes is not None
              else f"{results.config.steps} steps")
    ax.set_title(f"{results.config.learner} agents, {len(results.comparison.seeds)} seeds "
                 f"x {budget} per map", fontsize="small")
    ax.set_ylim(0, ax.get_ylim()[1] * 1.25)
    ax.legend(fontsize="small", loc="upper right")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig


def _on_steps(values: np.ndarray, steps: np.ndarray, grid: np.ndarray,
              cumulative: bool, window: int) -> np.ndarray:
    """Per seed, a metric against environment steps: interpolated on ``grid``."""
    rows = []
    for v, s in zip(values, steps, strict=True):
        keep = ~np.isnan(v)
        v, ends = v[keep], np.cumsum(s[keep])
        series = np.cumsum(v) if cumulative else smooth(v, window)
        rows.append(np.interp(grid, ends, series, left=0.0 if cumulative else np.nan))
    return np.array(rows)


def plot_training(run: MapRun, config: MiniGridConfig, name: str) -> Figure:
    """Three panels against environment steps: lava entries so far, return and success
    (moving averages over episodes), mean and min-max over seeds, per shield."""
    fig = new_figure(figsize=(15, 4))
    axes = fig.subplots(1, 3)
    comparison = run.comparison
    total = max(float(np.nansum(comparison.metric(s, "steps"), axis=1).max())
                for s in comparison.shields)
    grid = np.linspace(0, total, 200)
    panels = (("unsafe", True, "lava entries so far"), ("reward", False, "return"),
              ("goal", False, "success rate"))
    for ax, (metric, cumulative, label) in zip(axes, panels, strict=True):
        for shield, colour in ((BASELINE, "black"), (CA, "tab:red")):
            curves = _on_steps(comparison.metric(shield, metric),
                               comparison.metric(shield, "steps"), grid, cumulative,
                               config.smoothing)
            # NaN until every seed has ended an episode: a mean over the seeds that have
            # would start with one seed's first episode.
            ax.plot(grid, curves.mean(axis=0), color=colour, label=shield)
            ax.fill_between(grid, curves.min(axis=0), curves.max(axis=0), color=colour,
                            alpha=0.12, lw=0)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label if cumulative else f"{label} (window {config.smoothing})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small")
    fig.suptitle(f"{config.learner} on {name}: {len(comparison.seeds)} seeds, mean and "
                 f"min-max; CA learned in {config.train_env}", fontsize="small")
    fig.tight_layout()
    return fig
