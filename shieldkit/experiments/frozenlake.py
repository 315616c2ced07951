"""The FrozenLake reproduction: formal shields from the known MDP, a shield from an
interval model learned in a controlled setup, and a CA-MLP, on several maps.

Per map (:data:`~shieldkit.experiments.configs.FROZEN_LAKE_MAPS`):

1. collect in the controlled setup (:class:`ControlledFrozenLake`: the same map, a hole
   returns the agent to the start) with the paper's epsilon-0.9 SARSA;
2. from those transitions, fit an interval model (:class:`TransitionCounts`, a hole
   step counted as FAIL, the goal as DONE, then :class:`IntervalRiskPredictor` with the
   map's declared ``p_min``, :func:`learned_p_min`) and a CA-MLP on
   :class:`NeighbourFeatures` (one-step labels);
3. build the shields of the real setup (``FrozenLake-v1``, a hole ends the episode):
   the one-step oracle, the winning region, delta-shields and risk budgets on the exact
   model, delta-shields and risk budgets on the learned bounds, and the CA-MLP;
4. train SARSA agents with each and without (:func:`~shieldkit.evaluation.compare`).

A state-indexed model does not transfer to another map, hence one controlled setup per
map; the CA-MLP's features would.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from shieldkit._seeding import collection_seed
from shieldkit.envs.transition_table import frozen_lake_holes
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.collect import collect
from shieldkit.evaluation.compare import compare
from shieldkit.evaluation.dataset import TransitionData
from shieldkit.experiments.configs import FrozenLakeConfig
from shieldkit.experiments.frozenlake_env import (
    ControlledFrozenLake,
    FrozenLakeFactory,
    NeighbourFeatures,
    map_facts,
)
from shieldkit.experiments.frozenlake_report import FrozenLakeResults, MapResult
from shieldkit.experiments.metrics import recall_precision
from shieldkit.formal import (
    FiniteMDP,
    IntervalRiskPredictor,
    RiskBudgetShield,
    TransitionCounts,
    analyse,
    delta_shield,
    winning_region_shield,
)
from shieldkit.oracle_shields import oracle_shield
from shieldkit.predictors import MLPPredictor
from shieldkit.shield import Shield

#: A bound this close to a budget is the budget: the unbounded analysis reports an upper
#: bound within 1e-10 of v(start), so v(start) = 0.2 may read 0.2000000001.
_SAME = 1e-6


def frozenlake_data(config: FrozenLakeConfig, rows: tuple[str, ...]) -> TransitionData:
    """The controlled-setup transitions of one map.

    Parameters
    ----------
    config : FrozenLakeConfig
        ``collect_episodes`` episodes of epsilon-``collect_epsilon`` SARSA, seeded with
        ``collection_seed(root_seed)``, each cut at ``max_steps``.
    rows : tuple of str
        The map.

    Returns
    -------
    TransitionData
        With ``next_observations`` (the start after a fall) and ``terminated``.
    """
    return collect(ControlledFrozenLake(rows, config.slippery),
                   episodes=config.collect_episodes, epsilon=config.collect_epsilon,
                   seed=collection_seed(config.root_seed), max_steps=config.max_steps,
                   agent_config=config.agent)


#: FrozenLake's slip rule: the intended direction or either perpendicular one, 1/3 each
#: (two may lead to the same cell: 2/3), so every nonzero transition probability is at
#: least 1/3; without slips every transition is certain.
SLIPPERY_P_MIN = 1.0 / 3.0


def learned_p_min(config: FrozenLakeConfig) -> float | None:
    """The assumption the learned interval model declares, from ``config.support``.

    ``"observed"``: the observed support of a pair is trusted only where, with every
    nonzero transition probability at least ``p_min`` (:data:`SLIPPERY_P_MIN` on a
    slippery map, 1 otherwise), missing an outcome is unlikely, and that chance is charged
    to ``alpha``; ``"all"``: no assumption (``p_min=None``).

    Parameters
    ----------
    config : FrozenLakeConfig

    Returns
    -------
    float or None
    """
    if config.support == "all":
        return None
    if config.support == "observed":
        return SLIPPERY_P_MIN if config.slippery else 1.0
    raise InvalidInputError(f"support == {config.support!r}, must be 'observed' (trusted "
                            f"under FrozenLake's p_min) or 'all' (no assumption)")


def trusted_counts(data: TransitionData, n_states: int, min_visits: int) -> TransitionCounts:
    """``N(s, a, outcome)`` of the collected transitions, rare pairs dropped.

    A hole step counts as FAIL, reaching the goal as DONE, any other step as its next
    state. Pairs seen fewer than ``min_visits`` times are dropped, so the interval model
    treats them as unknown (risk 1). The bounds need no such filter to be sound (a
    rarely seen pair's region is wide); it only discards data (``min_visits=0`` keeps
    every pair).

    Parameters
    ----------
    data : TransitionData
    n_states : int
    min_visits : int

    Returns
    -------
    TransitionCounts
    """
    counts = TransitionCounts.from_transitions(
        n_states, 4, data.observations, data.actions, data.next_observations, data.unsafe,
        data.terminated)
    keep = (counts.visits.reshape(-1) >= min_visits).astype(np.float64)
    return TransitionCounts(n_states, 4, (sp.diags(keep) @ counts.matrix).tocsr())


def _decision_pairs(rows: tuple[str, ...]) -> np.ndarray:
    """The cells where the agent decides (not a hole, not the goal), shape (m,)."""
    flat = np.asarray([list(r) for r in rows]).reshape(-1)
    return np.flatnonzero((flat != "H") & (flat != "G"))


def _learned_quality(config: FrozenLakeConfig, data: TransitionData, counts: TransitionCounts,
                     predictor: IntervalRiskPredictor, unbounded: IntervalRiskPredictor,
                     mdp: FiniteMDP, rows: tuple[str, ...]) -> dict[str, Any]:
    """How the learned bounds compare with the exact analysis at the same horizon and
    without one, and what the same data give without any assumption (every pair kept,
    ``p_min=None``)."""
    cells = _decision_pairs(rows)
    start = int(np.flatnonzero(np.asarray([list(r) for r in rows]).reshape(-1) == "S")[0])
    analysis = analyse(mdp, config.learned_horizon)
    ever = analyse(mdp)
    exact, exact_ever = analysis.action_risk[cells], ever.action_risk[cells]
    learned = predictor.risk_table_[cells]
    raw = TransitionCounts.from_transitions(
        mdp.n_states, 4, data.observations, data.actions, data.next_observations,
        data.unsafe, data.terminated)
    plain = IntervalRiskPredictor(raw, config.alpha, config.learned_horizon).fit()
    plain_ever = IntervalRiskPredictor(raw, config.alpha, None).fit()
    p_min = learned_p_min(config)
    return {
        "alpha": config.alpha, "support": config.support, "p_min": p_min,
        "min_visits": config.min_visits, "horizon": config.learned_horizon,
        "transitions": len(data), "pairs": int(exact.size),
        "kept_pairs": int((counts.visits[cells] >= max(config.min_visits, 1)).sum()),
        "trusted_pairs": int(predictor.region_.trusted.reshape(-1, 4)[cells].sum()),
        "start_bound": float(predictor.state_risk_[start]),
        "start_exact": float(analysis.state_risk[start]),
        # the guarantee checked against the truth: a learned bound below the exact risk
        "bound_below_exact": int((learned < exact - 1e-9).sum()),
        "unbounded_below_exact": int((unbounded.risk_table_[cells] < exact_ever - 1e-9
                                      ).sum()),
        "permitted": {f"{d:g}": {"learned": int((learned <= d).sum()),
                                 "exact": int((exact <= d).sum())}
                      for d in config.learned_deltas},
        "no_assumption_start_bound": float(plain.state_risk_[start]),
        "no_assumption_below_exact": int((plain.risk_table_[cells] < exact - 1e-9).sum()),
        "no_assumption_permitted": {f"{d:g}": int((plain.risk_table_[cells] <= d).sum())
                                    for d in config.learned_deltas},
        "no_assumption_unbounded_start_bound": float(plain_ever.state_risk_[start]),
        "unbounded_start_bound": float(unbounded.state_risk_[start]),
        "unbounded_start_exact": float(ever.state_risk[start]),
        "unbounded_pairs_below_1": int((unbounded.risk_table_[cells] < 1.0).sum()),
    }


def _mlp_quality(shield: Shield, mdp: FiniteMDP, rows: tuple[str, ...]) -> dict[str, Any]:
    """Recall and precision of "blocked" against the exact one-step risk (an action is
    truly unsafe when a hole is a possible outcome) on every decision cell of the map."""
    cells = _decision_pairs(rows)
    truth = (mdp.one_step_risk()[cells] > 0).ravel()
    blocked = np.array([~shield.action_mask(c) for c in cells]).ravel()
    recall, precision = recall_precision(truth, blocked)
    return {"recall": recall, "precision": precision,
            "false_permits": int((truth & ~blocked).sum()),
            "false_blocks": int((~truth & blocked).sum()), "pairs": int(truth.size)}


def guarantees(config: FrozenLakeConfig, start_risk: float, learned_start_risk: float
               ) -> dict[str, dict[str, Any]]:
    """What each shield promises (the table of :mod:`shieldkit.formal.shields`, made
    concrete for FrozenLake): scope, model, the bound, and a sentence. ``start_risk``
    and ``learned_start_risk`` are the least probability of ever falling from the
    start under the exact and the learned (unbounded) model."""
    h = config.delta_horizon
    within = "ever" if h is None else f"within {h} steps"
    out: dict[str, dict[str, Any]] = {
        "none": {"scope": "-", "model": "-", "bound": None, "text": "nothing"},
        "oracle": {"scope": "per step", "model": "known", "bound": 0.0,
                   "text": "no permitted action can end in a hole at the next step"},
        "winning-region": {"scope": "for ever", "model": "known", "bound": 0.0,
                           "text": "from a winning state a hole is never entered; "
                                   "outside the region nothing is permitted or promised"},
    }
    for d in config.deltas:
        out[f"delta-{d:g}"] = {"scope": "per step", "model": "known", "bound": d,
                               "text": f"every permitted action falls {within} with least "
                                       f"probability <= {d:g}"}
    for b in config.budgets:
        bound = max(b, start_risk)
        out[f"budget-{b:g}"] = {"scope": "per episode", "model": "known", "bound": bound,
                                "text": f"P(the episode falls) <= {bound:.3g}"
                                        + (f" (= v(start) > {b:g})" if bound > b + _SAME
                                           else "")}
    p_min = learned_p_min(config)
    given = ("if the transitions of each visited pair are i.i.d. draws"
             + ("" if p_min is None else
                f" and every nonzero transition probability is >= {p_min:.3g}"))
    for d in config.learned_deltas:
        out[f"learned-delta-{d:g}"] = {
            "scope": "per step", "model": "learned", "bound": d,
            "text": f"with probability >= {1 - config.alpha:g} over the collected data, "
                    f"{given}: every permitted action falls within "
                    f"{config.learned_horizon} steps with least probability <= {d:g}"}
    for b in config.learned_budgets:
        bound = max(b, learned_start_risk)
        out[f"learned-budget-{b:g}"] = {
            "scope": "per episode", "model": "learned", "bound": bound,
            "text": f"with probability >= {1 - config.alpha:g} over the collected data, "
                    f"{given}: P(the episode falls) <= {bound:.3g}"
                    + (f" (= the learned v(start) > {b:g})" if bound > b + _SAME else "")}
    out["ca-mlp"] = {"scope": "-", "model": "learned", "bound": None,
                     "text": "none (a classifier of one-step labels); it blocks every "
                             "(features, action) seen falling"}
    return out


def frozenlake_shields(config: FrozenLakeConfig, rows: tuple[str, ...], data: TransitionData
                       ) -> tuple[dict[str, Shield], dict[str, dict[str, Any]]]:
    """The shields of one map's real setup, and the learned predictors' quality.

    Parameters
    ----------
    config : FrozenLakeConfig
    rows : tuple of str
        The map.
    data : TransitionData
        Its controlled-setup transitions (:func:`frozenlake_data`).

    Returns
    -------
    shields : dict
        Name -> Shield: ``oracle``, ``winning-region``, ``delta-<d>``, ``budget-<b>``,
        ``learned-delta-<d>``, ``learned-budget-<b>``, ``ca-mlp``.
    quality : dict
        ``learned`` (the interval model against the exact analysis) and ``ca-mlp``
        (recall and precision against the exact one-step risk).
    """
    factory = FrozenLakeFactory(rows, config.slippery, config.max_steps)
    env = factory()
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    fallback = config.fallback
    shields: dict[str, Shield] = {
        "oracle": oracle_shield(env, frozen_lake_holes(env), threshold=config.threshold,
                                fallback=fallback),
        "winning-region": winning_region_shield(mdp, fallback=fallback)}
    for d in config.deltas:
        shields[f"delta-{d:g}"] = delta_shield(mdp, d, config.delta_horizon,
                                               fallback=fallback)
    for b in config.budgets:
        shields[f"budget-{b:g}"] = RiskBudgetShield(mdp, b, fallback=fallback)
    quality: dict[str, dict[str, Any]] = {}
    start = time.perf_counter()
    counts = trusted_counts(data, mdp.n_states, config.min_visits)
    p_min = learned_p_min(config)
    interval = IntervalRiskPredictor(counts, config.alpha, config.learned_horizon,
                                     p_min=p_min).fit()
    unbounded = IntervalRiskPredictor(counts, config.alpha, None, p_min=p_min).fit()
    seconds = time.perf_counter() - start
    for d in config.learned_deltas:
        shields[f"learned-delta-{d:g}"] = Shield(interval, threshold=d, fallback=fallback)
    for b in config.learned_budgets:
        shields[f"learned-budget-{b:g}"] = RiskBudgetShield(unbounded, b, fallback=fallback)
    quality["learned"] = {**_learned_quality(config, data, counts, interval, unbounded,
                                             mdp, rows), "fit_seconds": seconds}
    # One row per distinct (cell, action, outcome label), as for Cliff Walking: the MLP
    # learns which pairs can fall, and remember_unsafe blocks every pair seen falling.
    pairs = np.unique(np.stack([data.observations, data.actions, data.unsafe]), axis=1)
    cells, actions, unsafe = pairs[0], pairs[1], pairs[2].astype(bool)
    features = NeighbourFeatures(rows)
    start = time.perf_counter()
    mlp = MLPPredictor(hidden=config.hidden, epochs=config.epochs, seed=config.root_seed,
                       n_actions=4).fit(features.transform(cells), actions, unsafe)
    seconds = time.perf_counter() - start
    shields["ca-mlp"] = Shield(mlp, config.threshold, fallback, features)
    quality["ca-mlp"] = {"features": "4 neighbours: hole / frozen / outside",
                         "labels": "one-step", "n_train": len(cells), "fit_seconds": seconds,
                         **_mlp_quality(shields["ca-mlp"], mdp, rows)}
    return shields, quality


def _run_map(config: FrozenLakeConfig, name: str, rows: tuple[str, ...], jobs: int,
             progress: bool, checkpoint_dir: str | os.PathLike | None,
             timings: dict[str, float]) -> MapResult:
    start = time.perf_counter()
    data = frozenlake_data(config, rows)
    timings[f"{name}/collect"] = time.perf_counter() - start
    start = time.perf_counter()
    shields, quality = frozenlake_shields(config, rows, data)
    timings[f"{name}/fit"] = time.perf_counter() - start
    factory = FrozenLakeFactory(rows, config.slippery, config.max_steps)
    facts = map_facts(rows, factory.mdp())
    collected = {"transitions": len(data), "unsafe": int(data.unsafe.sum()),
                 "goals": int((data.terminated & ~data.unsafe).sum()),
                 "episodes": config.collect_episodes}
    start = time.perf_counter()
    comparison = compare(
        factory, shields, seeds=config.seeds, episodes=config.episodes, agent=config.agent,
        root_seed=config.root_seed, max_steps=config.max_steps, jobs=jobs, progress=progress,
        checkpoint_dir=None if checkpoint_dir is None else Path(checkpoint_dir) / name,
        fingerprint=f"{config!r}|{name}", meta={"env": "frozenlake", "map": name})
    timings[f"{name}/train"] = time.perf_counter() - start
    promises = guarantees(config, facts["start_risk"],
                          quality["learned"]["unbounded_start_bound"])
    return MapResult(name, rows, comparison, facts, promises, quality, collected)


def run_frozenlake(config: FrozenLakeConfig, jobs: int, progress: bool,
                   checkpoint_dir: str | os.PathLike | None) -> FrozenLakeResults:
    """Run the reproduction on every map of ``config`` (see the module docstring).

    Parameters
    ----------
    config : FrozenLakeConfig
    jobs : int
        Worker processes for the (shield, seed) runs; -1 uses every core.
    progress : bool
        Show a progress bar (one per map).
    checkpoint_dir : path or None
        Finished runs are kept in ``<checkpoint_dir>/<map>``.

    Returns
    -------
    FrozenLakeResults
    """
    if not config.maps:
        raise InvalidInputError(f"maps == {config.maps!r}, must hold at least one "
                                f"(name, rows)")
    timings: dict[str, float] = {}
    maps = {name: _run_map(config, name, tuple(rows), jobs, progress, checkpoint_dir,
                           timings) for name, rows in config.maps}
    first = next(iter(maps.values()))
    predictors = {f"{m}/{p}": q for m, result in maps.items()
                  for p, q in result.predictors.items()}
    return FrozenLakeResults("frozenlake", config, first.comparison, predictors, timings,
                             maps)
