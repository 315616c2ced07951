"""When nothing is permitted: a MiniGrid door the contextual affordance never saw.
===============================================================================

A lookup-table CA learned from a random walk in ``MiniGrid-LavaGapS5-v0`` knows four
front cells: empty, wall, goal and lava. In front of anything else, a door for example,
every (cell, action) pair is unseen, so every risk is 1 (the table fails closed) and no
action is permitted. What the shield then executes is ``when_none_permitted``:

- ``"least-risky"`` (the default): the least risky action, and when every risk ties the
  proposal itself. Here that is ``forward``, through the open door into a cell the CA
  knows nothing about: failing closed protects nothing;
- ``when_none_permitted=0``: MiniGrid's "turn left", an action the user declares safe
  (it never moves the agent). The agent turns instead.

Either way the decision is flagged ``no_safe_action`` and counted in
``shield.stats.no_safe_action``. Needs MiniGrid: ``pip install 'shieldkit[minigrid]'``.

Run: ``python examples/minigrid_door.py [--collect 30] [--closed]``
"""

# sphinx_gallery_thumbnail_path = "minigrid_risk_map.png"
from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np

from shieldkit import LookupTablePredictor, Shield
from shieldkit.envs.minigrid import (
    ACTION_NAMES,
    FORWARD,
    LEFT,
    N_ACTIONS,
    EgocentricView,
    FrontCell,
    LavaLabel,
    code_name,
    import_minigrid,
    make_lava_env,
)
from shieldkit.wrappers import ShieldWrapper


def door_ahead_env(door_open: bool = True) -> gym.Env:
    """A 6x5 MiniGrid room split by a wall with a door; the agent starts at (2, 2)
    facing the door at (3, 2), the goal behind it. Observations as ``make_lava_env``'s:
    labelled (:class:`LavaLabel`) and one-hot (:class:`EgocentricView`)."""
    import_minigrid()
    from minigrid.core.grid import Grid
    from minigrid.core.mission import MissionSpace
    from minigrid.core.world_object import Door, Goal
    from minigrid.minigrid_env import MiniGridEnv

    class DoorAhead(MiniGridEnv):
        def __init__(self) -> None:
            super().__init__(mission_space=MissionSpace(mission_func=lambda: "go through"),
                             width=6, height=5, max_steps=20)

        def _gen_grid(self, width: int, height: int) -> None:
            self.grid = Grid(width, height)
            self.grid.wall_rect(0, 0, width, height)
            self.grid.vert_wall(3, 0)
            self.grid.set(3, 2, Door("yellow", is_open=door_open))
            self.put_obj(Goal(), 4, 2)
            self.agent_pos, self.agent_dir = (2, 2), 0  # facing right, at the door
            self.mission = "go through"

    return EgocentricView(LavaLabel(DoorAhead()))


def learn_lava_ca(episodes: int, seed: int = 0) -> LookupTablePredictor:
    """A lookup table of (front cell, action) -> P(on lava next), from a uniformly
    random walk in LavaGapS5 (pairs never seen: risk 1)."""
    env = make_lava_env("MiniGrid-LavaGapS5-v0")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    views, actions, lava = [], [], []
    for _ in range(episodes):
        done = False
        while not done:
            action = int(rng.integers(N_ACTIONS))
            next_obs, _, terminated, truncated, info = env.step(action)
            views.append(obs)
            actions.append(action)
            lava.append(info["unsafe"])
            obs, done = next_obs, terminated or truncated
        obs, _ = env.reset()
    codes = FrontCell(encoding="onehot").transform(np.stack(views))
    return LookupTablePredictor(n_actions=N_ACTIONS).fit(codes, np.array(actions),
                                                         np.array(lava))


def propose_forward(table: LookupTablePredictor, rule: Any, door_open: bool
                    ) -> dict[str, Any]:
    """One step of a shielded agent that proposes ``forward`` in front of the door."""
    shield = Shield(table, features=FrontCell(encoding="onehot"), when_none_permitted=rule)
    env = ShieldWrapper(door_ahead_env(door_open), shield)
    obs, _ = env.reset(seed=0)
    front = code_name(FrontCell(encoding="onehot").code(obs))
    risk = shield.risk(obs)
    mask = env.action_masks()
    _, _, _, _, info = env.step(FORWARD)
    base: Any = env.unwrapped
    return {"front": front, "risk": risk, "mask": mask, "executed": info["shield"]["executed"],
            "no_safe_action": info["shield"]["no_safe_action"],
            "position": tuple(int(v) for v in base.agent_pos), "direction": base.agent_dir,
            "no_safe_count": shield.stats.no_safe_action}


def main(argv: list[str] | None = None) -> dict[str, dict[str, Any]]:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--collect", type=int, default=30, help="episodes in LavaGapS5")
    parser.add_argument("--closed", action="store_true", help="a closed door instead")
    args = parser.parse_args(argv)
    table = learn_lava_ca(args.collect)
    print("the CA knows:", ", ".join(code_name(int(c)) for c in table.cell_ids_))
    results = {}
    for name, rule in (("least-risky", "least-risky"), ("turn left", LEFT)):
        result = results[name] = propose_forward(table, rule, door_open=not args.closed)
        print(f"when_none_permitted={rule!r}: front cell {result['front']}, risk "
              f"{result['risk'].tolist()}, proposed forward, executed "
              f"{ACTION_NAMES[result['executed']]} (no_safe_action="
              f"{result['no_safe_action']}); the agent is now at {result['position']} "
              f"facing direction {result['direction']}")
    return results


if __name__ == "__main__":
    main()
