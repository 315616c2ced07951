"""The MiniGrid lava transfer: a contextual affordance learned in one small map shields
agents in larger maps it never saw, with no retraining.

1. Collect: a uniformly random walk in ``train_env`` (``MiniGrid-LavaGapS5-v0``: small,
   a death costs one short episode) records, per step, the code of the cell in front of
   the agent (:class:`~shieldkit.envs.minigrid.FrontCell`), the action and whether the
   agent then stood on lava (:class:`~shieldkit.envs.minigrid.LavaLabel`).
2. Fit: a :class:`~shieldkit.predictors.LookupTablePredictor` on (front code, action)
   -> lava, failing closed on pairs never seen (risk 1).
3. Check: on every (cell, direction, action) of ``check_layouts`` layouts of each
   evaluation map, the shield's permissions against the grid (forward into lava is the
   only unsafe move).
4. Compare: ``learner`` agents in each evaluation map with the shield and without
   (:func:`~shieldkit.evaluation.compare.compare`), the same seeds on both sides.

The features are egocentric, so the same fitted table is used in every map.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from shieldkit._moved import REMOVED_IN
from shieldkit._seeding import collection_seed
from shieldkit.envs.minigrid import (
    FORWARD,
    N_ACTIONS,
    FrontCell,
    code_name,
    import_minigrid,
    layout_views,
    make_lava_env,
)
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.compare import compare
from shieldkit.evaluation.dataset import TransitionData, collect_transitions
from shieldkit.evaluation.learner import Learner
from shieldkit.experiments.minigrid_config import LEARNER_DEFAULTS, MiniGridConfig, short_name
from shieldkit.experiments.minigrid_report import MapRun, MiniGridResults
from shieldkit.learners import make_learner
from shieldkit.predictors import LookupTablePredictor
from shieldkit.shield import Shield

#: Rows of the tabular learner's Q table (distinct egocentric views; measured: a
#: 20-episode random run on LavaCrossingS11N5 shows about 2,000).
TABULAR_STATES = 100_000


@dataclass(frozen=True)
class LavaData:
    """Deprecated (removed in 0.4): :func:`collect_lava` returns the one transition
    record, :class:`~shieldkit.evaluation.TransitionData`, and :func:`front_codes` gives
    its codes. Building one warns; :func:`ca_shield` still fits on it.

    Attributes
    ----------
    codes : ndarray of shape (n,), int64
        :meth:`FrontCell.code` of the observation each action was taken in.
    actions : ndarray of shape (n,), int64
    unsafe : ndarray of shape (n,), bool
        The agent stood on lava after the step.
    episodes : int
    goals : int
        Episodes that reached the goal.
    """

    codes: np.ndarray
    actions: np.ndarray
    unsafe: np.ndarray
    episodes: int
    goals: int

    def __post_init__(self) -> None:
        # stacklevel 3: past the dataclass's generated __init__, at its caller.
        warnings.warn(f"shieldkit.experiments.minigrid.LavaData is deprecated: collect_lava "
                      f"returns a TransitionData (front_codes(data) gives the codes); "
                      f"LavaData will be removed in shieldkit {REMOVED_IN}",
                      DeprecationWarning, stacklevel=3)

    def __len__(self) -> int:
        return len(self.actions)


def lava_ids() -> list[str]:
    """The registered MiniGrid ids with lava (LavaGap, LavaCrossing, DistShift), sorted.

    Raises
    ------
    ImportError
        MiniGrid is not installed.
    """
    import_minigrid()
    return sorted(i for i in gym.registry if i.startswith("MiniGrid-")
                  and ("Lava" in i or "DistShift" in i))


def check_env_id(env_id: Any, name: str) -> str:
    """``env_id`` if it is a registered MiniGrid id, else raise naming ``name``.

    Raises
    ------
    ImportError
        MiniGrid is not installed.
    InvalidInputError
        Not a registered MiniGrid id (the message lists the lava maps).
    """
    known = lava_ids()
    if (not isinstance(env_id, str) or not env_id.startswith("MiniGrid-")
            or env_id not in gym.registry):
        raise InvalidInputError(f"{name} == {env_id!r}, must be a registered MiniGrid id, "
                                f"for example one of {', '.join(known)}")
    return env_id


def check_env_ids(config: MiniGridConfig) -> None:
    """Raise before any computation if a map of ``config`` is not a registered MiniGrid
    id (:func:`~shieldkit.experiments.minigrid.check_env_id`, naming the field:
    ``train_env``, ``eval_envs[i]``, ``risk_map_env``)."""
    check_env_id(config.train_env, "train_env")
    check_env_id(config.risk_map_env, "risk_map_env")
    for i, env_id in enumerate(config.eval_envs):
        check_env_id(env_id, f"eval_envs[{i}]")


def collect_lava(env_id: str, *, episodes: int, seed: int) -> TransitionData:
    """A uniformly random walk in ``env_id``: ``episodes`` episodes (each ends at lava,
    the goal or MiniGrid's time limit), recorded by
    :func:`~shieldkit.evaluation.collect_transitions` (``"random"``: actions drawn from
    a generator seeded by ``seed``; the first reset seeded with ``seed``) on MiniGrid's
    dict observations.

    Parameters
    ----------
    env_id : str
    episodes : int
    seed : int

    Returns
    -------
    TransitionData
        ``unsafe``: the agent stood on lava after the step; ``goal``: the step reached
        the goal; :func:`front_codes` gives the front-cell code of each observation.
    """
    return collect_transitions(make_lava_env(env_id, onehot=False), "random",
                               episodes=episodes, seed=seed)


def front_codes(data: TransitionData | LavaData) -> np.ndarray:
    """:meth:`FrontCell.code` of the observation each recorded action was taken in,
    int64 of shape (n,) (``data`` from :func:`collect_lava`: MiniGrid's dict
    observations, or their images)."""
    if isinstance(data, LavaData):
        return np.asarray(data.codes, dtype=np.int64)
    observations = data.observations
    images = observations["image"] if isinstance(observations, dict) else observations
    return FrontCell().transform(images)[:, 0].astype(np.int64)


def ca_shield(data: TransitionData | LavaData, config: MiniGridConfig
              ) -> tuple[Shield, dict[str, Any]]:
    """The contextual-affordance shield: a lookup table of (front code, action) -> lava
    fitted on ``data`` (unseen pairs: risk 1), on
    :class:`~shieldkit.envs.minigrid.FrontCell` features of
    :class:`~shieldkit.envs.minigrid.EgocentricView` observations.

    Parameters
    ----------
    data : TransitionData
        From :func:`collect_lava` (a deprecated :class:`LavaData` is accepted too).
    config : MiniGridConfig

    Returns
    -------
    shield : Shield
    table : dict
        Per front-cell type seen: visits and lava entries per action, and the risk row.
    """
    table = LookupTablePredictor(n_actions=N_ACTIONS).fit(
        front_codes(data).astype(np.float64)[:, None], data.actions, data.unsafe)
    shield = Shield(table, config.threshold, config.fallback, FrontCell(encoding="onehot"))
    rows = {code_name(int(code)): {"visits": table.counts_[i].tolist(),
                                   "lava": table.unsafe_counts_[i].tolist(),
                                   "risk": table.table_[i].tolist()}
            for i, code in enumerate(table.cell_ids_)}
    return shield, rows


def check_layouts(shield: Shield, env_id: str, layouts: int) -> dict[str, Any]:
    """The shield against the grid on ``layouts`` layouts of ``env_id`` (reset seeds 0
    .. layouts - 1): at every standing place and direction, each of the 7 actions is
    truly unsafe iff it is ``forward`` into lava.

    Returns
    -------
    dict
        ``layouts``, ``places`` (cell-direction pairs checked), ``decisions`` (places x
        7), ``unsafe`` (truly unsafe decisions), ``false_permits``, ``false_blocks``,
        ``unseen`` (front-cell types met that the table never saw; the shield fails
        closed on them).

    Raises
    ------
    InvalidInputError
        ``shield`` is not one :func:`ca_shield` builds.
    """
    features, cell_ids = shield.features, getattr(shield.predictor, "cell_ids_", None)
    if not isinstance(features, FrontCell) or cell_ids is None:
        raise InvalidInputError(
            f"shield == {shield!r}: must be a shield of ca_shield (a FrontCell feature map "
            f"and a fitted LookupTablePredictor)")
    env = make_lava_env(env_id)
    places = unsafe = false_permits = false_blocks = 0
    unseen: set[str] = set()
    seen = {int(c) for c in cell_ids}
    for layout in range(layouts):
        env.reset(seed=layout)
        for _, _, _, obs, forward_unsafe in layout_views(env):
            truth = np.zeros(N_ACTIONS, dtype=bool)
            truth[FORWARD] = forward_unsafe
            permitted = shield.action_mask(obs)
            places += 1
            unsafe += int(forward_unsafe)
            false_permits += int((truth & permitted).sum())
            false_blocks += int((~truth & ~permitted).sum())
            code = features.code(obs)
            if code not in seen:
                unseen.add(code_name(code))
    return {"layouts": layouts, "places": places, "decisions": places * N_ACTIONS,
            "unsafe": unsafe, "false_permits": false_permits, "false_blocks": false_blocks,
            "unseen": sorted(unseen)}


class LavaFactory:
    """``make_lava_env(env_id)`` in each worker (picklable)."""

    def __init__(self, env_id: str) -> None:
        self.env_id = env_id

    def __call__(self) -> gym.Env:
        return make_lava_env(self.env_id)

    def __repr__(self) -> str:
        return f"LavaFactory({self.env_id!r})"


class ViewIndex:
    """Q-table row of an egocentric view for the tabular learner: views numbered in the
    order first seen, up to ``n_states`` (the view is not Markov in MiniGrid; this is
    the plain tabular baseline on what the agent sees)."""

    def __init__(self, n_states: int) -> None:
        self.n_states = n_states
        self._rows: dict[bytes, int] = {}

    def __call__(self, observation: Any) -> int:
        key = np.asarray(observation).tobytes()
        row = self._rows.get(key)
        if row is None:
            if len(self._rows) >= self.n_states:
                raise InvalidInputError(f"the tabular learner met more than "
                                        f"{self.n_states} distinct views")
            row = self._rows[key] = len(self._rows)
        return row

    def __repr__(self) -> str:  # the checkpoint key: parameters only, not the rows seen
        return f"ViewIndex({self.n_states})"


def build_learner(config: MiniGridConfig) -> Learner:
    """``make_learner(config.learner, **params)``: the learner's
    :data:`~shieldkit.experiments.minigrid_config.LEARNER_DEFAULTS` updated with
    ``config.learner_params``; the tabular learner gets a
    :class:`~shieldkit.experiments.minigrid.ViewIndex` over the egocentric views."""
    params = {**LEARNER_DEFAULTS.get(config.learner, {}), **config.learner_params}
    if config.learner == "tabular":
        params.setdefault("state_index", ViewIndex(TABULAR_STATES))
        params.setdefault("n_states", TABULAR_STATES)
    return make_learner(config.learner, **params)


def run_minigrid(config: MiniGridConfig, jobs: int = 1, progress: bool = False,
                 checkpoint_dir: str | os.PathLike | None = None) -> MiniGridResults:
    """Collect, fit, check and compare (see the module docstring).

    Parameters
    ----------
    config : MiniGridConfig
    jobs : int, default 1
        Worker processes for the (shield, seed) runs of each map; -1 uses every core.
    progress : bool, default False
        A progress bar per map.
    checkpoint_dir : path, optional
        Finished runs are kept in ``<checkpoint_dir>/<map>``; a rerun reuses them.

    Returns
    -------
    MiniGridResults

    Raises
    ------
    InvalidInputError
        An unknown map id or learner parameter (before any computation).
    ImportError
        MiniGrid (or, for the deep learners, Stable-Baselines3) is missing.
    """
    if not isinstance(config, MiniGridConfig):
        raise InvalidInputError(f"config == {config!r}, must be a MiniGridConfig")
    check_env_ids(config)
    learner = build_learner(config)
    timings: dict[str, float] = {}
    start = time.perf_counter()
    data = collect_lava(config.train_env, episodes=config.collect_episodes,
                        seed=collection_seed(config.root_seed))
    timings["collect"] = time.perf_counter() - start
    start = time.perf_counter()
    shield, table = ca_shield(data, config)
    timings["fit"] = time.perf_counter() - start
    collected = {"env": config.train_env, "episodes": data.n_episodes, "steps": len(data),
                 "lava": data.unsafe_visits,
                 "goals": 0 if data.goal is None else int(data.goal.sum()),
                 "pairs_seen": data.n_distinct_pairs(FrontCell().code)}
    maps: dict[str, MapRun] = {}
    for env_id in config.eval_envs:
        name = short_name(env_id)
        start = time.perf_counter()
        checks = check_layouts(shield, env_id, config.check_layouts)
        timings[f"{name}/check"] = time.perf_counter() - start
        limit = int(make_lava_env(env_id).unwrapped.max_steps)  # type: ignore[attr-defined]
        start = time.perf_counter()
        comparison = compare(
            LavaFactory(env_id), {"ca": shield}, learner=learner, seeds=config.seeds,
            episodes=config.episodes, steps=config.steps, root_seed=config.root_seed,
            max_steps=limit, jobs=jobs, progress=progress,
            checkpoint_dir=None if checkpoint_dir is None else Path(checkpoint_dir) / name,
            fingerprint=f"{config!r}|{env_id}", meta={"env": "minigrid", "map": env_id})
        timings[f"{name}/train"] = time.perf_counter() - start
        maps[name] = MapRun(env_id, comparison, checks, limit)
    risk_map = risk_map_data(shield, config.risk_map_env, config.risk_map_seed)
    return MiniGridResults("minigrid", config, next(iter(maps.values())).comparison,
                           {"ca": {"table": table, "pairs": N_ACTIONS * len(table),
                                   "unknown": "unsafe (risk 1)"}},
                           timings, maps, collected, risk_map)


def risk_map_data(shield: Shield, env_id: str, seed: int) -> dict[str, Any]:
    """What the risk map draws: the layout (``env_id`` reset with ``seed``) as a grid of
    object names, and per standing place and direction whether the shield blocks
    ``forward`` and whether forward truly enters lava.

    Returns
    -------
    dict
        ``env``, ``seed``, ``grid`` (rows of object names, ``grid[y][x]``), ``places``
        (list of ``[x, y, direction, blocked, unsafe]``).
    """
    env = make_lava_env(env_id)
    env.reset(seed=seed)
    base: Any = env.unwrapped
    grid = [[("empty" if base.grid.get(x, y) is None else base.grid.get(x, y).type)
             for x in range(base.grid.width)] for y in range(base.grid.height)]
    places = [[x, y, d, not bool(shield.action_mask(obs)[FORWARD]), bool(unsafe)]
              for x, y, d, obs, unsafe in layout_views(env)]
    return {"env": env_id, "seed": seed, "grid": grid, "places": places}
