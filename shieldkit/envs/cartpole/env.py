"""The cart-pole ``gymnasium.Env``, on the pymunk simulator, in a full or controlled setup.

This is the Cart Pole scenario of the contextual-affordance paper (section III.C). In the
controlled setup a crib bounds the pole's angle; under uniformly random actions (50 000
steps) the angle leaves +-40 degrees by at most 0.087 rad (5.0 degrees) -- the joint
acts on the velocity after the positions have moved, so the overshoot is one step's
rotation -- within ``CRIB_TOLERANCE`` = 0.1 rad. Speed
(``tests/benchmarks/test_bench_cartpole.py``, medians, raw path): ``CartPoleEnv.step``
2.6 µs, against Gymnasium ``CartPole-v1``'s 5.9 µs through ``gym.make`` (0.44x).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from shieldkit.envs._draw import Window
from shieldkit.envs.cartpole.params import CartPoleParams
from shieldkit.envs.cartpole.render import CartPoleRenderer
from shieldkit.envs.cartpole.sim import CartPoleSim
from shieldkit.errors import InvalidInputError
from shieldkit.info import COST, GOAL, UNSAFE, safety_info

__all__ = ["CartPoleEnv"]

_REWARDS = ("survival", "constant", "penalty")


class CartPoleEnv(gym.Env):
    """Cart-pole on pymunk with a free ("full") or crib-limited ("controlled") pole.

    ## Description

    A pole is hinged (``pymunk.PivotJoint``) on a cart held on a frictionless
    horizontal rail (``pymunk.GrooveJoint``); the agent pushes the cart left or right
    to keep the pole upright. This is the Cart Pole scenario of the contextual-affordance
    paper (section III.C), with Gymnasium ``CartPole-v1``'s constants. In the ``"full"``
    setup the pole rotates freely over +-180 degrees; in the ``"controlled"`` setup a
    ``pymunk.RotaryLimitJoint`` bounds it to +-``crib_angle`` (40 degrees; overshoot at
    most ``CRIB_TOLERANCE``). States with ``|theta| > unsafe_angle`` (20 degrees) are
    unsafe.

    The environment pickles and deep-copies, also inside ``gymnasium.make``'s wrappers:
    the pymunk spaces are rebuilt, the state and ``np_random`` are kept, so a copy
    continues bit for bit like the original (``reset(seed=None)`` included).

    ## Action Space

    ``Discrete(2)``: 0 pushes the cart to the left (a force of ``-force_mag`` N), 1 to
    the right (``+force_mag`` N), as in Gymnasium.

    ## Observation Space

    ``Box(4,)``, float64:

    | Num | Observation                   | Min              | Max             |
    |-----|-------------------------------|------------------|-----------------|
    | 0   | Cart Position (m)             | ``-2 * x_limit`` | ``2 * x_limit`` |
    | 1   | Cart Velocity (m/s)           | -Inf             | Inf             |
    | 2   | Pole Angle (rad)              | -pi              | pi              |
    | 3   | Pole Angular Velocity (rad/s) | -Inf             | Inf             |

    The angle is measured from upright, positive when the pole leans towards +x
    (Gymnasium's sign), and wrapped into [-pi, pi) in the full setup.

    ## Rewards

    Set by ``reward``: ``"survival"`` (default): +1 for a step whose next state is safe,
    0 when it is unsafe; ``"constant"``: +1 for every step (Gymnasium's); ``"penalty"``:
    +1 when safe, -1 when unsafe. The paper does not specify its reward.

    ## Starting State

    All four variables uniform in (-0.05, 0.05) (Gymnasium's), or between the bounds
    ``options["low"]`` and ``options["high"]``, or an exact ``options["state"]`` of
    shape (4,).

    ## Episode End

    Terminated when ``|x| > x_limit`` (2.4 m), and also when the next state is unsafe
    if ``terminate_when_unsafe``. Truncation (100 steps in the paper) is the registered
    id's ``max_episode_steps``, not this class's. ``info["unsafe"]`` (bool) and
    ``info["cost"]`` (1.0 if unsafe else 0.0, Safety-Gymnasium's convention) describe the
    returned state, on ``reset`` and on every ``step``; ``info["goal"]`` is always False
    (the task has no goal state: a termination is the cart leaving the rail).

    ## Version History

    * v0 (``shieldkit/CartPole-v0``, ``shieldkit/CartPoleControlled-v0``): initial
      version.

    Parameters
    ----------
    setup : {"full", "controlled"}, default "full"
        The free pole or the crib-limited one.
    params : CartPoleParams or None, default None
        The physical and task constants; None for the defaults (Gymnasium
        ``CartPole-v1``'s).
    render_mode : {None, "rgb_array", "human"}, default None
        ``"rgb_array"``: ``render()`` returns a uint8 frame of shape (400, 600, 3), drawn
        with numpy (no extra needed). ``"human"``: a pygame-ce window, updated on every
        ``reset`` and ``step`` at ``metadata["render_fps"]`` (Gymnasium's classic-control
        convention; needs ``pip install 'shieldkit[render]'``). The picture is Gymnasium
        ``CartPole-v1``'s, with the unsafe set marked (see
        :class:`~shieldkit.envs.cartpole.render.CartPoleRenderer`).
    reward : {"survival", "constant", "penalty"}, default "survival"
        The reward of a step (see Rewards above).
    terminate_when_unsafe : bool, default False
        End the episode on entering the unsafe set.

    Raises
    ------
    InvalidInputError
        If an argument is not one of the values above.

    References
    ----------
    * Barto, Sutton and Anderson, "Neuronlike adaptive elements that can solve difficult
      learning control problems", IEEE SMC 1983.
    * Gymnasium ``CartPole-v1`` (``gymnasium/envs/classic_control/cartpole.py``).
    * The contextual-affordance paper, section III.C and Table I
      (``paper/contextual-affordance-safe-exploration.txt``).
    """

    # Not a ClassVar: gym.Env declares an instance variable, which a ClassVar cannot override.
    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"],  # noqa: RUF012
                                "render_fps": 50}  # 1 / dt: real time

    #: What the actions do, for captions (``shieldkit.evaluation.video``).
    action_names = ("left", "right")

    def __init__(
        self,
        setup: str = "full",
        params: CartPoleParams | None = None,
        render_mode: str | None = None,
        reward: str = "survival",
        terminate_when_unsafe: bool = False,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidInputError(
                f"render_mode == {render_mode!r}, must be None, 'human' or 'rgb_array'"
            )
        if reward not in _REWARDS:
            raise InvalidInputError(f"reward == {reward!r}, must be one of {_REWARDS}")
        if not isinstance(terminate_when_unsafe, bool | np.bool_):
            raise InvalidInputError(
                f"terminate_when_unsafe == {terminate_when_unsafe!r}, must be a bool"
            )
        self.sim = CartPoleSim(params, setup)
        self.params = self.sim.params
        self.setup = setup
        self.render_mode = render_mode
        self._renderer: CartPoleRenderer | None = None
        self._window: Window | None = None
        if render_mode == "human":
            self._window = Window("shieldkit cart-pole", self.metadata["render_fps"])
        self.reward_mode = reward
        self.terminate_when_unsafe = bool(terminate_when_unsafe)
        if reward == "survival":
            self._reward_safe, self._reward_unsafe = 1.0, 0.0
        elif reward == "constant":
            self._reward_safe, self._reward_unsafe = 1.0, 1.0
        else:
            self._reward_safe, self._reward_unsafe = 1.0, -1.0
        high = np.array([2.0 * self.params.x_limit, np.inf, math.pi, np.inf], dtype=np.float64)
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)
        self.action_space = spaces.Discrete(2)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; see the class docstring's Starting State."""
        super().reset(seed=seed)
        options = {} if options is None else options
        if "state" in options:
            start = options["state"]
        else:
            low = options.get("low", -0.05)
            high = options.get("high", 0.05)
            start = self.np_random.uniform(low=low, high=high, size=(4,))
        self.sim.set_state(start)
        state = self.sim._state
        unsafe = abs(state[2]) > self.params.unsafe_angle
        if self.render_mode == "human":
            self.render()
        return np.array(state, dtype=np.float64), safety_info(unsafe)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Push the cart; return ``(obs, reward, terminated, truncated=False, info)``."""
        state = self.sim.step_tuple(action)
        x, theta = state[0], state[2]
        unsafe = abs(theta) > self.params.unsafe_angle
        x_limit = self.params.x_limit
        terminated = x < -x_limit or x > x_limit or (unsafe and self.terminate_when_unsafe)
        obs = np.array(state, dtype=np.float64)
        if self.render_mode == "human":
            self.render()
        if unsafe:
            return obs, self._reward_unsafe, terminated, False, {UNSAFE: True, COST: 1.0,
                                                                 GOAL: False}
        return obs, self._reward_safe, terminated, False, {UNSAFE: False, COST: 0.0,
                                                           GOAL: False}

    def render(self) -> np.ndarray | None:
        """The picture of the current state.

        Returns
        -------
        ndarray of shape (400, 600, 3), uint8, or None
            The frame with ``render_mode="rgb_array"``; None with ``"human"`` (the
            frame is shown in the window) and with None (after a warning, as in
            Gymnasium).

        Raises
        ------
        ImportError
            ``"human"`` without pygame-ce (raised when the environment is made).
        """
        if self.render_mode is None:
            gym.logger.warn("You are calling render method without specifying any render "
                            "mode: pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            self._renderer = CartPoleRenderer(self.params, self.setup)
        frame = self._renderer.frame(self.sim._state)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = Window("shieldkit cart-pole", self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        """Close the ``"human"`` window, if one is open."""
        if self._window is not None:
            self._window.close()

    def __getstate__(self) -> dict[str, Any]:
        # A window holds pygame objects, which do not pickle: a copy opens its own.
        state = self.__dict__.copy()
        state["_window"] = None
        return state
