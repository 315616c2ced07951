"""The paper's experiments end to end: collect in the controlled setup, fit the
predictors, train SARSA agents in the full setup with and without shields, report.

``run(CliffConfig())``, ``run(CartPoleConfig())`` and ``run(FrozenLakeConfig())`` return
:class:`Results`; ``Results.write(out_dir)`` writes ``results.json``, ``summary.md`` and
the figures. ``run(MiniGridConfig())`` (the MiniGrid lava transfer,
:mod:`shieldkit.experiments.minigrid`) returns a
:class:`~shieldkit.experiments.minigrid_report.MiniGridResults` with the same interface,
and ``run(SpecsConfig())`` (temporal specifications and shields on the product,
:mod:`shieldkit.experiments.specs`) a
:class:`~shieldkit.experiments.specs_report.SpecsResults`.
:func:`planned_runs` counts the (map, shield, seed) runs of a configuration, and
:class:`RunFolder` keeps one configuration per output folder (``shieldkit reproduce``
uses both).
"""

from __future__ import annotations

import os

from shieldkit.experiments.cartpole import (
    cartpole_data,
    cartpole_shield_names,
    cartpole_shields,
    run_cartpole,
)
from shieldkit.experiments.cliff import cliff_data, cliff_shield_names, cliff_shields, run_cliff
from shieldkit.experiments.configs import (
    PAPER,
    CartPoleConfig,
    CliffConfig,
    FrozenLakeConfig,
    SpecsConfig,
)
from shieldkit.experiments.frozenlake import frozenlake_data, frozenlake_shields, run_frozenlake
from shieldkit.experiments.frozenlake_report import FrozenLakeResults
from shieldkit.experiments.minigrid_config import MiniGridConfig
from shieldkit.experiments.minigrid_report import MiniGridResults
from shieldkit.experiments.results import Results, RunFolder
from shieldkit.experiments.specs import run_specs, shield_names
from shieldkit.experiments.specs_report import SpecsResults

__all__ = ["PAPER", "CartPoleConfig", "CliffConfig", "FrozenLakeConfig", "FrozenLakeResults",
           "MiniGridConfig", "MiniGridResults", "Results", "RunFolder", "SpecsConfig",
           "SpecsResults", "cartpole_data", "cartpole_shields", "cliff_data",
           "cliff_shields", "frozenlake_data", "frozenlake_shields", "planned_runs", "run"]

Config = CliffConfig | CartPoleConfig | FrozenLakeConfig | MiniGridConfig | SpecsConfig
#: The configurations :func:`run` takes, for its errors.
_CONFIGS = "a CliffConfig, CartPoleConfig, FrozenLakeConfig, MiniGridConfig or SpecsConfig"


def _frozenlake_shield_names(config: FrozenLakeConfig) -> list[str]:
    """The shields of one map, as :func:`frozenlake_shields` names them, ``"none"``
    first."""
    names = ["none", "oracle", "winning-region",
             *(f"delta-{d:g}" for d in config.deltas),
             *(f"budget-{b:g}" for b in config.budgets),
             *(f"learned-delta-{d:g}" for d in config.learned_deltas),
             *(f"learned-budget-{b:g}" for b in config.learned_budgets), "ca-mlp"]
    return list(dict.fromkeys(names))


def planned_runs(config: Config) -> int:
    """How many (map, shield, seed) runs :func:`run` trains for ``config``, the
    unshielded ones included: each is one checkpoint file.

    Parameters
    ----------
    config : CliffConfig, CartPoleConfig, FrozenLakeConfig, MiniGridConfig or SpecsConfig

    Returns
    -------
    int
    """
    if isinstance(config, CliffConfig):
        return len(cliff_shield_names(config)) * config.seeds
    if isinstance(config, CartPoleConfig):
        return len(cartpole_shield_names(config)) * config.seeds
    if isinstance(config, FrozenLakeConfig):
        maps = len(dict.fromkeys(name for name, _ in config.maps))
        return len(_frozenlake_shield_names(config)) * config.seeds * maps
    if isinstance(config, MiniGridConfig):
        return 2 * config.seeds * len(dict.fromkeys(config.eval_envs))  # none and ca
    if isinstance(config, SpecsConfig):
        return len(shield_names(config)) * config.seeds * len(config.cases)
    raise TypeError(f"config must be {_CONFIGS}, got {type(config)}")


def run(config: Config, *, jobs: int = 1, progress: bool = False,
        checkpoint_dir: str | os.PathLike | None = None
        ) -> Results | MiniGridResults | SpecsResults:
    """Run one reproduction.

    Parameters
    ----------
    config : CliffConfig, CartPoleConfig, FrozenLakeConfig, MiniGridConfig or SpecsConfig
    jobs : int, default 1
        Worker processes for the (shield, seed) runs; -1 uses every core.
    progress : bool, default False
        Show a progress bar.
    checkpoint_dir : path, optional
        Keep each finished run there; an interrupted run resumes from them.
    """
    if isinstance(config, CliffConfig):
        return run_cliff(config, jobs, progress, checkpoint_dir)
    if isinstance(config, CartPoleConfig):
        return run_cartpole(config, jobs, progress, checkpoint_dir)
    if isinstance(config, FrozenLakeConfig):
        return run_frozenlake(config, jobs, progress, checkpoint_dir)
    if isinstance(config, MiniGridConfig):
        # Imported here: the MiniGrid pipeline loads the learners (and their SB3 adapter).
        from shieldkit.experiments.minigrid import run_minigrid

        return run_minigrid(config, jobs, progress, checkpoint_dir)
    if isinstance(config, SpecsConfig):
        return run_specs(config, jobs, progress, checkpoint_dir)
    raise TypeError(f"config must be {_CONFIGS}, got {type(config)}")
