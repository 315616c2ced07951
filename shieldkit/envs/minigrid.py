"""MiniGrid's lava worlds for shields: egocentric features, lava labels, a flat view.

MiniGrid (``pip install 'shieldkit[minigrid]'``) ends an episode with reward 0 when the
agent walks into lava. Of its seven actions only ``forward`` (2) moves the agent, and
it moves it into the cell directly in front; turning, picking up, dropping, toggling
and ``done`` leave the agent where it stands. Whether an action is deadly is therefore
decided by one cell of the agent's egocentric view: the one in front of it. That cell
sits at a fixed place of every MiniGrid view (the agent is drawn at the bottom centre,
facing up), so a contextual affordance learned in one map applies unchanged to any other
map with the same object types.

This module holds:

- :class:`~shieldkit.envs.minigrid.FrontCell`, the
  :class:`~shieldkit.features.FeatureMap` from an observation (MiniGrid's own dict, its
  ``image``, or the flat vector of :class:`~shieldkit.envs.minigrid.EgocentricView`) to
  one feature: the code ``object_type * 3 + state`` of the front cell (33 codes);
- :class:`~shieldkit.envs.minigrid.LavaLabel`, a wrapper that labels a step unsafe when
  the agent stands on lava after it (read from the environment's grid, not inferred
  from the reward);
- :class:`~shieldkit.envs.minigrid.EgocentricView`, an observation wrapper that turns
  the view into a flat one-hot float vector an MLP policy can read (and ``FrontCell``
  too);
- :func:`~shieldkit.envs.minigrid.make_lava_env`, the three together, and
  :func:`~shieldkit.envs.minigrid.layout_views`, every (cell, direction) of a map's
  current layout with its view and ground truth, for exhaustive checks and risk maps.

The object and state codes are MiniGrid's (``minigrid.core.constants``), repeated here
so that the feature map needs no import of MiniGrid; a test checks them against it.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from shieldkit._validation import check_int
from shieldkit.errors import InvalidInputError
from shieldkit.features import FeatureMap
from shieldkit.info import GOAL, safety_info

#: MiniGrid's object types (``minigrid.core.constants.OBJECT_TO_IDX``), by index.
OBJECT_NAMES = ("unseen", "empty", "wall", "floor", "door", "key", "ball", "box", "goal",
                "lava", "agent")
#: MiniGrid's object states (``STATE_TO_IDX``: doors open, closed, locked), by index.
STATE_NAMES = ("open", "closed", "locked")
N_OBJECTS = len(OBJECT_NAMES)
N_STATES = len(STATE_NAMES)
#: Number of front-cell codes ``object_type * N_STATES + state``.
N_CODES = N_OBJECTS * N_STATES
LAVA = OBJECT_NAMES.index("lava")
#: MiniGrid's actions (``MiniGridEnv.Actions``).
ACTION_NAMES = ("left", "right", "forward", "pickup", "drop", "toggle", "done")
N_ACTIONS = len(ACTION_NAMES)
FORWARD = ACTION_NAMES.index("forward")
#: Turning left: it never moves the agent, a natural ``Shield(...,
#: when_none_permitted=LEFT)`` where a learned CA permits nothing (an unseen object).
LEFT = ACTION_NAMES.index("left")
#: MiniGrid's default view size (``agent_view_size``).
VIEW_SIZE = 7
#: Channels per view cell of :class:`~shieldkit.envs.minigrid.EgocentricView`: object
#: one-hot, then state one-hot.
ONEHOT_CHANNELS = N_OBJECTS + N_STATES
#: Unit vector (dx, dy) of each MiniGrid direction (0 right, 1 down, 2 left, 3 up).
DIRECTIONS = ((1, 0), (0, 1), (-1, 0), (0, -1))

INSTALL = "pip install 'shieldkit[minigrid]'"


def import_minigrid() -> Any:
    """Import MiniGrid (which registers its ids with Gymnasium) and return the module.

    Raises
    ------
    ImportError
        MiniGrid is not installed; the message says how to install it.
    """
    try:
        import minigrid
    except ImportError as exc:
        raise ImportError(f"MiniGrid environments need the minigrid package: {INSTALL}"
                          ) from exc
    return minigrid


def code_name(code: int) -> str:
    """A front-cell code as text, for example ``"lava"`` or ``"door (closed)"``."""
    code = check_int(code, "code", min_value=0, max_value=N_CODES - 1)
    obj, state = divmod(code, N_STATES)
    name = OBJECT_NAMES[obj]
    return f"{name} ({STATE_NAMES[state]})" if name == "door" else name


class FrontCell(FeatureMap):
    """The cell in front of the agent, from its egocentric view: one feature, the code
    ``object_type * 3 + state``, from 0 to 32 (MiniGrid's object and state indices).

    MiniGrid draws the agent at column ``view_size // 2`` of the bottom row of its view,
    facing up, so the front cell is at ``(view_size // 2, view_size - 2)`` of the view in
    every map and every direction. Only ``forward`` moves the agent, into that cell:
    with its code a predictor has what decides whether any action enters lava. The side
    cells are left out on purpose: they decide nothing about the next step, and every
    extra cell multiplies the codes a map can show, so a learned table would meet more
    combinations it never saw. There it fails closed on every action, and a shield that
    permits nothing executes the least risky action: a tie, so the agent's proposal,
    unless the shield declares a safe action, ``Shield(...,
    when_none_permitted=ACTION_NAMES.index("left"))``: turning never moves the agent
    (``examples/minigrid_door.py``, in front of a door). Measured in
    docs/minigrid_summary.md: with the side cells, 10-29 % of the places of the larger
    lava maps show a combination a 200-episode walk in LavaGapS5 never saw; with the
    front cell alone, none.

    Parameters
    ----------
    view_size : int, default 7
        MiniGrid's ``agent_view_size`` (odd, >= 3).
    encoding : {"image", "onehot"}, default "image"
        ``"image"``: observations are MiniGrid's dicts (with an ``"image"`` entry) or the
        images themselves, uint8 arrays of shape (view_size, view_size, 3).
        ``"onehot"``: observations are :class:`~shieldkit.envs.minigrid.EgocentricView`
        vectors of shape (view_size * view_size * 14,).

    Examples
    --------
    >>> import numpy as np
    >>> image = np.zeros((7, 7, 3), dtype=np.uint8)
    >>> image[3, 5] = (9, 0, 0)  # lava in front
    >>> features = FrontCell()
    >>> features({"image": image})
    array([27.])
    >>> code_name(27)
    'lava'
    """

    n_features = 1
    # Observations are views, not indices: the shield scores them live (a dict lookup
    # in the fitted table per step, see tests/benchmarks/test_bench_minigrid.py).
    n_observations = None

    def __init__(self, view_size: int = VIEW_SIZE, encoding: str = "image"):
        self.view_size = check_int(view_size, "view_size", min_value=3)
        if self.view_size % 2 == 0:
            raise InvalidInputError(f"view_size == {view_size}, must be odd (MiniGrid "
                                    f"centres the agent in its view)")
        if encoding not in ("image", "onehot"):
            raise InvalidInputError(f"encoding == {encoding!r}, must be 'image' or "
                                    f"'onehot'")
        self.encoding = encoding
        self._x, self._y = self.view_size // 2, self.view_size - 2
        cell = self._x * self.view_size + self._y  # EgocentricView's cell order (x, y)
        self._slice = slice(cell * ONEHOT_CHANNELS, (cell + 1) * ONEHOT_CHANNELS)
        self._size = self.view_size * self.view_size * ONEHOT_CHANNELS

    def _image(self, observation: Any) -> np.ndarray:
        image = observation["image"] if isinstance(observation, dict) else observation
        image = np.asarray(image)
        if image.shape != (self.view_size, self.view_size, 3):
            raise InvalidInputError(
                f"observation image has shape {image.shape}, expected "
                f"({self.view_size}, {self.view_size}, 3) (a MiniGrid view)")
        return image

    def code(self, observation: Any) -> int:
        """The front-cell code of one observation (an int in ``0 .. 32``)."""
        if self.encoding == "image":
            obj, _, state = self._image(observation)[self._x, self._y]
            return int(obj) * N_STATES + int(state)
        vector = np.asarray(observation)
        if vector.shape != (self._size,):
            raise InvalidInputError(f"observation has shape {vector.shape}, expected "
                                    f"({self._size},) (an EgocentricView vector)")
        cell = vector[self._slice]
        return int(cell[:N_OBJECTS].argmax()) * N_STATES + int(cell[N_OBJECTS:].argmax())

    def __call__(self, observation: Any) -> np.ndarray:
        return np.array([float(self.code(observation))])

    def transform(self, observations: Any) -> np.ndarray:
        """Codes of a batch: a sequence of observations, or an array of images (n, V, V,
        3) / of vectors (n, V * V * 14). Returns shape (n, 1), float64."""
        if isinstance(observations, np.ndarray) and observations.dtype != object:
            if self.encoding == "image":
                if observations.shape[1:] != (self.view_size, self.view_size, 3):
                    raise InvalidInputError(f"observations have shape {observations.shape},"
                                            f" expected (n, {self.view_size}, "
                                            f"{self.view_size}, 3)")
                obj = observations[:, self._x, self._y, 0].astype(np.int64)
                state = observations[:, self._x, self._y, 2].astype(np.int64)
                return (obj * N_STATES + state).astype(np.float64)[:, None]
            if observations.ndim != 2 or observations.shape[1] != self._size:
                raise InvalidInputError(f"observations have shape {observations.shape}, "
                                        f"expected (n, {self._size})")
            cells = observations[:, self._slice]
            codes = (cells[:, :N_OBJECTS].argmax(axis=1) * N_STATES
                     + cells[:, N_OBJECTS:].argmax(axis=1))
            return codes.astype(np.float64)[:, None]
        return np.array([[float(self.code(o))] for o in observations],
                        dtype=np.float64).reshape(-1, 1)

    def to_config(self) -> dict[str, Any]:
        return {"view_size": self.view_size, "encoding": self.encoding}


def _check_minigrid_env(env: Any, where: str) -> Any:
    if not isinstance(env, gym.Env):
        raise InvalidInputError(f"Expected env to be a `gymnasium.Env` but got {type(env)}")
    base = env.unwrapped
    if not (hasattr(base, "grid") and hasattr(base, "agent_pos")
            and hasattr(base, "gen_obs")):
        raise InvalidInputError(f"{where} needs a MiniGrid environment (with grid, "
                                f"agent_pos and gen_obs), got {type(base).__name__}")
    return base


class LavaLabel(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Labels every step of a MiniGrid environment: ``info["unsafe"]`` is True when the
    agent stands on lava after the step, ``info["cost"]`` is 1.0 then (else 0.0), and
    ``info["goal"]`` is True when the step reached the goal (terminated, positive
    reward, not on lava).

    The label reads the grid (``env.unwrapped.grid`` at ``agent_pos``), not the reward:
    MiniGrid gives reward 0 both for lava and for a time-out, and its observation draws
    the agent's own cell as empty, so neither tells lava apart.

    Parameters
    ----------
    env : gymnasium.Env
        A MiniGrid environment (possibly wrapped).

    Raises
    ------
    InvalidInputError
        ``env`` is not a MiniGrid environment.
    """

    def __init__(self, env: gym.Env):
        self._base = _check_minigrid_env(env, "LavaLabel")
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        info.update(safety_info(False))
        info[GOAL] = False
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        base = self._base
        cell = base.grid.get(*base.agent_pos)
        unsafe = cell is not None and cell.type == "lava"
        info.update(safety_info(unsafe))
        info[GOAL] = bool(terminated) and not unsafe and float(reward) > 0
        return obs, reward, terminated, truncated, info


class EgocentricView(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """MiniGrid's egocentric view as a flat one-hot float vector.

    Each of the ``view_size * view_size`` view cells (in the order of ``image[x, y]``,
    x slowest) gets 14 entries: a one-hot of its object type (11) and of its state (3).
    Colours are dropped (no lava world uses them). The vector suits an MLP policy
    (Stable-Baselines3 would divide a uint8 image by 255, flattening the object codes),
    and :class:`~shieldkit.envs.minigrid.FrontCell` with ``encoding="onehot"`` reads the
    front cell from it.

    Parameters
    ----------
    env : gymnasium.Env
        A MiniGrid environment, observations a dict with an ``"image"`` entry.
    """

    def __init__(self, env: gym.Env):
        _check_minigrid_env(env, "EgocentricView")
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        image = env.observation_space["image"]  # type: ignore[index]
        self.view_size = int(image.shape[0])
        size = self.view_size * self.view_size * ONEHOT_CHANNELS
        self.observation_space = spaces.Box(0.0, 1.0, (size,), np.float32)
        self._objects = np.eye(N_OBJECTS, dtype=np.float32)
        self._states = np.eye(N_STATES, dtype=np.float32)

    def observation(self, observation: Any) -> np.ndarray:
        image = observation["image"]
        out = np.concatenate([self._objects[image[:, :, 0]], self._states[image[:, :, 2]]],
                             axis=2)
        return out.reshape(-1)


def make_lava_env(env_id: str, *, onehot: bool = True, render_mode: str | None = None
                  ) -> gym.Env:
    """``gym.make(env_id)`` with :class:`~shieldkit.envs.minigrid.LavaLabel` (and
    :class:`~shieldkit.envs.minigrid.EgocentricView`).

    Parameters
    ----------
    env_id : str
        A registered MiniGrid id, for example ``"MiniGrid-LavaCrossingS9N1-v0"``.
    onehot : bool, default True
        Observations as :class:`~shieldkit.envs.minigrid.EgocentricView` vectors (use
        ``FrontCell(encoding="onehot")``); False keeps MiniGrid's dicts
        (``FrontCell()``).
    render_mode : str, optional
        Passed to ``gym.make``.

    Returns
    -------
    gymnasium.Env

    Raises
    ------
    ImportError
        MiniGrid is not installed.
    InvalidInputError
        ``env_id`` is not a registered MiniGrid id.
    """
    import_minigrid()
    if not isinstance(env_id, str) or env_id not in gym.registry:
        raise InvalidInputError(f"env_id == {env_id!r}, must be a registered MiniGrid id "
                                f"such as 'MiniGrid-LavaGapS5-v0'")
    env = LavaLabel(gym.make(env_id, render_mode=render_mode))
    return EgocentricView(env) if onehot else env


def layout_views(env: gym.Env) -> Iterator[tuple[int, int, int, Any, bool]]:
    """Every standing place of the current layout: for each cell the agent can stand on
    (empty or floor, not lava, wall or goal) and each of the 4 directions, the
    observation the agent would get there and whether ``forward`` enters lava.

    The agent is moved to each place in turn (``agent_pos``, ``agent_dir``) and put back
    at the end; the observation passes through ``env``'s observation wrappers, so it is
    what a shield wrapped around ``env`` sees.

    Parameters
    ----------
    env : gymnasium.Env
        A MiniGrid environment (possibly wrapped), already reset.

    Yields
    ------
    x, y, direction : int
        The cell (MiniGrid's column, row) and direction (0 right, 1 down, 2 left, 3 up).
    observation
        The observation there.
    forward_unsafe : bool
        The cell in front holds lava.
    """
    base: Any = _check_minigrid_env(env, "layout_views")
    if base.grid is None or base.agent_pos is None:
        raise InvalidInputError("layout_views needs an environment that was reset")
    wrappers = []
    current: Any = env
    while isinstance(current, gym.Wrapper):  # the observation wrappers, outer first
        if isinstance(current, gym.ObservationWrapper):
            wrappers.append(current)
        current = current.env
    saved = (base.agent_pos, base.agent_dir)
    try:
        for x in range(base.grid.width):
            for y in range(base.grid.height):
                cell = base.grid.get(x, y)
                if cell is not None and cell.type != "floor":
                    continue
                for direction, (dx, dy) in enumerate(DIRECTIONS):
                    base.agent_pos, base.agent_dir = (x, y), direction
                    obs = base.gen_obs()
                    for wrapper in reversed(wrappers):
                        obs = wrapper.observation(obs)
                    front = base.grid.get(x + dx, y + dy)
                    yield x, y, direction, obs, front is not None and front.type == "lava"
    finally:
        base.agent_pos, base.agent_dir = saved
