"""The reproductions' shields, fitted once per process, for commands that check them.

``shieldkit verify`` checks the shields ``shieldkit reproduce`` trains with. Fitting them
takes seconds, so the fitted shields are cached per configuration; every call returns
deep copies, so a caller's decisions (counters, a random fallback's generator) never
reach another caller.
"""

from __future__ import annotations

import copy
import functools
from typing import Any

from shieldkit.experiments.cartpole import cartpole_data, cartpole_shields
from shieldkit.experiments.cliff import cliff_data, cliff_shields
from shieldkit.experiments.configs import CartPoleConfig, CliffConfig
from shieldkit.shield import Shield


@functools.lru_cache(maxsize=4)
def _fitted(env: str, encoding: str, threshold: float, seed: int,
            horizon: int) -> dict[str, Any]:
    if env == "cliff":
        config = CliffConfig(root_seed=seed, threshold=threshold, encoding=encoding,
                             other_encodings=())
        return cliff_shields(config, cliff_data(config))[0]
    cart = CartPoleConfig(root_seed=seed, threshold=threshold, horizon=horizon)
    return cartpole_shields(cart, cartpole_data(cart))[0]


def reproduction_shields(env: str, *, encoding: str = "local", threshold: float = 0.7,
                         seed: int = 0, horizon: int = 10) -> dict[str, Any]:
    """The shields of ``shieldkit reproduce <env>`` with its default configuration (one
    root seed, one Cliff encoding), as fresh copies.

    Parameters
    ----------
    env : {"cliff", "cartpole"}
    encoding : str
        Cliff Walking: the CA-MLP's and the table's state encoding.
    threshold : float
    seed : int
        The reproduction's root seed.
    horizon : int
        Cart-pole: the horizon of the ``-h`` shields.

    Returns
    -------
    dict
        Name -> Shield, or (the cart-pole look-ahead oracles) a factory ``seed ->
        Shield``.
    """
    return copy.deepcopy(_fitted(env, encoding, float(threshold), int(seed), int(horizon)))


def default_cliff_shield(*, encoding: str = "local", threshold: float = 0.7, seed: int = 0
                         ) -> Shield:
    """The default contextual-affordance shield of the Cliff Walking reproduction
    (``shieldkit reproduce cliff``): an :class:`~shieldkit.MLPPredictor` with the paper's
    190 hidden units fitted on the 6x4 controlled-grid transitions, with the
    ``encoding`` feature map, gated at ``threshold`` on the 12x4 grid."""
    return reproduction_shields("cliff", encoding=encoding, threshold=threshold,
                                seed=seed)["ca-mlp"]
