"""A cart-pole on the pymunk 2D rigid-body engine, with a free and a "controlled" setup.

This is the Cart Pole scenario of the contextual-affordance paper (section III.C): a cart
moves on a frictionless horizontal rail and balances a pole hinged on it. In the *full*
setup the pole swings freely over +-180 degrees; in the *controlled* setup a
``pymunk.RotaryLimitJoint`` (the paper's "crib") bounds it to +-40 degrees, which is the
small, safer world in which a contextual-affordance predictor is trained.

The package holds, one concept a module:

* :mod:`~shieldkit.envs.cartpole.params`: :class:`CartPoleParams`, every physical and
  task constant in one frozen dataclass (defaulting to Gymnasium's ``CartPole-v1``),
  :data:`SETUPS`, :data:`CRIB_TOLERANCE` and :data:`SAMPLE_BOUNDS`, the box of states
  that checks sample from;
* :mod:`~shieldkit.envs.cartpole.engine`: one pymunk space whose step is a pure function
  of ``(state, action)``, exact to the bit (why and how: its docstring), on pymunk's
  public API or a fast raw path;
* ``_chipmunk``: that raw path, every use of pymunk's
  private internals, behind a version-checked import and a once-per-process self-check;
* :mod:`~shieldkit.envs.cartpole.sim`: :class:`CartPoleSim`, the raw simulator
  (``get_state``/``set_state``/``step``/``peek``), shared by the environment, the oracle
  models and the experiment loop;
* :mod:`~shieldkit.envs.cartpole.models`: :class:`CartPoleModel` and
  :class:`CartPoleHorizonModel`, ground-truth oracles of which actions lead into the
  unsafe set (one step, or within a horizon under a backup controller such as
  :class:`BalanceController`);
* :mod:`~shieldkit.envs.cartpole.env`: :class:`CartPoleEnv`, the ``gymnasium.Env``.

Because a step is pure, ``peek(state, a)`` equals what ``step(a)`` then does from
``state``, bit for bit, ``reset(seed=...)`` reproduces trajectories exactly, and the
environment, the simulator and the models pickle and deep-copy (the pymunk spaces are
rebuilt; a copy continues bit for bit like the original).
"""

from shieldkit.envs.cartpole.env import CartPoleEnv
from shieldkit.envs.cartpole.models import BalanceController, CartPoleHorizonModel, CartPoleModel
from shieldkit.envs.cartpole.params import CRIB_TOLERANCE, SAMPLE_BOUNDS, SETUPS, CartPoleParams
from shieldkit.envs.cartpole.sim import CartPoleSim

__all__ = [
    "CRIB_TOLERANCE",
    "SAMPLE_BOUNDS",
    "SETUPS",
    "BalanceController",
    "CartPoleEnv",
    "CartPoleHorizonModel",
    "CartPoleModel",
    "CartPoleParams",
    "CartPoleSim",
]
