"""The formal shields' checks as figures: agreement with Storm, and simulation against
each guarantee.

Usage (from the checkout, with ``shieldkit[storm]`` installed)::

    python -m tests.formal.report [--out docs/formal_checks.md]

It measures what ``tests/formal/test_storm.py`` and ``tests/formal/test_simulation.py``
assert, with their models, runners and cases (``tests/_support/storm.py`` and
``tests/_support/simulation.py``), on the same seeds and numbers of episodes, and writes the largest
difference from Storm per model and horizon, and per shield the observed failure
fraction against its bound with the one-sided 99.9 % Clopper-Pearson bounds.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import sys
from pathlib import Path

import numpy as np
from scipy.stats import beta

from shieldkit._io import atomic_write
from shieldkit.formal import RiskBudgetShield, delta_shield, winning_region_shield
from tests._support import mdps, storm
from tests._support import simulation as sim


def upper_bound(failures: int, trials: int, confidence: float = sim.CONFIDENCE) -> float:
    """One-sided Clopper-Pearson upper confidence bound of a binomial proportion."""
    return 1.0 if failures == trials else float(beta.ppf(confidence, failures + 1,
                                                         trials - failures))


def storm_section() -> list[str]:
    lines = ["## Agreement with Storm", "",
             "Largest |shieldkit - Storm| over every state (state risk `v`) and every "
             "(state, action) (action risk `q`), per model and horizon "
             "(`analyse(mdp, H)` against Storm's `Pmin=? [F<=H \"unsafe\"]`, expanded by "
             "one step for `q`; H = inf: Storm's sound value iteration at relative "
             "precision 1e-12). The tests require at most 1e-9.", "",
             "| model | states | " + " | ".join(f"H={h if h else 'inf'}"
                                                for h in storm.HORIZONS) + " |",
             "|---|---:|" + "---|" * len(storm.HORIZONS)]
    for name in storm.MODELS:
        try:
            mdp, model = storm.load_model(name)
        except BaseException as exc:  # pytest.skip for a Taxi without is_rainy
            lines.append(f"| {name} | | skipped: {exc} |")
            continue
        cells = []
        for horizon in storm.HORIZONS:
            state, action = storm.disagreement(mdp, horizon, model=model)
            cells.append(f"{state:.1e} / {action:.1e}")
        lines.append(f"| {name} | {mdp.n_states} | " + " | ".join(cells) + " |")
    lines += ["", "Cells: state risk / action risk."]
    return lines


def simulation_section() -> list[str]:
    lines = ["## Simulation against each guarantee", "",
             f"A uniformly random proposer, seeded as in `tests/formal/test_simulation.py`; "
             f"episodes of at most {sim.MAX_STEPS} steps on the model's own table. "
             f"`CP` are the one-sided {sim.CONFIDENCE:.1%} Clopper-Pearson bounds of the "
             f"failure fraction; a check fails when the lower one exceeds the bound.", "",
             "### Risk budget (per episode: P(the episode fails) <= delta)", "",
             "| model | delta | episodes | failed | fraction | CP lower | CP upper | "
             "doubled budget: fraction, CP lower |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for name, delta, episodes in sim.BUDGET_CASES:
        failures = sim.budget_failures(name, RiskBudgetShield(sim.MODELS[name], delta),
                                       episodes, 0)
        doubled = sim.budget_failures(name, sim.TwiceTheBudget(sim.MODELS[name], delta),
                                      episodes, 0)
        lines.append(
            f"| {name} | {delta} | {episodes} | {failures} | {failures / episodes:.4f} | "
            f"{sim.lower_bound(failures, episodes):.4f} | "
            f"{upper_bound(failures, episodes):.4f} | {doubled / episodes:.4f}, "
            f"{sim.lower_bound(doubled, episodes):.4f} |")
    lines += ["", "### Delta shield (per step: every permitted action fails within H with "
                  "least probability <= delta)", "",
              "Every decision of 300 episodes in which something was permitted; exact: the "
              "largest true H-step risk among the permitted actions; simulated: one "
              "rollout per decision (the action, then the safest continuation).", "",
              "| model | delta | H | decisions | largest exact risk | simulated fraction | "
              "CP lower | CP upper |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, delta, horizon in sim.DELTA_CASES:
        shield = delta_shield(sim.MODELS[name], delta, horizon)
        states, actions = sim.delta_decisions(name, shield, 300, seed=0)
        exact = mdps.brute_force_risk(sim.MODELS[name], horizon)[states, actions].max()
        failed = sim.rollouts(sim.MODELS[name], states, actions, horizon,
                              np.random.default_rng(1))
        k, n = int(failed.sum()), len(failed)
        lines.append(f"| {name} | {delta} | {horizon} | {n} | {exact:.4f} | {k / n:.4f} | "
                     f"{sim.lower_bound(k, n):.4f} | {upper_bound(k, n):.4f} |")
    lines += ["", "### Winning region (sure safety from a winning state)", "",
              "| model | episodes from random winning states | failed | steps outside the "
              "region |", "|---|---:|---:|---:|"]
    for name in sim.MODELS:
        failures, outside = sim.winning_failures(
            name, winning_region_shield(sim.MODELS[name]), 300, 0)
        lines.append(f"| {name} | 300 | {failures} | {outside} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="markdown file (default: print)")
    args = parser.parse_args(argv)
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# Formal shields: checks", "",
             f"Measured {now} with `python -m tests.formal.report`.", "",
             *storm_section(), "", *simulation_section(), ""]
    text = "\n".join(lines)
    if args.out:
        atomic_write(Path(args.out), text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
