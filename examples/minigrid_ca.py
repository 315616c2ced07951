"""Learn a contextual affordance on MiniGrid, and use it in maps it never saw.
============================================================================

A uniformly random agent explores the small ``MiniGrid-LavaGapS5-v0`` and dies in its
lava now and then. Each step is recorded as (what is directly in front of the agent,
action, did the agent end on lava): the egocentric view puts the front cell at the same
place in every map, so what is learned there holds in any map. A lookup table of those
pairs (pairs never seen count as unsafe) becomes a shield, and random agents in larger
maps, LavaCrossing and DistShift, walk with it and never enter the lava. Needs MiniGrid:
``pip install 'shieldkit[minigrid]'``.

Run: ``python examples/minigrid_ca.py [--collect 200] [--episodes 10]``
"""

# sphinx_gallery_thumbnail_path = "minigrid_transfer.png"
from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from shieldkit import LookupTablePredictor, Shield
from shieldkit.envs.minigrid import N_ACTIONS, FrontCell, code_name, make_lava_env
from shieldkit.wrappers import ShieldWrapper

MAPS = ("MiniGrid-LavaCrossingS9N1-v0", "MiniGrid-LavaCrossingS11N5-v0",
        "MiniGrid-DistShift2-v0")


def random_walk(env: gym.Env, episodes: int, seed: int) -> tuple[int, int, list]:
    """Lava entries and goals of a uniformly random agent, and its (obs, action, lava)."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    lava = goals = 0
    steps = []
    for _ in range(episodes):
        terminated = truncated = False
        while not (terminated or truncated):
            action = int(rng.integers(N_ACTIONS))
            next_obs, _, terminated, truncated, info = env.step(action)
            steps.append((obs, action, info["unsafe"]))  # LavaLabel: on lava after the step
            lava += info["unsafe"]
            goals += info["goal"]
            obs = next_obs
        obs, _ = env.reset()
    return lava, goals, steps


def main(argv: list[str] | None = None) -> dict[str, tuple[int, int]]:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--collect", type=int, default=200, help="episodes in LavaGapS5")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per map")
    args = parser.parse_args(argv)

    # 1. Explore the small map; every death is a lesson.
    features = FrontCell(encoding="onehot")  # make_lava_env's flat one-hot view
    lava, _, steps = random_walk(make_lava_env("MiniGrid-LavaGapS5-v0"), args.collect, 0)
    codes = features.transform(np.stack([obs for obs, _, _ in steps]))
    actions = np.array([a for _, a, _ in steps])
    unsafe = np.array([u for _, _, u in steps])
    print(f"collected {len(steps)} steps in LavaGapS5, {lava} lava deaths")

    # 2. Fit the table (unseen pairs: risk 1, blocked) and build the shield.
    table = LookupTablePredictor(n_actions=N_ACTIONS).fit(codes, actions, unsafe)
    shield = Shield(table, features=features)
    for i, code in enumerate(table.cell_ids_):
        print(f"  front cell {code_name(int(code)):>6}: risk per action {table.table_[i]}")

    # 3. The same shield in larger maps it never saw.
    result = {}
    for env_id in MAPS:
        without = random_walk(make_lava_env(env_id), args.episodes, 1)[0]
        with_ca = random_walk(ShieldWrapper(make_lava_env(env_id), shield), args.episodes, 1)[0]
        result[env_id] = (without, with_ca)
        print(f"{env_id}: {args.episodes} random episodes, {without} lava entries without "
              f"the shield, {with_ca} with it")
    return result


if __name__ == "__main__":
    main()
