"""Compare shields on an environment: same seeds, same agents, with and without a shield.

``compare`` trains one tabular agent per (shield, seed) and returns a :class:`Comparison`
holding every per-episode metric, a summary against the unshielded agents (mean, spread,
relative change, Welch's t), and exports (markdown, CSV, JSON, figures).
"""

from __future__ import annotations

import contextlib
import copy
import csv
import hashlib
import io
import json
import math
import numbers
import os
import tempfile
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from scipy import stats as scipy_stats

from shieldkit._validation import check_int
from shieldkit.agents.tabular import AgentConfig
from shieldkit.errors import InvalidInputError
from shieldkit.experiments.training import METRICS, train_agent
from shieldkit.fallback import RandomPermitted
from shieldkit.shield import Shield

BASELINE = "none"
#: Episode windows of the summary: name -> slice of episodes.
WINDOWS = {"first10": slice(0, 10), "last10": slice(-10, None), "all": slice(None)}

ShieldSpec = Shield | Callable[[int], Shield] | None


def derive_seeds(root_seed: int, n: int) -> list[int]:
    """``n`` independent 32-bit seeds from one root seed (numpy ``SeedSequence.spawn``)."""
    children = np.random.SeedSequence(root_seed).spawn(n)
    return [int(child.generate_state(1)[0]) for child in children]


def collection_seed(root_seed: int) -> int:
    """The seed of data collection: a child of ``root_seed`` distinct from every agent's
    (agents get the children 0, 1, ... of :func:`derive_seeds`)."""
    child = np.random.SeedSequence(root_seed, spawn_key=(2**32 - 1,))
    return int(child.generate_state(1)[0])


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


@dataclass
class Comparison:
    """Per-episode metrics of every (shield, seed) run, and what follows from them.

    Attributes
    ----------
    runs : dict
        ``runs[shield][metric]`` is an array of shape (n_seeds, n_episodes).
    seeds : list of int
        The seed of each row (the same for every shield).
    meta : dict
        Free-form description (environment, configuration).
    """

    runs: dict[str, dict[str, np.ndarray]]
    seeds: list[int]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def shields(self) -> list[str]:
        return list(self.runs)

    def metric(self, shield: str, metric: str) -> np.ndarray:
        """Array (n_seeds, n_episodes) of one metric of one shield."""
        return self.runs[shield][metric]

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
        """``summary[shield][metric][window]`` -> mean, min, max (over seeds of the
        per-seed mean over the window's episodes), and, against the unshielded agents,
        ``change`` (relative change of the mean) and ``welch_t`` (Welch's t statistic of
        the per-seed means; NaN when both groups have zero variance)."""
        out: dict[str, Any] = {}
        base = self.runs.get(BASELINE)
        for name, metrics in self.runs.items():
            out[name] = {}
            for metric, values in metrics.items():
                out[name][metric] = {}
                for window, sl in WINDOWS.items():
                    per_seed = values[:, sl].mean(axis=1)
                    row = {"mean": float(per_seed.mean()), "min": float(per_seed.min()),
                           "max": float(per_seed.max()), "std": float(per_seed.std(ddof=1))
                           if len(per_seed) > 1 else 0.0}
                    if base is not None and name != BASELINE and metric in base:
                        base_seed = base[metric][:, sl].mean(axis=1)
                        row["change"] = _relative_change(per_seed.mean(), base_seed.mean())
                        row["welch_t"] = _welch_t(per_seed, base_seed)
                    out[name][metric][window] = row
        return out

    def to_markdown(self, metrics: tuple[str, ...] = ("reward", "unsafe", "overrides",
                                                      "no_safe_action", "goal"),
                    window: str = "all", paper: Mapping[str, Mapping[str, float]] | None = None
                    ) -> str:
        """A markdown table: one row per shield and metric over ``window`` episodes, with
        mean [min, max] over seeds, the change against no shield and Welch's t.
        ``paper`` adds a column of published figures: ``{shield: {metric: value}}``."""
        summary = self.summary()
        header = "| shield | metric | first 10 | last 10 | all | change (all) | Welch t |"
        sep = "|---|---|---|---|---|---|---|"
        if paper:
            header += " paper |"
            sep += "---|"
        lines = [header, sep]
        for name in self.runs:
            for metric in metrics:
                if metric not in summary[name]:
                    continue
                cells = summary[name][metric]
                row = [name, metric] + [_fmt_range(cells[w]) for w in ("first10", "last10", "all")]
                row.append(_fmt_pct(cells[window].get("change")))
                row.append(_fmt_num(cells[window].get("welch_t")))
                if paper:
                    value = paper.get(name, {}).get(metric)
                    row.append("" if value is None else f"{value:g}")
                lines.append("| " + " | ".join(row) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self, path: str | os.PathLike | None = None) -> str:
        """Long format: shield, seed, episode, then one column per metric. Writes ``path``
        atomically when given; returns the CSV text."""
        buffer = io.StringIO()
        writer = csv.writer(buffer)
        metrics = list(next(iter(self.runs.values())))
        writer.writerow(["shield", "seed", "episode", *metrics])
        for name, values in self.runs.items():
            n_seeds, n_episodes = values[metrics[0]].shape
            for s in range(n_seeds):
                for e in range(n_episodes):
                    writer.writerow([name, self.seeds[s], e,
                                     *(_num(values[m][s, e]) for m in metrics)])
        text = buffer.getvalue()
        if path is not None:
            write_text_atomic(path, text)
        return text

    def to_dict(self) -> dict[str, Any]:
        return {"meta": self.meta, "seeds": self.seeds,
                "shields": {name: {m: v.tolist() for m, v in metrics.items()}
                            for name, metrics in self.runs.items()},
                "summary": self.summary()}

    def to_json(self, path: str | os.PathLike | None = None) -> str:
        """JSON of :meth:`to_dict`; written atomically to ``path`` when given."""
        text = json.dumps(_jsonable(self.to_dict()), indent=1, sort_keys=True)
        if path is not None:
            write_text_atomic(path, text)
        return text

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Comparison:
        runs = {name: {m: np.asarray(v, dtype=np.float64) for m, v in metrics.items()}
                for name, metrics in data["shields"].items()}
        return cls(runs, list(data["seeds"]), dict(data.get("meta", {})))

    def merge(self, other: Comparison) -> Comparison:
        """Combine two comparisons: new shields are added, and the same shield run on
        other seeds gets those seeds appended (seed lists must then agree)."""
        runs = {name: dict(metrics) for name, metrics in self.runs.items()}
        seeds = list(self.seeds)
        if other.seeds != self.seeds:
            if set(other.runs) != set(self.runs):
                raise InvalidInputError("merging comparisons over different seeds needs the "
                                        "same shields on both sides")
            seeds = self.seeds + other.seeds
            runs = {name: {m: np.concatenate([v, other.runs[name][m]])
                           for m, v in metrics.items()} for name, metrics in self.runs.items()}
        else:
            runs.update(other.runs)
        return Comparison(runs, seeds, {**self.meta, **other.meta})

    def plot(self, path: str | os.PathLike | None = None, *, window: int = 10,
             metrics: tuple[str, ...] = ("reward", "unsafe"), title: str | None = None):
        """Learning curves like the paper's Fig. 5 and 6: mean over seeds with a min-max
        band, each smoothed by a moving average of ``window`` episodes. Returns the
        matplotlib figure; saves a PNG to ``path`` when given."""
        from shieldkit.experiments.figures import plot_curves

        return plot_curves(self, path, window=window, metrics=metrics, title=title)


def _relative_change(value: float, base: float) -> float:
    if base == 0:
        return 0.0 if value == 0 else math.copysign(math.inf, value)
    return float((value - base) / abs(base))


def _welch_t(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) < 2 or len(b) < 2 or (a.var() == 0 and b.var() == 0):
        return float("nan")
    with warnings.catch_warnings():
        # scipy warns about precision when the groups are nearly identical; the statistic
        # is still the right one to report there (large or undefined).
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(scipy_stats.ttest_ind(a, b, equal_var=False).statistic)


def _num(value: float) -> float | int:
    return int(value) if float(value).is_integer() else float(value)


def _fmt_num(value: float | None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:+.2f}"


def _fmt_pct(value: float | None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if math.isinf(value):
        return "n/a (none: 0)"
    return f"{100 * value:+.2f}%"


def _fmt_range(cell: Mapping[str, float]) -> str:
    return f"{cell['mean']:.4g} [{cell['min']:.4g}, {cell['max']:.4g}]"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    return obj


# ---------------------------------------------------------------------- running
def _make_env(env: Any) -> gym.Env:
    if isinstance(env, str):
        return gym.make(env)
    if isinstance(env, gym.Env):
        return copy.deepcopy(env)
    if callable(env):
        return env()
    raise InvalidInputError(f"env == {env!r}, must be a Gymnasium id, a gymnasium.Env or a "
                            f"callable returning one")


def _run_one(env: Any, name: str, spec: ShieldSpec, seed: int, episodes: int,
             agent: AgentConfig, state_index: Any, n_states: int | None,
             max_steps: int | None) -> tuple[str, int, dict[str, list]]:
    if isinstance(spec, Shield):
        # Every run gets its own copy, in one process or many, so that a shield with state
        # (a random fallback's generator, counters) gives the same runs for any `jobs`.
        shield = copy.deepcopy(spec)
        if isinstance(shield.fallback, RandomPermitted):
            shield.fallback.reseed(seed)
    else:
        shield = spec(seed) if spec is not None else None
    if shield is not None:
        shield.reset_stats()
    log = train_agent(_make_env(env), shield=shield, episodes=episodes, seed=seed,
                      agent_config=agent, state_index=state_index, n_states=n_states,
                      max_steps=max_steps)
    return name, seed, log.as_dict()


def compare(env: Any, shields: Mapping[str, ShieldSpec], *, seeds: int | list[int] = 10,
            episodes: int = 250, agent: AgentConfig | None = None, root_seed: int = 0,
            state_index: Any = None, n_states: int | None = None,
            max_steps: int | None = None, jobs: int = 1, progress: bool = True,
            checkpoint_dir: str | os.PathLike | None = None, fingerprint: str = "",
            backend: str | None = None, meta: Mapping[str, Any] | None = None) -> Comparison:
    """Train and evaluate each shield, and no shield, on the same seeds.

    Parameters
    ----------
    env : str, gymnasium.Env or callable
        A registered id, an environment (deep-copied per run) or a factory.
    shields : mapping of name to Shield, factory ``seed -> Shield``, or None
        ``"none"`` (no shield) is added when absent.
    seeds : int or list of int, default 10
        Number of seeds (derived from ``root_seed``) or the seeds themselves.
    episodes : int, default 250
    agent : AgentConfig, optional
        SARSA with the paper's parameters by default.
    state_index : callable observation -> int, optional
        Q-table row of an observation (for example ``Boxes(...).cell``).
    n_states : int, optional
        Q-table rows (default from the observation space or the discretiser).
    max_steps : int, optional
        Truncate episodes after this many steps.
    jobs : int, default 1
        Parallel worker processes (joblib); ``-1`` uses every core.
    progress : bool, default True
        Show a progress bar (tqdm) on a terminal.
    checkpoint_dir : path, optional
        Each finished run is written there at once (atomically) and reused by a later
        call with the same ``fingerprint``: an interrupted comparison keeps what finished.
    fingerprint : str
        Identifies the configuration for the checkpoints (required with
        ``checkpoint_dir``; ``shieldkit reproduce`` uses ``repr(config)``). Change it
        whenever the shields or the environment change: runs are reused by fingerprint,
        shield name, seed, episodes, agent and ``max_steps``.
    backend : str, optional
        A joblib backend name (for example ``"ray"`` or ``"dask"`` once registered by
        that engine) to run on a cluster; default: local processes.
    meta : mapping, optional
        Stored in ``Comparison.meta``.

    Returns
    -------
    Comparison
    """
    from joblib import Parallel, delayed, parallel_backend
    from tqdm.auto import tqdm

    episodes = check_int(episodes, "episodes", min_value=1)
    if isinstance(jobs, bool) or not isinstance(jobs, numbers.Integral) or jobs == 0 or jobs < -1:
        raise InvalidInputError(f"jobs == {jobs!r}, must be an int >= 1, or -1 for every core")
    if isinstance(seeds, numbers.Integral):
        seed_list = derive_seeds(root_seed, check_int(seeds, "seeds", min_value=1))
    else:
        seed_list = [check_int(s, "seeds[i]") for s in seeds]
        if not seed_list or len(set(seed_list)) != len(seed_list):
            raise InvalidInputError(f"seeds == {seeds!r}, must be distinct and not empty "
                                    f"(a repeated seed would count one run twice)")
    if checkpoint_dir is not None and not fingerprint:
        raise InvalidInputError("checkpoint_dir needs a fingerprint (a string that changes "
                                "whenever the shields or the environment change), so that "
                                "old runs are never reused for a new configuration")
    agent = agent or AgentConfig()
    specs: dict[str, ShieldSpec] = {BASELINE: None}
    specs.update(shields)
    done: dict[tuple[str, int], dict[str, list]] = {}
    ckpt = Path(checkpoint_dir) if checkpoint_dir is not None else None
    key = hashlib.sha256(f"{fingerprint}|{sorted(specs)}|{episodes}|{agent}|{max_steps}"
                         .encode()).hexdigest()[:16]
    if ckpt is not None:
        for name in specs:
            for seed in seed_list:
                path = ckpt / f"{_safe(name)}__{seed}__{key}.json"
                if path.is_file():
                    try:
                        done[(name, seed)] = json.loads(path.read_text())
                    except json.JSONDecodeError:
                        path.unlink()  # a torn file from a killed run: redo that run
    tasks = [(name, seed) for name in specs for seed in seed_list if (name, seed) not in done]
    bar = tqdm(total=len(specs) * len(seed_list), initial=len(done), disable=not progress,
               desc="runs", unit="run", leave=False)
    calls = (delayed(_run_one)(env, name, specs[name], seed, episodes, agent, state_index,
                               n_states, max_steps) for name, seed in tasks)
    try:
        if jobs == 1 and backend is None:
            results = (_run_one(env, name, specs[name], seed, episodes, agent, state_index,
                                n_states, max_steps) for name, seed in tasks)
            _collect(results, done, ckpt, key, bar)
        else:
            with parallel_backend(backend) if backend else contextlib.nullcontext():
                parallel = Parallel(n_jobs=jobs, return_as="generator_unordered")
                _collect(parallel(calls), done, ckpt, key, bar)
    finally:
        bar.close()
    runs = {name: {metric: np.asarray([done[(name, seed)][metric] for seed in seed_list],
                                      dtype=np.float64) for metric in METRICS}
            for name in specs}
    return Comparison(runs, seed_list, dict(meta or {}))


def _collect(results, done, ckpt, key, bar) -> None:
    for name, seed, log in results:
        done[(name, seed)] = log
        if ckpt is not None:
            write_text_atomic(ckpt / f"{_safe(name)}__{seed}__{key}.json", json.dumps(log))
        bar.update(1)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
