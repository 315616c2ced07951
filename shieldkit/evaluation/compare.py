"""Compare shields on an environment: same seeds, same agents, with and without a shield.

:func:`compare` trains one agent per (shield, seed) (tabular SARSA by default, or any
:class:`~shieldkit.evaluation.learner.Learner`), in parallel through joblib
(local processes, or a Dask or Ray cluster through their joblib backends), keeps every
finished run in a checkpoint folder, and returns a
:class:`~shieldkit.evaluation.comparison.Comparison`.
"""

from __future__ import annotations

import contextlib
import copy
import difflib
import hashlib
import json
import numbers
import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from shieldkit._io import atomic_write
from shieldkit._seeding import derive_seeds
from shieldkit._validation import check_int
from shieldkit.agents.tabular import AgentConfig
from shieldkit.envs import ENV_IDS  # importing it registers shieldkit's ids
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.comparison import BASELINE, Comparison
from shieldkit.evaluation.episodes import METRICS, train_agent
from shieldkit.evaluation.learner import Learner, TabularLearner, check_budget
from shieldkit.fallback import RandomPermitted
from shieldkit.shield import Shield

ShieldSpec = Shield | Callable[[int], Shield] | None


def check_env_id(env_id: str) -> str:
    """``env_id`` if Gymnasium has it registered, else raise
    :class:`~shieldkit.errors.InvalidInputError` naming it, with the registered ids that
    come closest and shieldkit's own (instead of Gymnasium's ``NameNotFound``,
    ``NamespaceNotFound``, ``VersionNotFound`` or ``DeprecatedEnv``, before any run)."""
    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        ids = sorted(gym.registry)
        close = difflib.get_close_matches(env_id, ids, n=3, cutoff=0.6)
        hint = (" (MiniGrid's ids are registered by importing minigrid: pip install "
                "'shieldkit[minigrid]')" if env_id.lower().startswith("minigrid") else "")
        raise InvalidInputError(
            f"env == {env_id!r} is not a registered Gymnasium id ({type(exc).__name__}: "
            f"{exc}){hint}; closest registered: {close or 'none'}; shieldkit registers "
            f"{list(ENV_IDS)}") from None
    return env_id


def _make_env(env: Any) -> gym.Env:
    if isinstance(env, str):
        return gym.make(check_env_id(env))
    if isinstance(env, gym.Env):
        return copy.deepcopy(env)
    if callable(env):
        return env()
    raise InvalidInputError(f"env == {env!r}, must be a Gymnasium id, a gymnasium.Env or a "
                            f"callable returning one")


def _shield_for(spec: ShieldSpec, seed: int) -> Shield | None:
    shield: Shield | None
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
    return shield


def _run_one(env: Any, name: str, spec: ShieldSpec, seed: int, episodes: int,
             agent: AgentConfig, state_index: Any, n_states: int | None,
             max_steps: int | None) -> tuple[str, int, dict[str, list]]:
    shield = _shield_for(spec, seed)
    log = train_agent(_make_env(env), shield=shield, episodes=episodes, seed=seed,
                      agent_config=agent, state_index=state_index, n_states=n_states,
                      max_steps=max_steps)
    return name, seed, log.as_dict()


def _run_learner(env: Any, name: str, spec: ShieldSpec, seed: int, learner: Learner,
                 episodes: int | None, steps: int | None, max_steps: int | None
                 ) -> tuple[str, int, dict[str, list]]:
    log = learner.run(_make_env(env), _shield_for(spec, seed), seed=seed, episodes=episodes,
                      steps=steps, max_steps=max_steps)
    missing = [m for m in METRICS if m not in log]
    if missing:
        raise InvalidInputError(f"{learner!r}.run returned no {missing}: a Learner returns "
                                f"one list per metric of METRICS {METRICS}")
    return name, seed, {m: list(log[m]) for m in METRICS}


def compare(env: Any, shields: Mapping[str, ShieldSpec], *, seeds: int | list[int] = 10,
            episodes: int | None = None, steps: int | None = None,
            learner: Learner | None = None, agent: AgentConfig | None = None,
            root_seed: int = 0,
            state_index: Any = None, n_states: int | None = None,
            max_steps: int | None = None, jobs: int = 1, progress: bool = True,
            checkpoint_dir: str | os.PathLike | None = None, fingerprint: str = "",
            backend: str | None = None, meta: Mapping[str, Any] | None = None,
            first: Sequence[str] = (), baseline: bool = True) -> Comparison:
    """Train and evaluate each shield, and no shield, on the same seeds.

    Parameters
    ----------
    env : str, gymnasium.Env or callable
        A registered id, an environment (deep-copied per run) or a factory.
    shields : mapping of name to Shield, factory ``seed -> Shield``, or None
        ``"none"`` (no shield) is added when absent.
    seeds : int or list of int, default 10
        Number of seeds (derived from ``root_seed``) or the seeds themselves.
    episodes : int, optional
        Episodes per run (default 250 when ``steps`` is not given either).
    steps : int, optional
        Instead of ``episodes``: environment steps per run (per seed, in total), for
        learners whose budget is counted in steps (Stable-Baselines3's). Episodes then
        differ in number between runs: the shorter runs' metric rows are padded with NaN
        (see :class:`~shieldkit.evaluation.comparison.Comparison`).
    learner : Learner, optional
        What is trained per (shield, seed), for example
        ``shieldkit.learners.make_learner("dqn")``; sent to the workers, so picklable.
        None: tabular SARSA (``agent``, ``state_index`` and ``n_states``), exactly as
        before learners existed.
    agent : AgentConfig, optional
        SARSA with the paper's parameters by default (with ``learner=None`` only).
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
        shield name, seed, episodes, agent, ``max_steps``, and the learner's ``repr``
        and ``steps``.
    backend : str, optional
        A joblib backend name (for example ``"ray"`` or ``"dask"`` once registered by
        that engine) to run on a cluster; default: local processes. A backend that
        cannot stream results (Ray's) returns, and checkpoints, the runs only when all
        have finished.
    meta : mapping, optional
        Stored in ``Comparison.meta``.
    first : sequence of str, optional
        Shields whose runs are dispatched first (the slowest ones, so that no worker is
        left idle at the end); the results and their order do not depend on it.
    baseline : bool, default True
        Add the unshielded runs (``"none"``); False for a second batch of shields whose
        comparison will be merged into one that has them (:meth:`Comparison.merge`).

    Returns
    -------
    Comparison

    Raises
    ------
    InvalidInputError
        An ``env`` id that Gymnasium does not know (with the closest registered ids),
        both ``episodes`` and ``steps``, a ``learner`` that is not a
        :class:`~shieldkit.evaluation.learner.Learner`, ``agent``/``state_index``/
        ``n_states`` with a ``learner``, or another invalid argument.
    """
    from joblib import Parallel, delayed, parallel_backend
    from tqdm.auto import tqdm

    if isinstance(env, str):
        check_env_id(env)  # before any run, in this process
    if learner is not None and not isinstance(learner, Learner):
        raise InvalidInputError(f"learner == {learner!r}, must be a shieldkit Learner (for "
                                f"example shieldkit.learners.make_learner('dqn')) or None")
    if learner is not None and (agent is not None or state_index is not None
                                or n_states is not None):
        raise InvalidInputError("agent, state_index and n_states configure the default "
                                "tabular learner; with learner=... pass them to it instead")
    if episodes is None and steps is None:
        episodes = 250
    episodes, steps = check_budget(episodes, steps)
    if learner is None and steps is not None:
        learner = TabularLearner(agent, state_index, n_states)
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
    specs: dict[str, ShieldSpec] = {BASELINE: None} if baseline else {}
    specs.update(shields)
    if not specs:
        raise InvalidInputError("shields is empty and baseline is False: nothing to run")
    done: dict[tuple[str, int], dict[str, list]] = {}
    ckpt = Path(checkpoint_dir) if checkpoint_dir is not None else None
    identity = f"{fingerprint}|{sorted(specs)}|{episodes}|{agent}|{max_steps}"
    if learner is not None:  # the tabular default keeps the key of its old checkpoints
        # without object addresses, which differ between processes and sessions
        identity += f"|{re.sub(r' at 0x[0-9a-fA-F]+', '', repr(learner))}|{steps}"
    key = hashlib.sha256(identity.encode()).hexdigest()[:16]
    if ckpt is not None:
        for name in specs:
            for seed in seed_list:
                path = ckpt / f"{_safe(name)}__{seed}__{key}.json"
                if path.is_file():
                    try:
                        done[(name, seed)] = json.loads(path.read_text())
                    except json.JSONDecodeError:
                        path.unlink()  # a torn file from a killed run: redo that run
    unknown = [name for name in first if name not in specs]
    if unknown:
        raise InvalidInputError(f"first == {list(first)!r} names {unknown}, which are not "
                                f"among the shields {list(specs)}")
    dispatch = [*dict.fromkeys(first), *(name for name in specs if name not in first)]
    tasks = [(name, seed) for name in dispatch for seed in seed_list
             if (name, seed) not in done]
    bar = tqdm(total=len(specs) * len(seed_list), initial=len(done), disable=not progress,
               desc="runs", unit="run", leave=False)
    run: Callable[..., tuple[str, int, dict[str, list]]]
    if learner is None:
        run, extra = _run_one, (episodes, agent, state_index, n_states, max_steps)
    else:
        run, extra = _run_learner, (learner, episodes, steps, max_steps)
    calls = (delayed(run)(env, name, specs[name], seed, *extra) for name, seed in tasks)
    try:
        if jobs == 1 and backend is None:
            results = (run(env, name, specs[name], seed, *extra) for name, seed in tasks)
            _collect(results, done, ckpt, key, bar)
        else:
            with parallel_backend(backend) if backend else contextlib.nullcontext():
                try:  # each run checkpointed as it finishes
                    parallel = Parallel(n_jobs=jobs, return_as="generator_unordered")
                except ValueError:
                    # Backends without generators (Ray's): the runs arrive, and are
                    # checkpointed, when the whole batch has finished.
                    parallel = Parallel(n_jobs=jobs, return_as="list")
                _collect(parallel(calls), done, ckpt, key, bar)
    finally:
        bar.close()
    runs = {name: {metric: _rows([done[(name, seed)][metric] for seed in seed_list])
                   for metric in METRICS} for name in specs}
    return Comparison(runs, seed_list, dict(meta or {}))


def _rows(lists: list[list]) -> np.ndarray:
    """Array (n_seeds, most episodes): runs with fewer episodes (a step budget) are padded
    with NaN at the end."""
    width = max(len(row) for row in lists)
    out = np.full((len(lists), width), np.nan)
    for i, row in enumerate(lists):
        out[i, :len(row)] = row
    return out


def _collect(results: Iterable[tuple[str, int, dict[str, list]]],
             done: dict[tuple[str, int], dict[str, list]], ckpt: Path | None, key: str,
             bar: Any) -> None:
    for name, seed, log in results:
        done[(name, seed)] = log
        if ckpt is not None:
            atomic_write(ckpt / f"{_safe(name)}__{seed}__{key}.json", json.dumps(log))
        bar.update(1)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
