"""The paper's experiments end to end: collect in the controlled setup, fit the
predictors, train SARSA agents in the full setup with and without shields, report.

``run(CliffConfig())`` and ``run(CartPoleConfig())`` return :class:`Results`;
``Results.write(out_dir)`` writes ``results.json``, ``summary.md`` and the figures.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.metrics import precision_score, recall_score

from shieldkit.agents.tabular import AgentConfig
from shieldkit.compare import (
    Comparison,
    _jsonable,
    collection_seed,
    compare,
    write_text_atomic,
)
from shieldkit.discretize import Boxes
from shieldkit.envs.cartpole import (
    CartPoleEnv,
    CartPoleHorizonModel,
    CartPoleModel,
    CartPoleParams,
)
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.experiments.collect import Transitions, collect
from shieldkit.features import Columns, Identity
from shieldkit.predictors import (
    EffectPredictor,
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
)
from shieldkit.shield import Shield

#: The paper's published figures (section IV), for the table beside ours.
PAPER = {
    "cliff": {"reward_none_start": -1432.0, "reward_ca_start": -422.0,
              "reward_change_start": 0.7053, "reward_change_end": 0.3708,
              "unsafe_none": 13.9, "unsafe_change": -0.7697},
    "cartpole": {"reward_none": 19.2, "reward_ca": 26.0, "reward_change": 0.3541,
                 "unsafe_none": 9.1, "unsafe_ca": 5.1, "unsafe_change": -0.4395},
}


@dataclass(frozen=True)
class CliffConfig:
    """The Cliff Walking reproduction (paper section III.B, Tables II and III)."""

    #: Agents (seeds) per shield.
    seeds: int = 10
    #: Training episodes per agent.
    episodes: int = 250
    #: Steps after which an episode is truncated.
    max_steps: int = 100
    #: Root seed; every other seed is derived from it.
    root_seed: int = 0
    #: Off-grid moves: "blocked" (unavailable; matches the paper's -1432 start) or "stay".
    walls: str = "blocked"
    #: Full and controlled grid sizes (width, height).
    full: tuple[int, int] = (12, 4)
    controlled: tuple[int, int] = (6, 4)
    #: Episodes recorded in the controlled grid with epsilon = collect_epsilon.
    collect_episodes: int = 100
    collect_epsilon: float = 0.9
    #: State encoding of the default CA-MLP and the lookup table (see GridFeatures).
    encoding: str = "local"
    #: Further CA-MLP encodings trained and compared (named ca-mlp-<encoding>).
    other_encodings: tuple[str, ...] = ("absolute", "normalised")
    #: MLP hidden units (paper: 190), epochs of full-batch Adam at learning rate 0.01
    #: (500 already separate the controlled data exactly; measured: same recall and
    #: precision on the full grid at 300, 500 and 1000).
    hidden: int = 190
    epochs: int = 500
    #: Shield threshold (paper: 70 %) and fallback (paper: best-valued permitted action).
    threshold: float = 0.7
    fallback: str = "best"
    #: Tabular agent (paper Table II).
    agent: AgentConfig = field(default_factory=AgentConfig)
    #: Smoothing window of the figures (paper: 10 for Cliff Walking).
    smoothing: int = 10


@dataclass(frozen=True)
class CartPoleConfig:
    """The Cart Pole reproduction, plus horizon shields that make the shield matter."""

    seeds: int = 10
    episodes: int = 500
    max_steps: int = 100
    root_seed: int = 0
    #: Episodes recorded in the controlled setup (pole within +-40 degrees).
    collect_episodes: int = 100
    collect_epsilon: float = 0.9
    #: Horizon H of the horizon labels and of the look-ahead oracle.
    horizon: int = 10
    #: Gain of the look-ahead oracle's backup controller (push right iff
    #: theta + gain * theta_dot > 0).
    backup_gain: float = 0.5
    #: Reward: "survival" (+1 per safe step, 0 when unsafe), "constant" (+1) or "penalty".
    reward: str = "survival"
    #: End the episode on entering the unsafe set (default: no, count every unsafe step).
    terminate_when_unsafe: bool = False
    #: MLP hidden units (paper: 890); inputs are theta and theta_dot (paper). Adam at
    #: lr 0.01 on minibatches: measured on ~9,600 transitions, 20 epochs of 512 fit in
    #: 0.9 s with the loss and accuracy of 300 full-batch epochs (33 s).
    hidden: int = 890
    epochs: int = 20
    batch_size: int = 512
    threshold: float = 0.7
    fallback: str = "best"
    agent: AgentConfig = field(default_factory=AgentConfig)
    #: Smoothing window of the figures (paper: 30 for Cart Pole).
    smoothing: int = 30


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
    """

    env: str
    config: CliffConfig | CartPoleConfig
    comparison: Comparison
    predictors: dict[str, dict[str, Any]]
    timings: dict[str, float]

    def to_dict(self) -> dict[str, Any]:
        comparison = self.comparison.to_dict()
        return {"env": self.env, "config": dataclasses.asdict(self.config),
                "seeds": comparison["seeds"], "shields": comparison["shields"],
                "summary": comparison["summary"], "predictors": self.predictors,
                "paper": PAPER[self.env], "paper_comparison": self.paper_comparison(),
                "timings": self.timings}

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
        paths = {"results": write_text_atomic(out / "results.json", json.dumps(
            _jsonable(self.to_dict()), indent=1, sort_keys=True))}
        paths["summary"] = write_text_atomic(out / "summary.md", self.to_markdown())
        window = self.config.smoothing
        figure = out / f"{self.env}_reward_unsafe.png"
        self.comparison.plot(figure, window=window, title=_title(self))
        paths["figure"] = figure
        return paths


def _fmt(value: Any) -> str:
    return "" if value is None else f"{value:.3g}" if isinstance(value, float) else str(value)


def _title(results: Results) -> str:
    name = "Cliff Walking" if results.env == "cliff" else "Cart Pole"
    return (f"{name}: {len(results.comparison.seeds)} agents per shield, mean and min-max "
            f"(window {results.config.smoothing})")


# ---------------------------------------------------------------------- Cliff Walking
def _fit_timed(predictor: EffectPredictor, states, actions, unsafe) -> tuple[EffectPredictor,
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
    cells = [c for c in range(grid.n_cells) if not grid.is_cliff(c) and c != grid.goal]
    rows = [(c, a) for c in cells for a in range(4) if grid.available[c, a]]
    cell_arr = np.array([c for c, _ in rows])
    act_arr = np.array([a for _, a in rows])
    truth = grid.unsafe[cell_arr, act_arr]
    blocked = predictor.predict_proba(features.transform(cell_arr), act_arr) > threshold
    return {"recall": float(recall_score(truth, blocked, zero_division=0)),
            "precision": float(precision_score(truth, blocked, zero_division=0)),
            "false_permits": int((truth & ~blocked).sum()),
            "false_blocks": int((~truth & blocked).sum()), "pairs": len(rows)}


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
        mlp, seconds = _fit_timed(MLPPredictor(hidden=config.hidden, epochs=config.epochs,
                                               seed=config.root_seed, n_actions=4),
                                  train_features.transform(cells), actions, unsafe)
        full_features = GridFeatures(fw, fh, encoding)
        shields[name] = Shield(mlp, config.threshold, config.fallback, full_features)
        quality[name] = {"encoding": encoding, "n_train": len(cells), "fit_seconds": seconds,
                         **_cliff_quality(mlp, full_features, grid, config.threshold)}
    local = GridFeatures(cw, ch, "local")
    table, seconds = _fit_timed(LookupTablePredictor(_local_cells(local.clip), n_actions=4),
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


def _run_cliff(config: CliffConfig, jobs: int, progress: bool,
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


# ---------------------------------------------------------------------- Cart Pole
def _cartpole_env(config: CartPoleConfig, setup: str) -> CartPoleEnv:
    return CartPoleEnv(setup=setup, reward=config.reward,
                       terminate_when_unsafe=config.terminate_when_unsafe)


def cartpole_shields(config: CartPoleConfig, data: Transitions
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
        mlp, seconds = _fit_timed(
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
        table, seconds = _fit_timed(LookupTablePredictor(boxes, n_actions=2), states,
                                    data.actions, unsafe)
        shields[f"table{suffix}"] = Shield(table, config.threshold, config.fallback,
                                           Identity(4))
        quality[f"table{suffix}"] = {**quality[f"ca-mlp{suffix}"], "fit_seconds": seconds}
    shields["oracle"] = _OracleFactory(config, horizon=None)
    shields["oracle-h"] = _OracleFactory(config, horizon=config.horizon)
    _cartpole_quality(config, shields, quality)
    return shields, quality


def _cartpole_quality(config: CartPoleConfig, shields: dict[str, Any],
                      quality: dict[str, dict[str, Any]], samples_per_cell: int = 2) -> None:
    """Recall and precision of "blocked" against the matching oracle (one-step or
    horizon) on uniform samples of every BOXES cell of the full setup (|x| <= 2.4,
    |x_dot| <= 3)."""
    from shieldkit.verify import sample_boxes

    states, _ = sample_boxes(Boxes.paper_cartpole(), samples_per_cell, seed=config.root_seed,
                             bounds=([-2.4, -3.0, -np.pi, -4.0], [2.4, 3.0, np.pi, 4.0]))
    for suffix in ("", "-h"):
        oracle = shields[f"oracle{suffix}"](config.root_seed).predictor
        truth = np.array([oracle.risk_unchecked(s) for s in states]) > 0.5
        for kind in ("ca-mlp", "table"):
            shield = shields[f"{kind}{suffix}"]
            blocked = np.array([~shield.action_mask(s) for s in states])
            quality[f"{kind}{suffix}"].update({
                "recall": float(recall_score(truth.ravel(), blocked.ravel(), zero_division=0)),
                "precision": float(precision_score(truth.ravel(), blocked.ravel(),
                                                   zero_division=0)),
                "evaluated_on": f"{len(states)} states x 2 actions sampled in every BOXES "
                                f"cell, against oracle{suffix}"})


@dataclass(frozen=True)
class _OracleFactory:
    """Builds a cart-pole oracle shield in the worker that runs it (picklable)."""

    config: CartPoleConfig
    horizon: int | None

    def __call__(self, seed: int) -> Shield:
        from shieldkit.envs.cartpole import BalanceController

        params = CartPoleParams()
        model = (CartPoleModel(params, "full") if self.horizon is None else
                 CartPoleHorizonModel(params, "full", self.horizon,
                                      BalanceController(self.config.backup_gain)))
        return Shield(OraclePredictor(model), self.config.threshold, self.config.fallback,
                      Identity(4))


def cartpole_data(config: CartPoleConfig) -> Transitions:
    """The controlled-setup transitions the cart-pole predictors learn from."""
    boxes = Boxes.paper_cartpole()
    return collect(_cartpole_env(config, "controlled"), episodes=config.collect_episodes,
                   epsilon=config.collect_epsilon, seed=collection_seed(config.root_seed),
                   state_index=boxes.cell, n_states=boxes.n_cells, max_steps=config.max_steps,
                   agent_config=config.agent)


def _run_cartpole(config: CartPoleConfig, jobs: int, progress: bool,
                  checkpoint_dir: str | os.PathLike | None) -> Results:
    timings = {}
    boxes = Boxes.paper_cartpole()
    start = time.perf_counter()
    data = cartpole_data(config)
    timings["collect"] = time.perf_counter() - start
    start = time.perf_counter()
    shields, quality = cartpole_shields(config, data)
    timings["fit"] = time.perf_counter() - start
    quality["collected"] = {"n_train": len(data), "unsafe": int(data.unsafe.sum())}
    start = time.perf_counter()
    comparison = compare(
        _CartPoleFactory(config), shields, seeds=config.seeds, episodes=config.episodes,
        agent=config.agent, root_seed=config.root_seed, state_index=boxes.cell,
        n_states=boxes.n_cells, max_steps=config.max_steps, jobs=jobs, progress=progress,
        checkpoint_dir=checkpoint_dir, fingerprint=repr(config), meta={"env": "cartpole"})
    timings["train"] = time.perf_counter() - start
    return Results("cartpole", config, comparison, quality, timings)


@dataclass(frozen=True)
class _CartPoleFactory:
    config: CartPoleConfig

    def __call__(self) -> CartPoleEnv:
        return _cartpole_env(self.config, "full")


def run(config: CliffConfig | CartPoleConfig, *, jobs: int = 1, progress: bool = False,
        checkpoint_dir: str | os.PathLike | None = None) -> Results:
    """Run one reproduction.

    Parameters
    ----------
    config : CliffConfig or CartPoleConfig
    jobs : int, default 1
        Worker processes for the (shield, seed) runs; -1 uses every core.
    progress : bool, default False
        Show a progress bar.
    checkpoint_dir : path, optional
        Keep each finished run there; an interrupted run resumes from them.
    """
    if isinstance(config, CliffConfig):
        return _run_cliff(config, jobs, progress, checkpoint_dir)
    if isinstance(config, CartPoleConfig):
        return _run_cartpole(config, jobs, progress, checkpoint_dir)
    raise TypeError(f"config must be a CliffConfig or CartPoleConfig, got {type(config)}")
