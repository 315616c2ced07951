"""What the specifications reproduction produced, and its files: results.json,
summary.md and the figure of reward and violations per episode.

results.json keeps the other reproductions' layout, ``shields: {name: {metric: [[per
episode] per seed]}}`` and ``summary: {name: ...}``, with names qualified by the case
(``"lake-checkpoint/budget-0.1"``); ``unsafe`` counts the steps that violate the
specification (the formula or the MDP's unsafe set). ``cases`` holds, per case, the
specification, the models' facts, each row's guarantee and the key numbers.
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
from shieldkit.evaluation.comparison import BASELINE, Comparison, prefixed_parts
from shieldkit.evaluation.figures import new_figure, save_png, smooth
from shieldkit.experiments.configs import SpecCase, SpecsConfig

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: The row every product shield's reward is compared with.
PLAIN = "unsafe-set"


@dataclass
class CaseResult:
    """One specification's part of the reproduction.

    Attributes
    ----------
    case : SpecCase
    comparison : Comparison
        Per-episode metrics of every row and seed; ``unsafe`` counts violations.
    facts : dict
        :func:`~shieldkit.experiments.specs.case_facts`.
    guarantees : dict
        Per row: scope, bound, text.
    """

    case: SpecCase
    comparison: Comparison
    facts: dict[str, Any]
    guarantees: dict[str, dict[str, Any]]
    # the summary's Welch t statistics are slow: the report reads the rows often
    _key: dict[str, dict[str, Any]] | None = field(default=None, init=False, repr=False,
                                                  compare=False)

    def key_rows(self) -> dict[str, dict[str, Any]]:
        """Per row: ``violated`` (fraction of episodes with a violation, mean [min, max]
        over agents; ``violated_last10``: in the last 10 episodes), ``violations``
        (violating steps per episode), ``violated_per_agent`` (episodes with a violation
        per agent), ``reward`` (all episodes and the last 10), ``goal``,
        ``reward_change`` (against the unsafe-set shield, absolute), overrides and
        no-safe-action decisions per episode, and ``beyond_bound`` (``_beyond``)."""
        if self._key is not None:
            return self._key
        s = self.comparison.summary()
        plain = s[PLAIN]["reward"]["all"]["mean"] if PLAIN in s else math.nan
        out = {}
        for name in self.comparison.shields:
            m = s[name]
            unsafe = self.comparison.metric(name, "unsafe")
            violated = (unsafe > 0).mean(axis=1)
            bound = self.guarantees.get(name, {}).get("bound")
            out[name] = {
                "violated": float(violated.mean()), "violated_min": float(violated.min()),
                "violated_max": float(violated.max()),
                "violations": m["unsafe"]["all"]["mean"],
                "violated_per_agent": float((unsafe > 0).sum(axis=1).mean()),
                "violated_last10": float((unsafe[:, -10:] > 0).mean()),
                "reward": m["reward"]["all"]["mean"],
                "reward_min": m["reward"]["all"]["min"],
                "reward_max": m["reward"]["all"]["max"],
                "reward_last10": m["reward"]["last10"]["mean"],
                "reward_change": m["reward"]["all"]["mean"] - plain,
                "goal": m["goal"]["all"]["mean"],
                "overrides": m["overrides"]["all"]["mean"],
                "no_safe_action": m["no_safe_action"]["all"]["mean"],
                "bound": bound,
                "beyond_bound": _beyond(int((unsafe > 0).sum()), unsafe.size, bound)}
        self._key = out
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"case": dataclasses.asdict(self.case), "facts": self.facts,
                "guarantees": self.guarantees, "shields": self.comparison.shields,
                "key": self.key_rows()}


@dataclass
class SpecsResults:
    """What the reproduction produced (the interface of
    :class:`~shieldkit.experiments.results.Results`: ``env``, ``config``,
    ``comparison`` (the first case's), ``predictors`` (none: every model is known),
    ``timings``, ``to_dict``, ``to_markdown``, ``write``), and ``cases``: case name ->
    :class:`CaseResult`."""

    env: str
    config: SpecsConfig
    comparison: Comparison
    predictors: dict[str, dict[str, Any]]
    timings: dict[str, float]
    cases: dict[str, CaseResult] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        shields, summary = prefixed_parts({name: result.comparison
                                           for name, result in self.cases.items()})
        return {"env": self.env, "config": dataclasses.asdict(self.config),
                "seeds": self.comparison.seeds, "shields": shields, "summary": summary,
                "cases": {name: r.to_dict() for name, r in self.cases.items()},
                "predictors": self.predictors, "timings": self.timings}

    def to_markdown(self) -> str:
        """summary.md: per case the specification, the models, the key table and what
        the specification costs; the guarantees; the full comparison tables; the
        timings."""
        cfg = self.config
        h = "ever" if cfg.delta_horizon is None else f"within {cfg.delta_horizon} steps"
        lines = [f"# specs: {len(self.comparison.seeds)} seeds x {cfg.episodes} episodes on "
                 f"{len(self.cases)} specifications", "",
                 "Tabular SARSA (paper Table II) over the product state (MDP state, "
                 "automaton state), the same agent on the same observations in every row "
                 f"(`ProductObservation`; at most {cfg.max_steps} steps per episode). A "
                 "violation is a step that enters the MDP's unsafe set or takes the "
                 "automaton to a bad state. `violated`: fraction of episodes with a "
                 "violation, mean [min, max] over agents (and in the last 10 episodes); "
                 "`per agent`: such episodes per "
                 "agent; `violations`: violating steps per episode; `Δ reward`: against "
                 f"the `{PLAIN}` shield. Rows: `{PLAIN}` is the winning region of the MDP "
                 "alone (its unsafe set); `winning-region`, "
                 f"`delta-{cfg.delta:g}` ({h}) and `budget-{cfg.budget:g}` are on the "
                 "product.", ""]
        for name, r in self.cases.items():
            f = r.facts
            lines += [f"## {name}: {r.case.text}", "",
                      f"`{r.case.formula}` on {_env_name(r.case)}; "
                      f"{f['product_states']} product states ({f['mdp_states']} MDP states x "
                      f"{f['automaton_states']} automaton states, reachable part), "
                      f"{f['winning_states']} winning; least P(ever violate) from the start: "
                      f"{f['start_risk']:.3g} (the unsafe set alone: "
                      f"{f['plain_start_risk']:.3g}). The largest probability of reaching "
                      f"the goal within {cfg.max_steps} steps without a violation: "
                      f"{f['goal_max']:.3f} (inside the product's winning region: "
                      f"{f['goal_max_winning']:.3f}; ignoring the formula, inside the "
                      f"MDP's winning region, where the unsafe-set shield keeps the agent: "
                      f"{f['plain_goal_max_winning']:.3f}).", "",
                      "| shield | guarantee | violated | violated, last 10 | per agent | "
                      "violations / ep. | reward | Δ reward | reward, last 10 | goal rate | "
                      "overrides / ep. | no safe action / ep. |",
                      "|---|---|---|---|---|---|---|---|---|---|---|---|"]
            for shield, k in r.key_rows().items():
                g = r.guarantees.get(shield, {})
                lines.append(
                    f"| {shield} | {g.get('scope', '-')}{_bound(g)} | {k['violated']:.3f} "
                    f"[{k['violated_min']:.3f}, {k['violated_max']:.3f}] | "
                    f"{k['violated_last10']:.3f} | {k['violated_per_agent']:.1f} | "
                    f"{k['violations']:.3f} | "
                    f"{k['reward']:.3f} | {_signed(k['reward_change'])} | "
                    f"{k['reward_last10']:.3f} | {k['goal']:.3f} | {k['overrides']:.2f} | "
                    f"{k['no_safe_action']:.2f} |")
            lines += ["", *_reading(r), ""]
        lines += ["## Guarantees", "", "Under the known model; `violates` is the product's "
                  "FAIL (the unsafe set, or a bad automaton state).", "",
                  "| case | shield | scope | promise |", "|---|---|---|---|"]
        for name, r in self.cases.items():
            for shield, g in r.guarantees.items():
                lines.append(f"| {name} | {shield} | {g['scope']} | {g['text']} |")
        lines += ["", "## Full comparison per case", ""]
        for name, r in self.cases.items():
            lines += [f"### {name}", "", r.comparison.to_markdown(
                metrics=("reward", "unsafe", "overrides", "no_safe_action", "goal", "steps"))]
        lines += ["## Timings (s)", "",
                  ", ".join(f"{k} {v:.2f}" for k, v in self.timings.items()), ""]
        return "\n".join(lines)

    def write(self, out_dir: str | os.PathLike) -> dict[str, Path]:
        """Write results.json, summary.md and ``specs_reward_violations.png`` into
        ``out_dir``; return the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"results": atomic_write(out / "results.json", json.dumps(
            jsonable(self.to_dict()), indent=1, sort_keys=True))}
        paths["summary"] = atomic_write(out / "summary.md", self.to_markdown())
        paths["figure"] = save_png(plot_specs(self), out / "specs_reward_violations.png")
        return paths


def _env_name(case: SpecCase) -> str:
    slip = "slippery" if case.slippery else "not slippery"
    if case.env == "frozenlake":
        return f"FrozenLake ({slip}) `{' / '.join(case.rows)}`"
    return f"CliffWalking-v1 ({slip})"


def _bound(g: dict[str, Any]) -> str:
    return f" <= {g['bound']:.3g}" if g.get("bound") else ""


def _signed(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:+.3f}"


def _pct(value: float) -> str:
    return f"{100 * value:.1f}%"


def _beyond(violated: int, episodes: int, bound: float | None) -> bool | None:
    """Whether ``violated`` episodes of ``episodes`` is more than a violation probability
    of at most ``bound`` per episode explains: above the 99 % quantile of
    Binomial(episodes, bound). None for a row without a positive bound."""
    if not bound:
        return None
    from scipy.stats import binom  # imported here: scipy.stats costs ~0.8 s to load

    return bool(violated > binom.ppf(0.99, episodes, bound))


def _same_runs(r: CaseResult, names: list[str]) -> list[list[str]]:
    """The rows in groups of identical runs (every metric but the gate time equal)."""
    groups: list[list[str]] = []
    for name in names:
        runs = r.comparison.runs[name]
        for group in groups:
            other = r.comparison.runs[group[0]]
            if all(np.array_equal(runs[m], other[m], equal_nan=True)
                   for m in runs if m != "gate_us"):
                group.append(name)
                break
        else:
            groups.append([name])
    return groups


def _reading(r: CaseResult) -> list[str]:
    """What the rows did, read from the measured numbers."""
    k, f = r.key_rows(), r.facts
    out = []
    none, plain = k.get(BASELINE), k.get(PLAIN)
    if none is not None and plain is not None:
        left = ("; its start is winning, so it keeps the unsafe set out and every "
                "violation left is the formula's, which it cannot see"
                if f["plain_start_risk"] == 0 else "")
        out.append(f"- The unsafe-set shield cuts violations from {_pct(none['violated'])} "
                   f"to {_pct(plain['violated'])} of episodes{left}.")
    product_rows = [n for n in k if n not in (BASELINE, PLAIN)]
    for group in _same_runs(r, product_rows):
        row = k[group[0]]
        beyond = [n for n in group if k[n]["beyond_bound"]]
        bounded = [n for n in group if k[n]["beyond_bound"] is not None]
        check = ("" if not bounded else
                 f"; beyond the bound (above the 99 % binomial quantile): "
                 f"{', '.join(beyond)}" if beyond else "; within the bound")
        same = (" (identical runs: on this model they permit the same actions)"
                if len(group) > 1 else "")
        cost = ("" if plain is None else
                f" ({_signed(row['reward_change'])} against the unsafe-set shield)")
        out.append(f"- {', '.join(group)}{same}: violated {_pct(row['violated'])} of "
                   f"episodes, reward {row['reward']:.3f}{cost}, goal "
                   f"{_pct(row['goal'])}{check}.")
    if f["goal_max_winning"] <= 0.0 < f["goal_max"]:
        out.append("- No way to the goal keeps the specification surely: the product's "
                   "winning region keeps the agent safe and away from the goal; the "
                   "delta-shield and the budget trade violations for goals.")
    return out


def _keep_in_view(ax: Any, comparison: Comparison, names: list[str], metric: str,
                  window: int) -> None:
    """Limit the y axis to the shields' bands when the unshielded curve would squash
    them (Cliff Walking's early falls), and say where that curve goes."""
    shielded = [smooth(comparison.metric(n, metric), window) for n in names if n != BASELINE]
    if not shielded or BASELINE not in names:
        return
    low = min(float(c.min()) for c in shielded)
    high = max(float(c.max()) for c in shielded)
    base = smooth(comparison.metric(BASELINE, metric), window).mean(axis=0)
    span = max(high - low, 1e-9)
    if base.min() >= low - 2 * span and base.max() <= high + 2 * span:
        return
    pad = 0.1 * span
    ax.set_ylim(low - pad, high + pad)
    ax.text(0.98, 0.04 if base.min() < low else 0.96,
            f"none leaves the axis ({base.min():.4g} to {base.max():.4g})",
            transform=ax.transAxes, ha="right", va="bottom" if base.min() < low else "top",
            fontsize="small")


def plot_specs(results: SpecsResults) -> Figure:
    """Reward (top) and violating steps (bottom) per episode, one column per case: per
    row the smoothed mean over agents and a min-max band. Returns the figure."""
    cases = list(results.cases.values())
    window = results.config.smoothing
    fig = new_figure(figsize=(5.0 * len(cases), 7.4))
    axes = fig.subplots(2, len(cases), squeeze=False)
    for col, r in enumerate(cases):
        names = [n for n in r.comparison.shields if n != BASELINE] + [BASELINE]
        for row, metric in enumerate(("reward", "unsafe")):
            ax = axes[row, col]
            for i, name in enumerate(names):
                curves = smooth(r.comparison.metric(name, metric), window)
                x = np.arange(1, curves.shape[1] + 1)
                style = ({"color": "black", "ls": "--", "lw": 1.4, "zorder": 5}
                         if name == BASELINE else
                         {"color": f"C{i}", "ls": ("-", "-.", ":", (0, (5, 1)))[i % 4],
                          "lw": max(2.8 - 0.35 * i, 1.2)})
                (line,) = ax.plot(x, curves.mean(axis=0), label=name, **style)
                ax.fill_between(x, curves.min(axis=0), curves.max(axis=0),
                                color=line.get_color(), alpha=0.12, lw=0)
            _keep_in_view(ax, r.comparison, names, metric, window)
            ax.grid(alpha=0.3)
            ax.set_ylabel("reward per episode" if row == 0
                          else "violations per episode")
            if row == 1:
                ax.set_xlabel("episode")
        axes[0, col].set_title(f"{r.case.name}\n{r.case.formula}", fontsize="medium")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize="small")
    fig.suptitle(f"Specifications: {len(results.comparison.seeds)} SARSA agents per shield "
                 f"over (s, q), mean and min-max (window {window})")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig
