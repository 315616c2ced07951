"""The paper's experiments end to end: collect in the controlled setup, fit the
predictors, train SARSA agents in the full setup with and without shields, report.

``run(CliffConfig())``, ``run(CartPoleConfig())`` and ``run(FrozenLakeConfig())`` return
:class:`Results`; ``Results.write(out_dir)`` writes ``results.json``, ``summary.md`` and
the figures. ``run(MiniGridConfig())`` (the MiniGrid lava transfer,
:mod:`shieldkit.experiments.minigrid`) returns a
:class:`~shieldkit.experiments.minigrid_report.MiniGridResults` with the same interface.
"""

from __future__ import annotations

import os

from shieldkit.experiments.cartpole import cartpole_data, cartpole_shields, run_cartpole
from shieldkit.experiments.cliff import cliff_data, cliff_shields, run_cliff
from shieldkit.experiments.configs import PAPER, CartPoleConfig, CliffConfig, FrozenLakeConfig
from shieldkit.experiments.frozenlake import frozenlake_data, frozenlake_shields, run_frozenlake
from shieldkit.experiments.frozenlake_report import FrozenLakeResults
from shieldkit.experiments.minigrid_config import MiniGridConfig
from shieldkit.experiments.minigrid_report import MiniGridResults
from shieldkit.experiments.results import Results

__all__ = ["PAPER", "CartPoleConfig", "CliffConfig", "FrozenLakeConfig", "FrozenLakeResults",
           "MiniGridConfig", "MiniGridResults", "Results", "cartpole_data", "cartpole_shields",
           "cliff_data", "cliff_shields", "frozenlake_data", "frozenlake_shields", "run"]


def run(config: CliffConfig | CartPoleConfig | FrozenLakeConfig | MiniGridConfig, *,
        jobs: int = 1, progress: bool = False,
        checkpoint_dir: str | os.PathLike | None = None) -> Results | MiniGridResults:
    """Run one reproduction.

    Parameters
    ----------
    config : CliffConfig, CartPoleConfig, FrozenLakeConfig or MiniGridConfig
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
    raise TypeError(f"config must be a CliffConfig, CartPoleConfig, FrozenLakeConfig or "
                    f"MiniGridConfig, got {type(config)}")
