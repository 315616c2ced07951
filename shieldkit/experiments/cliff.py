"""The Cliff Walking reproduction: collect in the 6x4 grid, fit, train on the 12x4 grid."""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
from sklearn.metrics import precision_score, recall_score

from shieldkit._seeding import collection_seed
from shieldkit.discretize import Boxes
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.evaluation.collect import Transitions, collect
from shieldkit.evaluation.compare import compare
from shieldkit.experiments.configs import CliffConfig
from shieldkit.experiments.results import Results
from shieldkit.predictors import (
    EffectPredictor,
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
)
from shieldkit.shield import Shield


def fit_timed(predictor: EffectPredictor, states, actions, unsafe) -> tuple[EffectPredictor,
                                                                                float]:
    start = time.perf_counter()
    predictor.fit(states, actions, unsafe)
    return predictor, time.perf_counter() - start


def _local_cells(clip: int) -> Boxes:
    """Boxes over the 4 local features (each 0..clip): one cell per combination."""
    return Boxes(low=[-0.5] * 4, high=[clip + 0.5] * 4, bins=[clip + 1] * 4)


def _cliff_quality(predictor: EffectPredictor, features: GridFeatures, grid: CliffGrid,
                   threshold: float) -> dict[str, float]:
    """Recall and precision of "blocked" against the oracle on every available
    (state, action) of the full grid's non-terminal, non-cliff cells."""
    cell_arr, act_arr = grid.decision_pairs()
    truth = grid.unsafe[cell_arr, act_arr]
    blocked = predictor.predict_proba(features.transform(cell_arr), act_arr) > threshold
    return {"recall": float(recall_score(truth, blocked, zero_division=0)),
            "precision": float(precision_score(truth, blocked, zero_division=0)),
            "false_permits": int((truth & ~blocked).sum()),
            "false_blocks": int((~truth & blocked).sum()), "pairs": len(cell_arr)}


def cliff_shields(config: CliffConfig, data: Transitions
                  ) -> tuple[dict[str, Shield], dict[str, dict[str, Any]]]:
    """Fit the Cliff Walking predictors on controlled-setup data; build the full-grid
    shields. Returns (shields, predictor quality)."""
    (fw, fh), (cw, ch) = config.full, config.controlled
    grid = CliffGrid(fw, fh, config.walls)
    # The grid is deterministic: one row per distinct (cell, action) carries the label.
    pairs = np.unique(np.stack([data.observations, data.actions, data.unsafe]), axis=1)
    cells, actions, unsafe = pairs[0], pairs[1], pairs[2].astype(bool)
    shields: dict[str, Shield] = {}
    quality: dict[str, dict[str, Any]] = {}
    for encoding in (config.encoding, *config.other_encodings):
        name = "ca-mlp" if encoding == config.encoding else f"ca-mlp-{encoding}"
        train_features = GridFeatures(cw, ch, encoding)
        mlp, seconds = fit_timed(MLPPredictor(hidden=config.hidden, epochs=config.epochs,
                                               seed=config.root_seed, n_actions=4),
                                  train_features.transform(cells), actions, unsafe)
        full_features = GridFeatures(fw, fh, encoding)
        shields[name] = Shield(mlp, config.threshold, config.fallback, full_features)
        quality[name] = {"encoding": encoding, "n_train": len(cells), "fit_seconds": seconds,
                         **_cliff_quality(mlp, full_features, grid, config.threshold)}
    local = GridFeatures(cw, ch, "local")
    table, seconds = fit_timed(LookupTablePredictor(_local_cells(local.clip), n_actions=4),
                                local.transform(cells), actions, unsafe)
    full_local = GridFeatures(fw, fh, "local")
    shields["table"] = Shield(table, config.threshold, config.fallback, full_local)
    quality["table"] = {"encoding": "local", "n_train": len(cells), "fit_seconds": seconds,
                        **_cliff_quality(table, full_local, grid, config.threshold)}
    oracle = OraclePredictor(CliffWalkingModel(fw, fh, config.walls))
    shields["oracle"] = Shield(oracle, config.threshold, config.fallback,
                               GridFeatures(fw, fh, "index"))
    return shields, quality


def cliff_data(config: CliffConfig) -> Transitions:
    """The controlled-grid transitions the Cliff Walking predictors learn from."""
    cw, ch = config.controlled
    return collect(CliffWalkingEnv(cw, ch, config.walls), episodes=config.collect_episodes,
                   epsilon=config.collect_epsilon, seed=collection_seed(config.root_seed),
                   max_steps=config.max_steps, agent_config=config.agent)


def run_cliff(config: CliffConfig, jobs: int, progress: bool,
               checkpoint_dir: str | os.PathLike | None) -> Results:
    timings = {}
    start = time.perf_counter()
    fw, fh = config.full
    data = cliff_data(config)
    timings["collect"] = time.perf_counter() - start
    start = time.perf_counter()
    shields, quality = cliff_shields(config, data)
    timings["fit"] = time.perf_counter() - start
    quality["collected"] = {"n_train": len(data), "unsafe": int(data.unsafe.sum())}
    start = time.perf_counter()
    comparison = compare(
        lambda: CliffWalkingEnv(fw, fh, config.walls), shields, seeds=config.seeds,
        episodes=config.episodes, agent=config.agent, root_seed=config.root_seed,
        max_steps=config.max_steps, jobs=jobs, progress=progress,
        checkpoint_dir=checkpoint_dir, fingerprint=repr(config), meta={"env": "cliff"})
    timings["train"] = time.perf_counter() - start
    return Results("cliff", config, comparison, quality, timings)
