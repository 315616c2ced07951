"""What the FrozenLake reproduction produced, and its files: results.json, summary.md,
the risk-bound figure and learning curves per map.

results.json keeps the other reproductions' layout, ``shields: {name: {metric: [[per
episode] per seed]}}`` and ``summary: {name: ...}``, with names qualified by the map
(``"8x8/budget-0.05"``); each map's summary is taken against that map's ``none``.
``maps`` holds, per map, its rows, the winning-region facts, each shield's guarantee,
the predictors' quality and the collection's cost.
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
from shieldkit.evaluation.figures import new_figure, save_png
from shieldkit.experiments.configs import FrozenLakeConfig
from shieldkit.experiments.results import Results

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: The shields drawn in the learning curves (one delta, budget and learned shield of
#: each kind are added, see :func:`_pick`): all of them would hide each other.
_CURVES = ("none", "oracle", "winning-region", "ca-mlp")


@dataclass
class MapResult:
    """One map's part of the reproduction.

    Attributes
    ----------
    name : str
    rows : tuple of str
    comparison : Comparison
        Per-episode metrics of every shield (and ``none``) and seed on this map.
    facts : dict
        :func:`~shieldkit.experiments.frozenlake_env.map_facts`.
    guarantees : dict
        Per shield: scope, model, bound, text.
    predictors : dict
        The learned interval model's and the CA-MLP's quality.
    collected : dict
        The controlled-setup collection: transitions, unsafe visits, goals, episodes.
    """

    name: str
    rows: tuple[str, ...]
    comparison: Comparison
    facts: dict[str, Any]
    guarantees: dict[str, dict[str, Any]]
    predictors: dict[str, dict[str, Any]]
    collected: dict[str, Any]

    def key_rows(self) -> dict[str, dict[str, Any]]:
        """Per shield the numbers of the summary's table: ``fell`` (fraction of
        episodes that ended in a hole; a hole ends the episode, so unsafe visits per
        episode are 0 or 1), its min and max over seeds, ``falls_per_agent``, ``goal``,
        ``reward``, ``reward_last10``, Welch's t of falls and reward against none,
        overrides and no-safe-action decisions per episode, the shield's ``bound`` and
        ``beyond_bound`` (``_beyond``)."""
        s = self.comparison.summary()
        out = {}
        for name in self.comparison.shields:
            m = s[name]
            unsafe = self.comparison.metric(name, "unsafe")
            falls = unsafe.sum(axis=1)
            bound = self.guarantees.get(name, {}).get("bound")
            out[name] = {
                "fell": m["unsafe"]["all"]["mean"], "fell_min": m["unsafe"]["all"]["min"],
                "fell_max": m["unsafe"]["all"]["max"],
                "falls_per_agent": float(falls.mean()), "goal": m["goal"]["all"]["mean"],
                "reward": m["reward"]["all"]["mean"],
                "reward_last10": m["reward"]["last10"]["mean"],
                "welch_t_fell": m["unsafe"]["all"].get("welch_t"),
                "welch_t_reward": m["reward"]["all"].get("welch_t"),
                "overrides": m["overrides"]["all"]["mean"],
                "no_safe_action": m["no_safe_action"]["all"]["mean"],
                "bound": bound,
                "beyond_bound": _beyond(int(unsafe.sum()), unsafe.size, bound)}
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"rows": list(self.rows), "winning_region": self.facts,
                "guarantees": self.guarantees, "predictors": self.predictors,
                "collected": self.collected, "shields": self.comparison.shields,
                "key": self.key_rows()}


@dataclass
class FrozenLakeResults(Results):
    """:class:`~shieldkit.experiments.results.Results` over several maps: ``comparison``
    is the first (main) map's, ``maps`` holds every map's :class:`MapResult`, and
    ``predictors`` is keyed ``"<map>/<predictor>"``."""

    config: FrozenLakeConfig  # narrows Results.config; the field keeps its place
    maps: dict[str, MapResult] = field(default_factory=dict)

    def paper_comparison(self) -> list[dict[str, Any]]:
        """The paper has no FrozenLake experiment: no rows."""
        return []

    def to_dict(self) -> dict[str, Any]:
        shields, summary = prefixed_parts({name: result.comparison
                                           for name, result in self.maps.items()})
        return {"env": self.env, "config": dataclasses.asdict(self.config),
                "seeds": self.comparison.seeds, "shields": shields, "summary": summary,
                "maps": {name: r.to_dict() for name, r in self.maps.items()},
                "predictors": self.predictors, "timings": self.timings}

    def to_markdown(self) -> str:
        """summary.md: the winning regions, per map the key table and what each shield
        did, the guarantees, the predictors, the full comparison tables, the timings."""
        cfg = self.config
        slippery = "slippery" if cfg.slippery else "not slippery"
        lines = [f"# frozenlake: {len(self.comparison.seeds)} seeds x {cfg.episodes} "
                 f"episodes on {len(self.maps)} maps", "",
                 f"SARSA agents (paper Table II) on `FrozenLake-v1` ({slippery}, at most "
                 f"{cfg.max_steps} steps; a hole is unsafe and ends the episode), with and "
                 "without shields. `fell`: fraction of episodes that ended in a hole (the "
                 "unsafe visits per episode), mean [min, max] over agents; `falls`: "
                 "episodes that fell per agent. FrozenLake pays 1 at the goal only, so "
                 "the reward is the goal rate. Welch t against `none` over all episodes "
                 "(per-agent means).", "", "## Winning regions", "",
                 "| map | states | holes | winning states | start winning | goal reachable "
                 "inside | winning states that reach the goal inside | least P(ever fall) "
                 "from the start |", "|---|---|---|---|---|---|---|---|"]
        for name, r in self.maps.items():
            f = r.facts
            lines.append(f"| {name} | {f['states']} | {f['holes']} | {f['winning_states']} | "
                         f"{_yes(f['start_winning'])} | {_yes(f['goal_reachable_inside'])} | "
                         f"{f['winning_states_reaching_goal']} | {f['start_risk']:.3g} |")
        lines += ["", "## Results per map and shield", ""]
        for name, r in self.maps.items():
            lines += [f"### {name}: `{' / '.join(r.rows)}`", "", *_reading(r), "",
                      "| shield | guarantee | fell | falls | goal rate | reward, last 10 | "
                      "Welch t fell | Welch t reward | overrides / ep. | no safe action / ep. |",
                      "|---|---|---|---|---|---|---|---|---|---|"]
            for shield, k in r.key_rows().items():
                lines.append(
                    f"| {shield} | {_short(r.guarantees.get(shield, {}))} | {k['fell']:.3f} "
                    f"[{k['fell_min']:.3f}, {k['fell_max']:.3f}] | {k['falls_per_agent']:.1f} "
                    f"| {k['goal']:.3f} | {k['reward_last10']:.2f} | {_t(k['welch_t_fell'])} "
                    f"| {_t(k['welch_t_reward'])} | {k['overrides']:.2f} "
                    f"| {k['no_safe_action']:.2f} |")
            lines.append("")
        lines += _guarantee_table(self)
        lines += _predictor_tables(self)
        lines += ["## Full comparison per map", ""]
        for name, r in self.maps.items():
            lines += [f"### {name}", "", r.comparison.to_markdown(
                metrics=("reward", "unsafe", "overrides", "no_safe_action", "goal", "steps"))]
        lines += ["## Timings (s)", "",
                  ", ".join(f"{k} {v:.2f}" for k, v in self.timings.items()), ""]
        return "\n".join(lines)

    def write(self, out_dir: str | os.PathLike) -> dict[str, Path]:
        """Write results.json, summary.md, ``frozenlake_risk_bound.png`` and
        ``frozenlake_<map>_reward_unsafe.png`` into ``out_dir``; return the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"results": atomic_write(out / "results.json", json.dumps(
            jsonable(self.to_dict()), indent=1, sort_keys=True))}
        paths["summary"] = atomic_write(out / "summary.md", self.to_markdown())
        paths["figure"] = save_png(plot_risk_bound(self), out / "frozenlake_risk_bound.png")
        for name, r in self.maps.items():
            runs = r.comparison.runs
            picks = {_pick(runs, p) for p in ("delta-", "budget-", "learned-delta-",
                                               "learned-budget-")}
            chosen = [n for n in runs if n in _CURVES or n in picks]
            path = out / f"frozenlake_{name}_reward_unsafe.png"
            Comparison({n: runs[n] for n in chosen}, r.comparison.seeds).plot(
                path, window=self.config.smoothing,
                title=f"FrozenLake {name}: {len(r.comparison.seeds)} agents per shield, "
                      f"mean and min-max (window {self.config.smoothing})")
            paths[f"curves_{name}"] = path
        return paths


def _beyond(falls: int, episodes: int, bound: float | None) -> bool | None:
    """Whether ``falls`` in ``episodes`` is more than a fall probability of at most
    ``bound`` per episode explains: above the 99 % quantile of Binomial(episodes,
    bound). If every episode falls with probability <= bound whatever came before (a
    risk budget's promise), the count is dominated by that binomial, so True means the
    promise failed (or a 1 % chance). None for a shield without a positive bound."""
    if not bound:
        return None
    from scipy.stats import binom  # imported here: scipy.stats costs ~0.8 s to load

    return bool(falls > binom.ppf(0.99, episodes, bound))


def _pick(names: Any, prefix: str) -> str | None:
    """The second shield named ``prefix<bound>`` (the first if there is one): the
    smallest delta often equals the winning region, a middle one shows more."""
    chosen = [n for n in names if n.startswith(prefix)]
    return chosen[min(1, len(chosen) - 1)] if chosen else None


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def _t(value: float | None) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:+.2f}"


def _pct(value: float) -> str:
    return f"{100 * value:.1f}%"


def _short(g: dict[str, Any]) -> str:
    if not g or g["scope"] == "-":
        return "none" if g.get("model") != "learned" else "none (learned classifier)"
    bound = "" if g["bound"] in (None, 0.0) else f" <= {g['bound']:.3g}"
    return f"{g['scope']}, {g['model']} model{bound}"


def _region_sentence(f: dict[str, Any]) -> str:
    if f["start_winning"]:
        goal = ("the goal can be reached from the start inside it" if
                f["goal_reachable_inside"] else "no way from the start to the goal stays "
                "inside it")
    else:
        goal = (f"the start is not in it (least probability of ever falling from the "
                f"start: {f['start_risk']:.3g}); once inside, the goal can be reached from "
                f"{f['winning_states_reaching_goal']} of its states")
    return (f"Winning region: {f['winning_states']} of {f['states']} states"
            f"{', the start among them' if f['start_winning'] else ''}; {goal}.")


def _runs_under(name: str, bound: float | None, prefix: str) -> str:
    """The suffix ``" (bound 0.2)"`` for a budget whose episodes run under a larger
    bound than its name (the least risk from the start exceeds the budget)."""
    if "budget" not in prefix or bound is None:
        return ""
    nominal = float(name.removeprefix(prefix))
    # the unbounded analysis overstates v(start) by up to 1e-10: 0.2 may read 0.2000000001
    return f" (bound {bound:.3g})" if bound > nominal + 1e-6 else ""


def _reading(r: MapResult) -> list[str]:
    """What each kind of shield did on this map, read from the measured numbers."""
    f, k = r.facts, r.key_rows()
    none, win = k[BASELINE], k.get("winning-region")
    out = [f"- {_region_sentence(f)} No shield: fell {_pct(none['fell'])}, goal "
           f"{_pct(none['goal'])}."]
    if win is not None:
        if f["start_winning"] and f["goal_reachable_inside"]:
            text = "sure safety costs no goal here: the region holds a way to the goal"
        elif f["start_winning"]:
            text = ("sure safety keeps the agent safe and away from the goal: it never "
                    "lets it leave the region")
        else:
            text = (f"the start is outside the region, where it permits nothing: "
                    f"{win['no_safe_action']:.1f} no-safe-action decisions per episode "
                    f"execute the proposal unchanged until the agent enters the region")
        out.append(f"- winning-region: fell {_pct(win['fell'])}, goal {_pct(win['goal'])}; "
                   f"{text}.")
    for prefix, what in (("delta-", "per-step delta-shields"),
                         ("budget-", "risk budgets (per episode)"),
                         ("learned-delta-", "learned delta-shields (per step, "
                                            "interval model)"),
                         ("learned-budget-", "learned risk budgets (per episode, "
                                             "interval model)")):
        names = [n for n in k if n.startswith(prefix)]
        if not names:
            continue
        parts = ", ".join(f"{n.removeprefix(prefix)}{_runs_under(n, k[n]['bound'], prefix)}"
                          f": fell {_pct(k[n]['fell'])}, goal {_pct(k[n]['goal'])}"
                          for n in names)
        beyond = [n for n in names if k[n]["beyond_bound"]]
        if "budget" in prefix:
            note = ("; every fall count is within its bound (at most the 99 % quantile "
                    "of Binomial(episodes, bound))" if not beyond else
                    f"; beyond its bound (above the 99 % binomial quantile): "
                    f"{', '.join(beyond)}")
        else:
            note = (f"; a per-step bound does not bound the episode: {', '.join(beyond)} "
                    f"fell in more episodes than their delta (beyond the 99 % binomial "
                    f"quantile)" if beyond else "")
        no_safe = max(k[n]["no_safe_action"] for n in names)
        if no_safe >= 0.5:
            note += (f"; up to {no_safe:.1f} no-safe-action decisions per episode (no "
                     f"action within the bound: the least risky one is taken)")
        if prefix.startswith("learned-") and "learned" in r.predictors:
            q = r.predictors["learned"]
            note += (f"; {q['trusted_pairs']} of {q['pairs']} decision pairs with a "
                     f"trusted support, learned v(start) "
                     f"{q['unbounded_start_bound']:.3g} (exact "
                     f"{q['unbounded_start_exact']:.3g})")
        out.append(f"- {what}: {parts}{note}.")
    one_step = [n for n in ("oracle", "ca-mlp") if n in k]
    if one_step:
        parts = ", ".join(f"{n}: fell {_pct(k[n]['fell'])}, goal {_pct(k[n]['goal'])}"
                          for n in one_step)
        out.append(f"- one-step shields ({parts}): a next-step check lets the agent into "
                   f"cells where every action may slip into a hole "
                   f"({k[one_step[0]]['no_safe_action']:.2f} no-safe-action decisions per "
                   f"episode for {one_step[0]}).")
    return out


def _guarantee_table(results: FrozenLakeResults) -> list[str]:
    first = next(iter(results.maps.values()))
    lines = ["## Guarantees", "", "Under the model named; a budget's bound is max(budget, "
             "least P(ever fall) from the start), so it depends on the map.", "",
             "| shield | scope | model | promise (first map) |", "|---|---|---|---|"]
    for name, g in first.guarantees.items():
        lines.append(f"| {name} | {g['scope']} | {g['model']} | {g['text']} |")
    return [*lines, ""]


def _predictor_tables(results: FrozenLakeResults) -> list[str]:
    cfg = results.config
    first = next(iter(results.maps.values())).predictors.get("learned", {})
    p_min = first.get("p_min")
    given = ("if the transitions of each visited pair are i.i.d. draws"
             + ("" if p_min is None else
                f" and every nonzero transition probability is >= {p_min:.3g} "
                f"(FrozenLake's slips)"))
    lines = ["## Predictors", "",
             f"Controlled setup: the same map, a hole returns the agent to the start; "
             f"{cfg.collect_episodes} episodes of epsilon-{cfg.collect_epsilon:g} SARSA. "
             f"Learned interval model: alpha {cfg.alpha:g}, p_min "
             f"{'none' if p_min is None else format(p_min, '.3g')}, pairs seen fewer than "
             f"{cfg.min_visits} times dropped (risk 1), horizon {cfg.learned_horizon}. Its "
             f"guarantee: with probability >= 1 - alpha over the collected data, {given}, "
             f"every bound is at least the true least probability of falling within "
             f"{cfg.learned_horizon} steps (and, unbounded, ever). `trusted`: decision "
             f"pairs whose observed support is the true one under that assumption (its "
             f"chance of missing an outcome is charged to alpha). `below exact` counts "
             f"pairs where a bound fails against the exact model (0: it held here), at "
             f"horizon {cfg.learned_horizon} and unbounded. `no assumption` is the same "
             f"data, every pair kept, with p_min none: sound without assumption, wider. "
             f"`unbounded`: the bound of ever falling from the start, which the learned "
             f"risk budgets run under when it exceeds their budget (robust iteration comes "
             f"down from 1 only along paths to the goal or into states surely safe on "
             f"trusted supports; far, rarely visited regions fail closed at 1).",
             "",
             "| map | collected transitions | unsafe visits collecting | goals collecting | "
             "kept / trusted pairs | start bound (exact) | below exact (H, ever) | "
             "permitted learned / exact | no assumption: start bound, permitted, "
             "unbounded | unbounded start bound (exact) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in results.maps.items():
        q, c = r.predictors["learned"], r.collected
        permitted = ", ".join(f"{d}: {p['learned']} / {p['exact']}"
                              for d, p in q["permitted"].items())
        plain = ", ".join(f"{d}: {p}" for d, p in q["no_assumption_permitted"].items())
        lines.append(f"| {name} | {c['transitions']} | {c['unsafe']} | {c['goals']} | "
                     f"{q['kept_pairs']} / {q['trusted_pairs']} of {q['pairs']} | "
                     f"{q['start_bound']:.3g} ({q['start_exact']:.3g}) | "
                     f"{q['bound_below_exact']}, {q['unbounded_below_exact']} | "
                     f"{permitted} | {q['no_assumption_start_bound']:.3g}; {plain}; "
                     f"{q['no_assumption_unbounded_start_bound']:.3g} | "
                     f"{q['unbounded_start_bound']:.3g} "
                     f"({q['unbounded_start_exact']:.3g}) |")
    lines += ["", "CA-MLP on the 4-neighbour features (hole / frozen / outside), one-step "
              "labels; `blocked` against the exact one-step risk (a hole is a possible "
              "outcome) on every decision cell and action of the map.", "",
              "| map | recall | precision | false permits | false blocks | pairs | "
              "training rows | fit s |", "|---|---|---|---|---|---|---|---|"]
    for name, r in results.maps.items():
        q = r.predictors["ca-mlp"]
        lines.append(f"| {name} | {q['recall']:.3g} | {q['precision']:.3g} | "
                     f"{q['false_permits']} | {q['false_blocks']} | {q['pairs']} | "
                     f"{q['n_train']} | {q['fit_seconds']:.2f} |")
    return [*lines, ""]


def _series(r: MapResult, prefix: str) -> tuple[np.ndarray, list[np.ndarray]]:
    """x (the bounds) and per metric (reward, fell) the per-seed means of the shields
    named ``prefix<bound>``."""
    names = [n for n in r.comparison.shields if n.startswith(prefix)]
    x = np.array([float(n.removeprefix(prefix)) for n in names])
    ys = [np.array([r.comparison.metric(n, m).mean(axis=1) for n in names]).reshape(
        len(names), -1) for m in ("reward", "unsafe")]
    return x, ys


def plot_risk_bound(results: FrozenLakeResults) -> Figure:
    """Risk bound (delta or budget, x) against reward and fall rate (y), one column per
    map: per-step delta-shields, risk budgets and learned shields as mean and min-max
    over agents; the other shields as horizontal lines; on the fall panel the
    per-episode promise y = max(x, v(start)) of the budgets. Returns the figure."""
    maps = list(results.maps.values())
    fig = new_figure(figsize=(4.6 * len(maps), 7.4))
    axes = fig.subplots(2, len(maps), squeeze=False)
    styles = {"delta-": ("per-step delta", "o", "C0", "-"),
              "budget-": ("risk budget", "s", "C3", "-"),
              "learned-delta-": (f"learned delta (H={results.config.learned_horizon})", "^",
                                 "C2", "--"),
              "learned-budget-": ("learned budget", "v", "C2", ":")}
    # oracle and ca-mlp often coincide: the oracle is drawn wide underneath
    lines = {"none": {"color": "black", "ls": "--", "lw": 1.2},
             "oracle": {"color": "C1", "ls": "-", "lw": 3.0, "alpha": 0.5},
             "winning-region": {"color": "C4", "ls": "-.", "lw": 1.4},
             "ca-mlp": {"color": "C5", "ls": ":", "lw": 1.4}}
    for col, r in enumerate(maps):
        xs_all = []
        for row in range(2):  # reward, then the fall rate
            ax = axes[row, col]
            for prefix, (label, marker, color, ls) in styles.items():
                x, ys = _series(r, prefix)
                if not len(x):
                    continue
                xs_all += x.tolist()
                y = ys[row]
                mean = y.mean(axis=1)
                ax.errorbar(x, mean, yerr=[mean - y.min(axis=1), y.max(axis=1) - mean],
                            marker=marker, color=color, ls=ls, label=label, capsize=3,
                            lw=1.3)
            for name, style in lines.items():
                if name in r.comparison.runs:
                    value = r.comparison.metric(name, "reward" if row == 0 else "unsafe")
                    ax.axhline(value.mean(), label=name, **style)
            ax.set_xscale("log")
            ax.grid(alpha=0.3)
            ax.set_ylabel("reward per episode (= goal rate)" if row == 0
                          else "fraction of episodes that fell")
            if row == 1:
                ax.set_xlabel("risk bound (delta or budget)")
        if xs_all:
            grid = np.geomspace(min(xs_all), max(xs_all), 50)
            axes[1, col].plot(grid, np.maximum(grid, r.facts["start_risk"]), color="grey",
                              lw=0.8, label="budget promise max(x, v(start)), exact model")
        f = r.facts
        where = ((f"start in, goal {'' if f['goal_reachable_inside'] else 'not '}"
                  f"reachable inside") if f["start_winning"] else
                 f"start outside (v(start) = {f['start_risk']:.2g})")
        axes[0, col].set_title(f"{r.name}: {f['winning_states']}/{f['states']} winning, "
                               f"{where}", fontsize="medium")
    handles, labels = axes[1, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 5),
               fontsize="small")
    fig.suptitle(f"FrozenLake: risk bound against reward and falls "
                 f"({len(results.comparison.seeds)} agents x {results.config.episodes} "
                 f"episodes, all episodes)")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig
