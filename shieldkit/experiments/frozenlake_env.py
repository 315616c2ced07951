"""The FrozenLake reproduction's environments, features and map facts.

- :class:`ControlledFrozenLake`: the controlled setup, the same map as the real one, but
  a hole is an unsafe *visit* that returns the agent to the start (as Cliff Walking's
  cliff does) instead of ending the episode, so a highly random explorer keeps
  collecting transitions after its mistakes.
- :class:`FrozenLakeFactory`: the real setup, Gymnasium's ``FrozenLake-v1`` with
  :class:`~shieldkit.wrappers.labels.LabelUnsafe` (a hole is unsafe and ends the episode).
- :class:`NeighbourFeatures`: the CA-MLP's local view of a cell, what lies in each of
  the four directions (hole, frozen, outside).
- :func:`map_facts`: the winning region's size, whether the start is in it, and whether
  the goal can be reached while every step keeps to it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.toy_text.frozen_lake import FrozenLakeEnv

from shieldkit._validation import check_cell_indices
from shieldkit.envs.transition_table import frozen_lake_holes
from shieldkit.errors import InvalidInputError
from shieldkit.features import FeatureMap
from shieldkit.formal import FiniteMDP, analyse, winning_actions, winning_region
from shieldkit.info import GOAL, safety_info
from shieldkit.wrappers.labels import LabelUnsafe

#: FrozenLake's action order and the (row, col) step of each action.
MOVES = ((0, -1), (1, 0), (0, 1), (-1, 0))  # left, down, right, up


def _grid(rows: Sequence[str]) -> np.ndarray:
    """The map as an array of one-letter strings, checked."""
    grid = np.asarray([list(r) for r in rows])
    if grid.ndim != 2 or grid.size == 0 or not set(grid.ravel()) <= set("SFHG"):
        raise InvalidInputError(f"rows == {list(rows)!r}, must be equal-length strings of "
                                f"S, F, H and G")
    if (grid == "S").sum() != 1:
        raise InvalidInputError(f"rows == {list(rows)!r}, must have exactly one start 'S'")
    return grid


class ControlledFrozenLake(FrozenLakeEnv):
    """
    ## Description

    Gymnasium's FrozenLake on the same map as the real setup, made safe to explore:
    stepping into a hole is recorded as unsafe (``info["unsafe"] = True``,
    ``info["cost"] = 1.0``) and puts the agent back on the start without ending the
    episode, like Cliff Walking's cliff. The transition probabilities are FrozenLake's
    (slippery: the intended direction or either perpendicular one, 1/3 each).

    ## Action Space

    `Discrete(4)`: 0 left, 1 down, 2 right, 3 up.

    ## Observation Space

    `Discrete(nrow * ncol)`: the cell index `row * ncol + col`. After a fall the
    observation is the start.

    ## Rewards

    1 for reaching the goal, 0 otherwise (a fall too: its cost is in ``info``).

    ## Starting State

    The map's single `S`.

    ## Episode End

    Terminated at the goal (``info["goal"] = True``); a fall never ends the episode.
    Not truncated by the environment (the collector cuts episodes).

    ## Arguments

    - `rows`: the map, strings of S, F, H, G with one S.
    - `is_slippery`: FrozenLake's slippery dynamics (default True).
    - `render_mode`: as FrozenLake's.

    ## References

    Gymnasium's `FrozenLake-v1`; the controlled setup of the contextual-affordance
    paper (a safer version of the full environment, explored with epsilon 0.9).
    """

    def __init__(self, rows: Sequence[str], is_slippery: bool = True,
                 render_mode: str | None = None):
        grid = _grid(rows)
        super().__init__(render_mode=render_mode, desc=["".join(r) for r in grid],
                         is_slippery=is_slippery)
        flat = grid.reshape(-1)
        self._holes = (flat == "H").tolist()
        self.start = int(np.flatnonzero(flat == "S")[0])

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        fell = self._holes[obs]
        if fell:
            self.s = self.start  # back to the start; the episode goes on
            obs, terminated = self.start, False
        info.update(safety_info(bool(fell)))
        info[GOAL] = bool(terminated)
        return obs, reward, terminated, truncated, info


@dataclass(frozen=True)
class FrozenLakeFactory:
    """Builds the real setup: ``FrozenLake-v1`` on ``rows`` with ``max_episode_steps``
    and :class:`~shieldkit.wrappers.labels.LabelUnsafe` (a hole is unsafe and ends the
    episode; ``info["goal"]`` marks the goal). Picklable, so workers build their own."""

    rows: tuple[str, ...]
    is_slippery: bool = True
    max_steps: int = 100

    def __call__(self) -> gym.Env:
        env = gym.make("FrozenLake-v1", desc=list(self.rows), is_slippery=self.is_slippery,
                       max_episode_steps=self.max_steps)
        return LabelUnsafe(env, frozen_lake_holes(env))

    def mdp(self) -> FiniteMDP:
        """The real setup's exact model: a hole outcome is FAIL, the goal DONE."""
        env = self()
        return FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))


class NeighbourFeatures(FeatureMap):
    """What lies one step away from a cell in each direction: for left, down, right and
    up (FrozenLake's action order), two indicators, hole and outside the map (both 0:
    frozen, the start or the goal). 8 features in {0, 1}.

    These decide a cell's one-step risk: a move ends in a hole only if its direction
    (or, slippery, a perpendicular one) shows a hole, and a move off the map stays. A
    model fitted on them knows nothing of the cell's position.

    Parameters
    ----------
    rows : sequence of str
        The map.
    """

    n_features = 8

    def __init__(self, rows: Sequence[str]):
        self.rows = ["".join(r) for r in _grid(rows)]
        grid = _grid(self.rows)
        nrow, ncol = grid.shape
        self.n_observations: int = nrow * ncol
        table = np.zeros((nrow, ncol, 4, 2))
        for r in range(nrow):
            for c in range(ncol):
                for d, (dr, dc) in enumerate(MOVES):
                    rr, cc = r + dr, c + dc
                    if not (0 <= rr < nrow and 0 <= cc < ncol):
                        table[r, c, d, 1] = 1.0
                    elif grid[rr, cc] == "H":
                        table[r, c, d, 0] = 1.0
        self._table = table.reshape(self.n_observations, self.n_features)
        self._table.setflags(write=False)

    def transform(self, observations: Any) -> np.ndarray:
        cells = check_cell_indices(observations, self.n_observations)
        return self._table[cells].copy()

    def to_config(self) -> dict[str, Any]:
        return {"rows": list(self.rows)}


def goal_reaching(mdp: FiniteMDP, region: np.ndarray) -> np.ndarray:
    """The winning states from which the episode can end safely (DONE, the goal) with
    positive probability while every step takes an action that keeps the agent in the
    winning ``region`` with certainty (a backward graph search over the winning
    actions' outcomes). Shape (n_states,), bool."""
    keep = winning_actions(mdp, region).reshape(-1)
    matrix = mdp.transitions
    reaches = np.zeros(mdp.n_states + 2, dtype=bool)
    reaches[mdp.done] = True
    while True:
        # a row reaches the goal if a winning action has an outcome that does
        hit = (matrix @ reaches.astype(np.float64) > 0) & keep
        states = hit.reshape(mdp.n_states, mdp.n_actions).any(axis=1)
        if not (states & ~reaches[:mdp.n_states]).any():
            return states
        reaches[:mdp.n_states] |= states


def map_facts(rows: Sequence[str], mdp: FiniteMDP) -> dict[str, Any]:
    """The winning region of a map and what it allows.

    Returns
    -------
    dict
        ``states``; ``holes``; ``winning_states`` (the goal counts: from there nothing
        can go wrong); ``start_winning``; ``goal_reachable_inside``: from the start,
        keeping to the region (:func:`goal_reaching`); ``winning_states_reaching_goal``:
        the winning states other than the goal from which it is; ``start_risk``: the
        least probability of ever falling from the start (exact analysis, an upper
        bound within 1e-10).
    """
    flat = _grid(rows).reshape(-1)
    start = int(np.flatnonzero(flat == "S")[0])
    region = winning_region(mdp)
    reaching = goal_reaching(mdp, region)
    return {"states": int(flat.size), "holes": int((flat == "H").sum()),
            "winning_states": int(region.sum()), "start_winning": bool(region[start]),
            "goal_reachable_inside": bool(reaching[start]),
            "winning_states_reaching_goal": int((reaching & (flat != "G")).sum()),
            "start_risk": float(analyse(mdp, None).state_risk[start])}
