"""The Cart Pole reproduction: collect in the crib-limited setup, fit one-step and horizon
predictors, train in the full setup, with look-ahead oracles beside them."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldkit._seeding import collection_seed
from shieldkit.discretize import Boxes
from shieldkit.envs.cartpole import (
    SAMPLE_BOUNDS,
    BalanceController,
    CartPoleEnv,
    CartPoleHorizonModel,
    CartPoleModel,
    CartPoleParams,
)
from shieldkit.evaluation.collect import collect
from shieldkit.evaluation.compare import compare
from shieldkit.evaluation.comparison import Comparison
from shieldkit.evaluation.dataset import TransitionData
from shieldkit.experiments.ca_cost import ca_cost, collection_cost
from shieldkit.experiments.cliff import background, fit_timed
from shieldkit.experiments.configs import CartPoleConfig
from shieldkit.experiments.metrics import recall_precision
from shieldkit.experiments.results import Results
from shieldkit.features import Columns, Identity
from shieldkit.predictors import LookupTablePredictor, MLPPredictor, OraclePredictor
from shieldkit.shield import Shield


def _cartpole_env(config: CartPoleConfig, setup: str) -> CartPoleEnv:
    return CartPoleEnv(setup=setup, reward=config.reward,
                       terminate_when_unsafe=config.terminate_when_unsafe)


def cartpole_shields(config: CartPoleConfig, data: TransitionData
                     ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Fit the cart-pole predictors on controlled-setup data (one-step and horizon
    labels); build the full-setup shields. The look-ahead oracles are factories (built
    in each worker: they hold a pymunk space)."""
    states = np.asarray(data.observations, dtype=np.float64)
    angle_features = Columns([2, 3])  # the paper's inputs: theta and theta_dot
    boxes = Boxes.paper_cartpole()
    labels = {"": data.unsafe, "-h": data.horizon_labels(config.horizon)}
    shields: dict[str, Any] = {}
    quality: dict[str, dict[str, Any]] = {}
    for suffix, unsafe in labels.items():
        mlp, seconds = fit_timed(
            MLPPredictor(hidden=config.hidden, epochs=config.epochs,
                         batch_size=config.batch_size,
                         seed=config.root_seed, n_actions=2),
            angle_features.transform(states), data.actions, unsafe)
        shields[f"ca-mlp{suffix}"] = Shield(mlp, config.threshold, config.fallback,
                                            angle_features)
        quality[f"ca-mlp{suffix}"] = {"labels": "one-step" if not suffix else
                                      f"unsafe within {config.horizon} steps",
                                      "n_train": len(states), "unsafe_labels": int(unsafe.sum()),
                                      "fit_seconds": seconds}
        table, seconds = fit_timed(LookupTablePredictor(boxes, n_actions=2), states,
                                    data.actions, unsafe)
        shields[f"table{suffix}"] = Shield(table, config.threshold, config.fallback,
                                           Identity(4))
        quality[f"table{suffix}"] = {**quality[f"ca-mlp{suffix}"], "fit_seconds": seconds}
    shields["oracle"] = _OracleFactory(config, horizon=None)
    shields["oracle-h"] = _OracleFactory(config, horizon=config.horizon)
    _cartpole_quality(config, shields, quality)
    return shields, quality


def cartpole_shield_names(config: CartPoleConfig) -> list[str]:
    """The shields :func:`run_cartpole` compares, ``"none"`` first, in its order: each
    runs ``config.seeds`` agents (one-step and ``-h`` horizon labels, as
    :func:`cartpole_shields` names them)."""
    return ["none", "ca-mlp", "table", "ca-mlp-h", "table-h", "oracle", "oracle-h"]


def _cartpole_quality(config: CartPoleConfig, shields: dict[str, Any],
                      quality: dict[str, dict[str, Any]], samples_per_cell: int = 2) -> None:
    """Recall and precision of "blocked" against the matching oracle (one-step or
    horizon) on uniform samples of every BOXES cell of the full setup (|x| <= 2.4,
    |x_dot| <= 3)."""
    states, _ = Boxes.paper_cartpole().sample(samples_per_cell, seed=config.root_seed,
                                              bounds=SAMPLE_BOUNDS)
    for suffix in ("", "-h"):
        oracle = shields[f"oracle{suffix}"](config.root_seed).predictor
        truth = np.array([oracle.risk_unchecked(s) for s in states]) > 0.5
        for kind in ("ca-mlp", "table"):
            shield = shields[f"{kind}{suffix}"]
            blocked = np.array([~shield.action_mask(s) for s in states])
            recall, precision = recall_precision(truth, blocked)
            quality[f"{kind}{suffix}"].update({
                "recall": recall, "precision": precision,
                "evaluated_on": f"{len(states)} states x 2 actions sampled in every BOXES "
                                f"cell, against oracle{suffix}"})


@dataclass(frozen=True)
class _OracleFactory:
    """Builds a cart-pole oracle shield in the worker that runs it (picklable).

    ``horizon``: None for the one-step oracle, else ``CartPoleHorizonModel``'s, which
    counts the action as step 1 as the horizon labels do (``config.horizon`` for both).
    """

    config: CartPoleConfig
    horizon: int | None

    def __call__(self, seed: int) -> Shield:
        params = CartPoleParams()
        model = (CartPoleModel(params, "full") if self.horizon is None else
                 CartPoleHorizonModel(params, "full", self.horizon,
                                      BalanceController(self.config.backup_gain)))
        return Shield(OraclePredictor(model), self.config.threshold, self.config.fallback,
                      Identity(4))


def cartpole_data(config: CartPoleConfig) -> TransitionData:
    """The controlled-setup transitions the cart-pole predictors learn from."""
    boxes = Boxes.paper_cartpole()
    return collect(_cartpole_env(config, "controlled"), episodes=config.collect_episodes,
                   epsilon=config.collect_epsilon, seed=collection_seed(config.root_seed),
                   state_index=boxes.cell, n_states=boxes.n_cells, max_steps=config.max_steps,
                   agent_config=config.agent)


def run_cartpole(config: CartPoleConfig, jobs: int, progress: bool,
                  checkpoint_dir: str | os.PathLike | None) -> Results:
    """Collect, fit and compare. The predictors are fitted (and torch imported) in a
    thread while the workers already train the agents that need no fitting (none and
    the two oracles); results do not depend on this overlap."""
    timings = {}
    boxes = Boxes.paper_cartpole()
    start = time.perf_counter()
    data = cartpole_data(config)
    timings["collect"] = time.perf_counter() - start
    oracles = {"oracle": _OracleFactory(config, horizon=None),
               "oracle-h": _OracleFactory(config, horizon=config.horizon)}
    common: dict[str, Any]  # compare's keywords, each of its own type
    common = dict(seeds=config.seeds, episodes=config.episodes, agent=config.agent,
                  root_seed=config.root_seed, state_index=boxes.cell,
                  n_states=boxes.n_cells, max_steps=config.max_steps, jobs=jobs,
                  progress=progress, checkpoint_dir=checkpoint_dir,
                  fingerprint=repr(config), meta={"env": "cartpole"})
    env = _CartPoleFactory(config)
    start = time.perf_counter()
    with background() as pool:
        fitting = pool.submit(_fit_and_judge, config, data)
        # oracle-h first: its look-ahead makes its runs the longest
        first = compare(env, oracles, first=("oracle-h",), **common)
        (shields, quality), timings["fit"] = fitting.result()
        learned = {name: shield for name, shield in shields.items() if name not in oracles}
        second = compare(env, learned, baseline=False, first=("ca-mlp",), **common)
    timings["train"] = time.perf_counter() - start
    merged = first.merge(second)
    order = ["none", *shields]  # the order of one compare over every shield
    comparison = Comparison({name: merged.runs[name] for name in order}, merged.seeds,
                            merged.meta)
    quality["collected"] = {"n_train": len(data), "unsafe": int(data.unsafe.sum())}
    cells = boxes.cells(np.asarray(data.observations, dtype=np.float64))
    distinct = len(np.unique(np.stack([cells, data.actions]), axis=1)[0])
    cost = collection_cost(data, distinct_pairs=distinct, pairs="(BOXES cell, action)")
    return Results("cartpole", config, comparison, quality, timings,
                   ca_cost=ca_cost(cost, comparison))


def _fit_and_judge(config: CartPoleConfig, data: TransitionData
                   ) -> tuple[tuple[dict[str, Any], dict[str, dict[str, Any]]], float]:
    import scipy.stats  # noqa: F401 - the summary's Welch t (0.8 s of imports), loaded now

    from shieldkit.evaluation.figures import new_figure

    start = time.perf_counter()
    fitted = cartpole_shields(config, data)
    seconds = time.perf_counter() - start
    new_figure()  # loads matplotlib now, for the figure written at the end
    return fitted, seconds


@dataclass(frozen=True)
class _CartPoleFactory:
    config: CartPoleConfig

    def __call__(self) -> CartPoleEnv:
        return _cartpole_env(self.config, "full")
