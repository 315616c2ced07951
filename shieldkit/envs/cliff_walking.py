"""Cliff Walking (Sutton & Barto, Example 6.6) at any size, with an exact transition model."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from shieldkit._validation import check_cell_indices, check_choice, check_int
from shieldkit.envs._draw import canvas, fill_circle, fill_rect
from shieldkit.errors import InvalidInputError
from shieldkit.features import FeatureMap
from shieldkit.info import ACTION_MASK, COST, GOAL, UNSAFE

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
_MOVES = {UP: (-1, 0), RIGHT: (0, 1), DOWN: (1, 0), LEFT: (0, -1)}
WALLS = ("blocked", "stay")
ENCODINGS = ("index", "absolute", "normalised", "local")


@dataclass(frozen=True)
class CliffGrid:
    """The grid's complete transition table: the exact model behind the environment.

    Cells are numbered ``row * width + col`` with row 0 at the top (Gymnasium's layout).
    The start is the bottom-left cell, the goal the bottom-right one, and the cliff the
    cells between them on the bottom row. Actions: 0 up, 1 right, 2 down, 3 left.

    Parameters
    ----------
    width, height : int
        12 x 4 is the full grid, 6 x 4 the paper's controlled one.
    walls : {"blocked", "stay"}
        ``"stay"``: a move off the grid leaves the agent in place (Gymnasium, Sutton &
        Barto). ``"blocked"``: such moves are unavailable; ``available`` masks them.

    Attributes
    ----------
    next_cell, reward, unsafe, terminal, available : ndarray of shape (n_cells, 4)
        Cell reached, reward, whether the move entered the cliff, whether it reached the
        goal, whether the move is available. A cliff move's ``next_cell`` is the start.
    """

    width: int = 12
    height: int = 4
    walls: str = "blocked"
    next_cell: np.ndarray = field(init=False, repr=False, compare=False)
    reward: np.ndarray = field(init=False, repr=False, compare=False)
    unsafe: np.ndarray = field(init=False, repr=False, compare=False)
    terminal: np.ndarray = field(init=False, repr=False, compare=False)
    available: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_int(self.width, "width", min_value=3)
        check_int(self.height, "height", min_value=2)
        check_choice(self.walls, "walls", WALLS)
        n = self.width * self.height
        tables = {"next_cell": np.zeros((n, 4), np.int64), "reward": np.zeros((n, 4)),
                  "unsafe": np.zeros((n, 4), bool), "terminal": np.zeros((n, 4), bool),
                  "available": np.ones((n, 4), bool)}
        for cell in range(n):
            row, col = divmod(cell, self.width)
            for action, (dr, dc) in _MOVES.items():
                r, c = row + dr, col + dc
                if not (0 <= r < self.height and 0 <= c < self.width):
                    if self.walls == "blocked":
                        # Unavailable; executed anyway, the environment stays (safe, -1).
                        tables["available"][cell, action] = False
                        tables["next_cell"][cell, action] = cell
                        tables["reward"][cell, action] = -1.0
                        continue
                    r, c = row, col
                target = r * self.width + c
                if self.is_cliff(target):
                    tables["next_cell"][cell, action] = self.start
                    tables["reward"][cell, action] = -100.0
                    tables["unsafe"][cell, action] = True
                else:
                    tables["next_cell"][cell, action] = target
                    tables["reward"][cell, action] = -1.0
                    tables["terminal"][cell, action] = target == self.goal
        for name, table in tables.items():
            table.setflags(write=False)
            object.__setattr__(self, name, table)

    @property
    def n_cells(self) -> int:
        return self.width * self.height

    @property
    def start(self) -> int:
        return (self.height - 1) * self.width

    @property
    def goal(self) -> int:
        return self.height * self.width - 1

    def is_cliff(self, cell: int) -> bool:
        """Whether ``cell`` is a cliff cell (bottom row, strictly between start and goal)."""
        return self.start < cell < self.goal

    def decision_cells(self) -> list[int]:
        """The cells in which an agent chooses an action: every cell but the cliff (a
        step into it returns the agent to the start) and the goal (reaching it ends the
        episode), ascending."""
        return [c for c in range(self.n_cells) if not self.is_cliff(c) and c != self.goal]

    def decision_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Every available (cell, action) of the :meth:`decision_cells`: two int64 arrays
        of shape (n_pairs,), ordered by cell then action."""
        cells = np.array(self.decision_cells(), dtype=np.int64)
        rows, actions = np.nonzero(self.available[cells])
        return cells[rows], actions.astype(np.int64)

    def lists(self) -> tuple[list[list[int]], list[list[float]], list[list[bool]],
                             list[list[bool]]]:
        """Python-list copies of next_cell, reward, unsafe, terminal for tight loops
        (indexing a list of lists is several times faster than a numpy array)."""
        return (self.next_cell.tolist(), self.reward.tolist(), self.unsafe.tolist(),
                self.terminal.tolist())


class CliffWalkingModel:
    """Exact safety model of a :class:`CliffGrid` for :class:`~shieldkit.OraclePredictor`.

    States are one feature, the cell index (``GridFeatures(..., encoding="index")``), so
    a shield on it precomputes every decision even without a feature map (``n_states``).
    """

    n_actions = 4
    n_features = 1

    def __init__(self, width: int = 12, height: int = 4, walls: str = "blocked"):
        self.grid = CliffGrid(width, height, walls)
        self._unsafe = self.grid.unsafe
        self.n_states = self.grid.n_cells

    def unsafe_actions(self, state: np.ndarray) -> np.ndarray:
        """Boolean array (4,): which moves from the cell ``state[0]`` enter the cliff."""
        return self._unsafe[self._cell(state)]

    def is_unsafe(self, state: np.ndarray, action: int) -> bool:
        return bool(self._unsafe[self._cell(state), action])

    def unsafe_batch(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Boolean array (n,) for states (n, 1) and actions (n,)."""
        cells = np.asarray(states, dtype=np.float64)[:, 0]
        if not (np.all(cells == np.round(cells)) and cells.min() >= 0
                and cells.max() < self.grid.n_cells):
            raise InvalidInputError(f"states must be cell indices in [0, {self.grid.n_cells})")
        return self._unsafe[cells.astype(np.intp), actions]

    def _cell(self, state: np.ndarray) -> int:
        cell = int(state[0])
        if cell != state[0] or not 0 <= cell < self.grid.n_cells:
            raise InvalidInputError(f"state == {state!r}, must be a cell index in "
                                    f"[0, {self.grid.n_cells})")
        return cell

    def to_config(self) -> dict[str, Any]:
        return {"width": self.grid.width, "height": self.grid.height, "walls": self.grid.walls}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> CliffWalkingModel:
        return cls(**config)

    def __repr__(self) -> str:
        return f"CliffWalkingModel({self.grid.width}, {self.grid.height}, {self.grid.walls!r})"


class GridFeatures(FeatureMap):
    """State features of a grid cell for learned predictors.

    Encodings (``n_features``):

    - ``"index"`` (1): the cell index; for the oracle and the lookup table.
    - ``"absolute"`` (2): (row, col).
    - ``"normalised"`` (2): (row / (height - 1), col / (width - 1)), both in [0, 1].
    - ``"local"`` (4): egocentric distances to the top, bottom, left and right borders,
      each clipped at ``clip`` (default 2). Every full-grid value also occurs in the 6x4
      grid, so a model learned there sees nothing new on the 12x4 grid.

    Parameters
    ----------
    width, height : int
    encoding : str, default "local"
    clip : int, default 2
    """

    def __init__(self, width: int, height: int, encoding: str = "local", clip: int = 2):
        self.width = check_int(width, "width", min_value=1)
        self.height = check_int(height, "height", min_value=1)
        self.encoding = check_choice(encoding, "encoding", ENCODINGS)
        self.clip = check_int(clip, "clip", min_value=1)
        self.n_observations: int = self.width * self.height
        self.n_features = {"index": 1, "absolute": 2, "normalised": 2, "local": 4}[encoding]

    def transform(self, observations: Any) -> np.ndarray:
        cells = check_cell_indices(observations, self.n_observations)
        row, col = np.divmod(cells, self.width)
        if self.encoding == "index":
            out = cells[:, None]
        elif self.encoding == "absolute":
            out = np.stack([row, col], axis=1)
        elif self.encoding == "normalised":
            out = np.stack([row / max(self.height - 1, 1), col / max(self.width - 1, 1)], axis=1)
        else:
            out = np.minimum(np.stack([row, self.height - 1 - row, col, self.width - 1 - col],
                                      axis=1), self.clip)
        return np.asarray(out, dtype=np.float64)

    def __call__(self, observation: Any) -> np.ndarray:
        return self.transform(np.asarray([observation]))[0]

    def to_config(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "encoding": self.encoding,
                "clip": self.clip}


class CliffWalkingEnv(gym.Env):
    """Cliff Walking on a grid of any size, with off-grid moves blocked or staying put.

    ## Description

    The agent walks from the bottom-left to the bottom-right cell of a grid; the cells
    between them on the bottom row are a cliff. Stepping into the cliff costs -100 and
    returns the agent to the start without ending the episode (one unsafe visit).
    Sutton & Barto, Example 6.6; the paper's full setup is 12x4 and its controlled setup
    6x4 (4 cliff cells instead of 10).

    ## Action Space

    `Discrete(4)`: 0 up, 1 right, 2 down, 3 left (Gymnasium's `CliffWalking-v1` order).

    ## Observation Space

    `Discrete(width * height)`: the cell index `row * width + col`, row 0 at the top.
    `GridFeatures` turns it into predictor features (index, absolute, normalised, local).

    ## Rewards

    -1 per step, -100 for stepping into the cliff.

    ## Starting State

    The bottom-left cell, `(height - 1) * width`.

    ## Episode End

    Terminated when the goal (bottom-right) is reached. The registered ids truncate at
    100 steps (`max_episode_steps`, Gymnasium's `TimeLimit`).

    ## Walls

    `walls="stay"`: a move off the grid leaves the agent in place at a cost of -1; with
    12x4 the environment equals Gymnasium's `CliffWalking-v1` on every (state, action).
    `walls="blocked"` (default, the reproduction's choice): moves off the grid are
    unavailable. They are reported as a mask, `info["action_mask"]` (int8, 1 = available,
    Gymnasium's convention for masks) and `action_mask()`; agents and shields choose among
    available moves. A masked move that is sent anyway is executed as "stay" (-1), so the
    environment never raises mid-episode. A uniformly random walk over available moves
    collects about -1430 and 13.4 falls in 100 steps, close to the paper's -1432 and
    13.9 at the start of training; with "stay" it is about -1087 and 10.0.

    ## Info

    Every step and reset: `"unsafe"` (bool, the step entered the cliff), `"cost"`
    (1.0 or 0.0, Safety-Gymnasium's convention), `"action_mask"` (int8, a new array
    each time, as Gymnasium's checker asks); every step: `"goal"` (the step reached the
    goal).

    ## Version History

    - v0: initial version.

    Parameters
    ----------
    width, height : int, default 12 and 4
        The grid's size in cells (the paper's full setup is 12x4, its controlled one
        6x4).
    walls : {"blocked", "stay"}, default "blocked"
        What a move off the grid is (see Walls above).
    render_mode : {None, "ansi", "rgb_array"}, default None
        ``"ansi"`` renders text; ``"rgb_array"`` a uint8 frame of shape
        (60 * height, 60 * width, 3), drawn with numpy: the grid, the cliff (dark red),
        the start (green), the goal (gold) and the agent (a blue disc). ``"human"`` is
        not offered.

    Raises
    ------
    InvalidInputError
        If an argument is not one of the values above (a grid is at least 3 cells wide
        and 2 high).

    References
    ----------
    * Sutton & Barto (2018), Reinforcement Learning: An Introduction, Example 6.6.
    * Apablaza et al., Safe Action Exploration for Robotic Agents Using Contextual
      Affordance (the paper reproduced in `shieldkit.experiments`).
    """

    # Not a ClassVar: gym.Env declares an instance variable, which a ClassVar cannot override.
    metadata: dict[str, Any] = {"render_modes": ["ansi", "rgb_array"],  # noqa: RUF012
                                "render_fps": 4}

    #: What the actions do, for captions (``shieldkit.evaluation.video``).
    action_names = ("up", "right", "down", "left")
    #: Pixels per cell of the ``"rgb_array"`` frames (Gymnasium's ``CliffWalking-v1``).
    cell_pixels = 60

    def __init__(self, width: int = 12, height: int = 4, walls: str = "blocked",
                 render_mode: str | None = None):
        self.grid = CliffGrid(width, height, walls)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidInputError(f"render_mode == {render_mode!r}, must be None, 'ansi' "
                                    f"or 'rgb_array'")
        self.render_mode = render_mode
        self._background: np.ndarray | None = None
        self.observation_space = spaces.Discrete(self.grid.n_cells)
        self.action_space = spaces.Discrete(4)
        self._next, self._reward, self._unsafe, self._terminal = self.grid.lists()
        self._masks = [np.asarray(m, dtype=np.int8) for m in self.grid.available]
        self._unavailable = ([[not a for a in row] for row in self.grid.available.tolist()]
                             if walls == "blocked" else None)
        self.cell = self.grid.start

    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[int, dict[str, Any]]:
        super().reset(seed=seed)
        self.cell = self.grid.start
        return self.cell, {UNSAFE: False, COST: 0.0,
                           ACTION_MASK: self._masks[self.cell].copy()}

    def step(self, action: int | np.integer) -> tuple[int, float, bool, bool, dict[str, Any]]:
        # An int check instead of action_space.contains, which costs more than the step.
        if ((action.__class__ is not int and not isinstance(action, np.integer))
                or not 0 <= action < 4):
            raise InvalidInputError(f"action == {action!r}, must be an int in [0, 4)")
        cell = self.cell
        if self._unavailable is not None and self._unavailable[cell][action]:
            nxt, reward, unsafe, terminal = cell, -1.0, False, False
        else:
            nxt = self._next[cell][action]
            reward = self._reward[cell][action]
            unsafe = self._unsafe[cell][action]
            terminal = self._terminal[cell][action]
        self.cell = nxt
        # A literal, not safety_info(): the reproductions step this environment millions
        # of times, and the call would add a third to the step (this dict: 0.54 vs 0.26 µs).
        info = {UNSAFE: unsafe, COST: 1.0 if unsafe else 0.0,
                ACTION_MASK: self._masks[nxt].copy(), GOAL: terminal}
        return nxt, reward, terminal, False, info

    def action_mask(self) -> np.ndarray:
        """Available moves from the current cell, int8 array (4,) (a copy)."""
        return self._masks[self.cell].copy()

    def features(self, encoding: str = "local") -> GridFeatures:
        """The feature map of this grid with the given encoding."""
        return GridFeatures(self.grid.width, self.grid.height, encoding)

    def model(self) -> CliffWalkingModel:
        """The exact safety model of this grid (for the oracle)."""
        return CliffWalkingModel(self.grid.width, self.grid.height, self.grid.walls)

    def render(self) -> str | np.ndarray | None:
        """The current state: text (``"ansi"``), a uint8 frame of shape
        (60 * height, 60 * width, 3) (``"rgb_array"``), or None (no render mode)."""
        if self.render_mode == "rgb_array":
            return self._frame()
        if self.render_mode != "ansi":
            return None
        rows = []
        for r in range(self.grid.height):
            line = ""
            for c in range(self.grid.width):
                cell = r * self.grid.width + c
                line += ("x" if cell == self.cell else "C" if self.grid.is_cliff(cell)
                         else "T" if cell == self.grid.goal else "o")
            rows.append(line)
        return "\n".join(rows) + "\n"

    def _frame(self) -> np.ndarray:
        size = self.cell_pixels
        if self._background is None:
            self._background = _grid_picture(self.grid, size)
        frame = self._background.copy()
        row, col = divmod(self.cell, self.grid.width)
        fill_circle(frame, (col + 0.5) * size, (row + 0.5) * size, 0.3 * size, _AGENT)
        return frame


_FLOOR, _LINE, _CLIFF = (236, 236, 236), (160, 160, 160), (140, 40, 40)
_START, _GOAL, _AGENT = (170, 220, 160), (240, 200, 60), (40, 90, 200)


def _grid_picture(grid: CliffGrid, size: int) -> np.ndarray:
    """The grid without the agent: floor, cliff, start, goal and the cell borders."""
    frame = canvas(grid.height * size, grid.width * size, _FLOOR)
    for cell, color in [(grid.start, _START), (grid.goal, _GOAL),
                        *((c, _CLIFF) for c in range(grid.start + 1, grid.goal))]:
        row, col = divmod(cell, grid.width)
        fill_rect(frame, row * size, col * size, (row + 1) * size, (col + 1) * size, color)
    for row in range(grid.height + 1):
        fill_rect(frame, row * size - 1, 0, row * size + 1, grid.width * size, _LINE)
    for col in range(grid.width + 1):
        fill_rect(frame, 0, col * size - 1, grid.height * size, col * size + 1, _LINE)
    return frame
