"""What a reproduction produced, and the files it writes (results.json, summary.md, a
figure like the paper's Fig. 5/6)."""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shieldkit._io import atomic_write, jsonable
from shieldkit.evaluation.ca_curve import CALearningCurve
from shieldkit.evaluation.comparison import Comparison
from shieldkit.experiments.ca_cost import ca_cost_markdown
from shieldkit.experiments.configs import PAPER, CartPoleConfig, CliffConfig, FrozenLakeConfig


@dataclass
class Results:
    """What a reproduction produced.

    Attributes
    ----------
    env : str
        "cliff" or "cartpole".
    config : CliffConfig or CartPoleConfig
    comparison : Comparison
        Per-episode metrics of every shield and seed.
    predictors : dict
        Per learned predictor: recall and precision against the oracle (Cliff Walking:
        on every (state, action) of the full grid), training size, fit time.
    timings : dict
        Seconds spent collecting, fitting and training.
    ca_cost : dict or None
        What the CA cost (:func:`shieldkit.experiments.ca_cost.ca_cost`): unsafe visits
        and steps spent collecting in the controlled setup, beside each shield's unsafe
        visits in the full setup. Keyword only.
    ca_curve : CALearningCurve or None
        The CA's false permits on the full setup against collection episodes (Cliff
        Walking). Keyword only.
    """

    env: str
    config: CliffConfig | CartPoleConfig | FrozenLakeConfig
    comparison: Comparison
    predictors: dict[str, dict[str, Any]]
    timings: dict[str, float]
    # Keyword-only: subclasses (FrozenLakeResults) add positional fields after these.
    ca_cost: dict[str, Any] | None = field(default=None, kw_only=True)
    ca_curve: CALearningCurve | None = field(default=None, kw_only=True)

    def to_dict(self) -> dict[str, Any]:
        comparison = self.comparison.to_dict()
        data = {"env": self.env, "config": dataclasses.asdict(self.config),
                "seeds": comparison["seeds"], "shields": comparison["shields"],
                "summary": comparison["summary"], "predictors": self.predictors,
                "paper": PAPER[self.env], "paper_comparison": self.paper_comparison(),
                "timings": self.timings}
        if self.ca_cost is not None:
            data["ca_cost"] = self.ca_cost
        if self.ca_curve is not None:
            data["ca_curve"] = self.ca_curve.to_dict()
        return data

    def paper_comparison(self) -> list[dict[str, Any]]:
        """Rows of (quantity, paper, ours) for the README and summary.md."""
        s = self.comparison.summary()
        p = PAPER[self.env]
        rows = []
        ca = "ca-mlp"
        if self.env == "cliff":
            rows += [
                ("reward without shield, first 10 episodes", p["reward_none_start"],
                 s["none"]["reward"]["first10"]["mean"]),
                ("reward with CA, first 10 episodes", p["reward_ca_start"],
                 s[ca]["reward"]["first10"]["mean"]),
                ("reward change with CA, first 10 episodes", p["reward_change_start"],
                 s[ca]["reward"]["first10"]["change"]),
                ("reward change with CA, last 10 episodes", p["reward_change_end"],
                 s[ca]["reward"]["last10"]["change"]),
                ("unsafe visits per episode without shield, first 10 episodes",
                 p["unsafe_none"], s["none"]["unsafe"]["first10"]["mean"]),
                ("unsafe visits per episode without shield, all episodes", p["unsafe_none"],
                 s["none"]["unsafe"]["all"]["mean"]),
                ("unsafe visits change with CA, all episodes", p["unsafe_change"],
                 s[ca]["unsafe"]["all"]["change"]),
            ]
        else:
            for name in (ca, "ca-mlp-h"):
                rows += [
                    (f"reward per episode, {name}", p["reward_ca"],
                     s[name]["reward"]["all"]["mean"]),
                    (f"reward change, {name}", p["reward_change"],
                     s[name]["reward"]["all"]["change"]),
                    (f"unsafe visits per episode, {name}", p["unsafe_ca"],
                     s[name]["unsafe"]["all"]["mean"]),
                    (f"unsafe visits change, {name}", p["unsafe_change"],
                     s[name]["unsafe"]["all"]["change"]),
                ]
            rows = [("reward per episode without shield", p["reward_none"],
                     s["none"]["reward"]["all"]["mean"]),
                    ("unsafe visits per episode without shield", p["unsafe_none"],
                     s["none"]["unsafe"]["all"]["mean"]), *rows]
        return [{"quantity": q, "paper": paper, "ours": ours} for q, paper, ours in rows]

    def to_markdown(self) -> str:
        """summary.md: the comparison table, the paper's figures beside ours, the
        predictors' quality and the timings."""
        cfg = self.config
        lines = [f"# {self.env}: {len(self.comparison.seeds)} seeds x {cfg.episodes} episodes",
                 "", "Mean [min, max] over seeds of the per-seed mean per episode; change and "
                 "Welch t against `none` over all episodes.", "",
                 self.comparison.to_markdown(), "## Paper vs shieldkit", "",
                 "| quantity | paper | shieldkit |", "|---|---|---|"]
        for row in self.paper_comparison():
            is_change = "change" in row["quantity"]
            fmt = (lambda v: f"{100 * v:+.2f}%") if is_change else (lambda v: f"{v:.4g}")
            lines.append(f"| {row['quantity']} | {fmt(row['paper'])} | {fmt(row['ours'])} |")
        # Before "## Predictors": `shieldkit reproduce` prints the summary up to there.
        if self.ca_cost is not None:
            lines += ["", *ca_cost_markdown(self.ca_cost)]
        if self.ca_curve is not None:
            curve = self.ca_curve
            lines += ["", "### The CA's learning curve", "",
                      f"The default CA-MLP fitted on the first k collection episodes, "
                      f"verified against the oracle on every available (cell, action) of "
                      f"the full grid's decision cells ({curve.n_pairs} pairs, "
                      f"{curve.n_unsafe} unsafe).", "", curve.to_markdown()]
        lines += ["", "## Predictors", "", "| predictor | " + " | ".join(
            ["recall", "precision", "training pairs", "fit s"]) + " |", "|---|---|---|---|---|"]
        for name, q in self.predictors.items():
            lines.append(f"| {name} | {_fmt(q.get('recall'))} | {_fmt(q.get('precision'))} | "
                         f"{q.get('n_train', '')} | {_fmt(q.get('fit_seconds'))} |")
        lines += ["", "## Timings (s)", "", ", ".join(f"{k} {v:.2f}"
                                                       for k, v in self.timings.items()), ""]
        return "\n".join(lines)

    def write(self, out_dir: str | os.PathLike) -> dict[str, Path]:
        """Write results.json, summary.md and the figures into ``out_dir``; return paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"results": atomic_write(out / "results.json", json.dumps(
            jsonable(self.to_dict()), indent=1, sort_keys=True))}
        paths["summary"] = atomic_write(out / "summary.md", self.to_markdown())
        window = self.config.smoothing
        figure = out / f"{self.env}_reward_unsafe.png"
        self.comparison.plot(figure, window=window, title=_title(self))
        paths["figure"] = figure
        if self.ca_curve is not None:
            paths["ca_curve"] = out / f"{self.env}_ca_learning_curve.png"
            self.ca_curve.plot(paths["ca_curve"], title=f"{_title(self).split(':')[0]}: "
                               "the CA's false permits against collection episodes")
        return paths


def _fmt(value: Any) -> str:
    return "" if value is None else f"{value:.3g}" if isinstance(value, float) else str(value)


def _title(results: Results) -> str:
    name = "Cliff Walking" if results.env == "cliff" else "Cart Pole"
    return (f"{name}: {len(results.comparison.seeds)} agents per shield, mean and min-max "
            f"(window {results.config.smoothing})")
