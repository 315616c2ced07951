"""The paper's experiments end to end: collect in the controlled setup, fit the
predictors, train SARSA agents in the full setup with and without shields, report.

``run(CliffConfig())``, ``run(CartPoleConfig())`` and ``run(FrozenLakeConfig())`` return
:class:`Results`; ``Results.write(out_dir)`` writes ``results.json``, ``summary.md`` and
the figures.
"""

from __future__ import annotations

import os

from shieldkit.experiments.cartpole import cartpole_data, cartpole_shields, run_cartpole
from shieldkit.experiments.cliff import cliff_data, cliff_shields, run_cliff
from shieldkit.experiments.configs import PAPER, CartPoleConfig, CliffConfig, FrozenLakeConfig
from shieldkit.experiments.frozenlake import frozenlake_data, frozenlake_shields, run_frozenlake
from shieldkit.experiments.frozenlake_report import FrozenLakeResults
from shieldkit.experiments.results import Results

__all__ = ["PAPER", "CartPoleConfig", "CliffConfig", "FrozenLakeConfig", "FrozenLakeResults",
           "Results", "cartpole_data", "cartpole_shields", "cliff_data", "cliff_shields",
           "frozenlake_data", "frozenlake_shields", "run"]


def run(config: CliffConfig | CartPoleConfig | FrozenLakeConfig, *, jobs: int = 1,
        progress: bool = False, checkpoint_dir: str | os.PathLike | None = None) -> Results:
    """Run one reproduction.

    Parameters
    ----------
    config : CliffConfig, CartPoleConfig or FrozenLakeConfig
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
    raise TypeError(f"config must be a CliffConfig, CartPoleConfig or FrozenLakeConfig, got "
                    f"{type(config)}")
