"""The Cliff Walking reproduction: collect in the 6x4 grid, fit, train on the 12x4 grid."""

from __future__ import annotations

import contextlib
import copy
import os
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from shieldkit._seeding import collection_seed
from shieldkit.discretize import Boxes
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.evaluation.ca_curve import CALearningCurve, ca_learning_curve
from shieldkit.evaluation.collect import collect
from shieldkit.evaluation.compare import compare
from shieldkit.evaluation.comparison import Comparison
from shieldkit.evaluation.dataset import TransitionData
from shieldkit.experiments.ca_cost import ca_cost, collection_cost
from shieldkit.experiments.configs import CliffConfig
from shieldkit.experiments.metrics import recall_precision
from shieldkit.experiments.results import Results
from shieldkit.predictors import (
    EffectPredictor,
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
)
from shieldkit.shield import Shield
from shieldkit.verification.verify import verify

#: Points of the CA's learning curve: collection episodes its data come from (those
#: below ``collect_episodes``, then ``collect_episodes`` itself).
CURVE_EPISODES = (1, 2, 5, 10, 20, 50)


def fit_timed(predictor: EffectPredictor, states: Any, actions: Any, unsafe: Any
              ) -> tuple[EffectPredictor, float]:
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
    recall, precision = recall_precision(truth, blocked)
    return {"recall": recall, "precision": precision,
            "false_permits": int((truth & ~blocked).sum()),
            "false_blocks": int((~truth & blocked).sum()), "pairs": len(cell_arr)}


def _training_pairs(data: TransitionData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # The grid is deterministic: one row per distinct (cell, action) carries the label.
    pairs = np.unique(np.stack([data.observations, data.actions, data.unsafe]), axis=1)
    return pairs[0], pairs[1], pairs[2].astype(bool)


def _exact_shields(config: CliffConfig, data: TransitionData
                   ) -> tuple[dict[str, Shield], dict[str, float]]:
    """The lookup table (fitted in microseconds) and the oracle; the table's fit time."""
    (fw, fh), (cw, ch) = config.full, config.controlled
    cells, actions, unsafe = _training_pairs(data)
    local = GridFeatures(cw, ch, "local")
    table, seconds = fit_timed(LookupTablePredictor(_local_cells(local.clip), n_actions=4),
                               local.transform(cells), actions, unsafe)
    oracle = OraclePredictor(CliffWalkingModel(fw, fh, config.walls))
    shields = {"table": Shield(table, config.threshold, config.fallback,
                               GridFeatures(fw, fh, "local")),
               "oracle": Shield(oracle, config.threshold, config.fallback,
                                GridFeatures(fw, fh, "index"))}
    return shields, {"table": seconds}


def _fit_mlp_shield(config: CliffConfig, data: TransitionData, encoding: str
                    ) -> tuple[Shield, float]:
    """A CA-MLP with ``encoding`` fitted on the controlled grid, gating the full grid."""
    (fw, fh), (cw, ch) = config.full, config.controlled
    cells, actions, unsafe = _training_pairs(data)
    mlp, seconds = fit_timed(MLPPredictor(hidden=config.hidden, epochs=config.epochs,
                                          seed=config.root_seed, n_actions=4),
                             GridFeatures(cw, ch, encoding).transform(cells), actions, unsafe)
    return Shield(mlp, config.threshold, config.fallback, GridFeatures(fw, fh, encoding)), seconds


def _mlp_name(config: CliffConfig, encoding: str) -> str:
    return "ca-mlp" if encoding == config.encoding else f"ca-mlp-{encoding}"


def _learned_shields(config: CliffConfig, data: TransitionData
                     ) -> tuple[dict[str, Shield], dict[str, float]]:
    """The CA-MLPs (one per encoding) and their fit times."""
    shields: dict[str, Shield] = {}
    seconds: dict[str, float] = {}
    for encoding in (config.encoding, *config.other_encodings):
        name = _mlp_name(config, encoding)
        shields[name], seconds[name] = _fit_mlp_shield(config, data, encoding)
    return shields, seconds


def cliff_shield_names(config: CliffConfig) -> list[str]:
    """The shields :func:`run_cliff` compares, ``"none"`` first, in its order: each
    runs ``config.seeds`` agents."""
    learned = [_mlp_name(config, e) for e in (config.encoding, *config.other_encodings)]
    return list(dict.fromkeys(["none", *learned, "table", "oracle"]))


def _quality(config: CliffConfig, data: TransitionData, shields: dict[str, Shield],
             seconds: dict[str, float]) -> dict[str, dict[str, Any]]:
    """Every learned predictor's recall and precision on the full grid, in the order of
    the shields (the CA-MLPs, then the table)."""
    (fw, fh), _ = config.full, config.controlled
    grid = CliffGrid(fw, fh, config.walls)
    n_train = len(_training_pairs(data)[0])
    quality: dict[str, dict[str, Any]] = {}
    for name, shield in shields.items():
        if name == "oracle":
            continue
        features = shield.features
        assert isinstance(features, GridFeatures)  # every learned cliff shield encodes cells
        quality[name] = {"encoding": features.encoding, "n_train": n_train,
                         "fit_seconds": seconds[name],
                         **_cliff_quality(shield.predictor, features, grid,
                                          config.threshold)}
    return quality


def cliff_shields(config: CliffConfig, data: TransitionData
                  ) -> tuple[dict[str, Shield], dict[str, dict[str, Any]]]:
    """Fit the Cliff Walking predictors on controlled-setup data; build the full-grid
    shields. Returns (shields, predictor quality)."""
    exact, seconds = _exact_shields(config, data)
    learned, learned_seconds = _learned_shields(config, data)
    shields = {**learned, **exact}
    return shields, _quality(config, data, shields, {**learned_seconds, **seconds})


def curve_points(collect_episodes: int) -> list[int]:
    """:data:`CURVE_EPISODES` below ``collect_episodes``, then ``collect_episodes``."""
    return [k for k in CURVE_EPISODES if k < collect_episodes] + [collect_episodes]


def cliff_ca_curve(config: CliffConfig, data: TransitionData, shield: Shield | None = None,
                   episodes: list[int] | None = None) -> CALearningCurve:
    """The default CA-MLP's learning curve: fitted on the first ``k`` collection episodes
    (``config.encoding``, the reproduction's MLP), verified against the oracle on every
    available (cell, action) of the full grid's decision cells.

    Parameters
    ----------
    config : CliffConfig
    data : TransitionData
        The reproduction's collection (:func:`cliff_data`).
    shield : Shield, optional
        The CA-MLP already fitted on all of ``data``: reused (a copy) for every ``k``
        whose distinct training pairs are those of all the data, where the fit would
        give the same network (fixed seed, the same sorted pairs).
    episodes : list of int, optional
        The points ``k``; default :func:`curve_points`.

    Returns
    -------
    CALearningCurve
    """
    fw, fh = config.full
    grid = CliffGrid(fw, fh, config.walls)
    cells = grid.decision_cells()
    model = CliffWalkingModel(fw, fh, config.walls)
    fitted: dict[bytes, Shield] = {}
    if shield is not None:
        fitted[_pairs_key(data)] = copy.deepcopy(shield)

    def fit(subset: TransitionData) -> Shield:
        key = _pairs_key(subset)
        if key not in fitted:  # subsets with the same pairs share one fit
            fitted[key] = _fit_mlp_shield(config, subset, config.encoding)[0]
        return fitted[key]

    return ca_learning_curve(
        data, fit, lambda s: verify(s, model, cells, actions=grid.available[cells]),
        episodes=episodes or curve_points(config.collect_episodes))


def _pairs_key(data: TransitionData) -> bytes:
    return np.stack([np.asarray(a, dtype=np.int64) for a in _training_pairs(data)]).tobytes()


def cliff_data(config: CliffConfig) -> TransitionData:
    """The controlled-grid transitions the Cliff Walking predictors learn from."""
    cw, ch = config.controlled
    return collect(CliffWalkingEnv(cw, ch, config.walls), episodes=config.collect_episodes,
                   epsilon=config.collect_epsilon, seed=collection_seed(config.root_seed),
                   max_steps=config.max_steps, agent_config=config.agent)


def run_cliff(config: CliffConfig, jobs: int, progress: bool,
              checkpoint_dir: str | os.PathLike | None) -> Results:
    """Collect, fit and compare. The CA-MLPs are fitted in a thread while the workers
    already train the agents that need no fitting (none, table, oracle): importing torch
    and fitting take about as long as those runs. Results do not depend on this overlap."""
    timings = {}
    start = time.perf_counter()
    fw, fh = config.full
    data = cliff_data(config)
    timings["collect"] = time.perf_counter() - start
    exact, seconds = _exact_shields(config, data)
    common: dict[str, Any]  # compare's keywords, each of its own type
    common = dict(seeds=config.seeds, episodes=config.episodes, agent=config.agent,
                  root_seed=config.root_seed, max_steps=config.max_steps, jobs=jobs,
                  progress=progress, checkpoint_dir=checkpoint_dir,
                  fingerprint=repr(config), meta={"env": "cliff"})
    env = _CliffFactory(fw, fh, config.walls)
    start = time.perf_counter()
    with background() as pool:
        fitting = pool.submit(_timed, _learned_shields, config, data)
        first = compare(env, exact, **common)
        (learned, learned_seconds), timings["fit"] = fitting.result()
        # The predictors' quality, and the imports the report needs (scipy.stats for
        # Welch's t, matplotlib for the figure: ~1.2 s), in the thread while the workers
        # train.
        shields = {**learned, **exact}
        judging = pool.submit(_quality_and_figures, config, data, shields,
                              {**learned_seconds, **seconds})
        second = compare(env, learned, baseline=False, **common)
        quality, curve = judging.result()
    timings["train"] = time.perf_counter() - start
    merged = first.merge(second)
    order = ["none", *learned, *exact]  # the order of one compare over every shield
    comparison = Comparison({name: merged.runs[name] for name in order}, merged.seeds,
                            merged.meta)
    quality["collected"] = {"n_train": len(data), "unsafe": int(data.unsafe.sum())}
    cost = collection_cost(data, distinct_pairs=len(_training_pairs(data)[0]),
                           pairs="(cell, action)")
    return Results("cliff", config, comparison, quality, timings,
                   ca_cost=ca_cost(cost, comparison), ca_curve=curve)


def _quality_and_figures(config: CliffConfig, data: TransitionData, shields: dict[str, Shield],
                         seconds: dict[str, float]
                         ) -> tuple[dict[str, dict[str, Any]], CALearningCurve]:
    import scipy.stats  # noqa: F401 - the summary's Welch t (0.8 s of imports), loaded now

    from shieldkit.evaluation.figures import new_figure

    quality = _quality(config, data, shields, seconds)
    # The learning curve: 3 more fits of 0.1-0.25 s (the pairs of 10 or more episodes
    # are all 62 of the full data, whose fit is reused), while the workers train.
    curve = cliff_ca_curve(config, data, shields.get("ca-mlp"))
    new_figure()  # loads matplotlib now, for the figure written at the end
    return quality, curve


@contextlib.contextmanager
def background() -> Iterator[ThreadPoolExecutor]:
    """A one-thread pool for the work that overlaps training (fits, imports). On an
    exception (Ctrl-C) it cancels what is queued and does not wait for the running task,
    so the error reaches the caller at once; the interpreter finishes that task before
    it exits."""
    pool = ThreadPoolExecutor(max_workers=1)
    try:
        yield pool
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _timed(function: Any, *args: Any) -> tuple[Any, float]:
    start = time.perf_counter()
    result = function(*args)
    return result, time.perf_counter() - start


class _CliffFactory:
    """The full grid, built in each worker (picklable)."""

    def __init__(self, width: int, height: int, walls: str) -> None:
        self.args = (width, height, walls)

    def __call__(self) -> CliffWalkingEnv:
        return CliffWalkingEnv(*self.args)
