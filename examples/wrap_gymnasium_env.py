"""Shield an environment shieldkit did not write: Gymnasium's own ``CliffWalking-v1``.
===================================================================================

The oracle comes from the environment's transition table (``env.unwrapped.P``) and a
predicate on each outcome. The table sends a step into the cliff straight back to the
start cell, so the predicate must look at the reward (-100), not only the next state:
``cliff_fall`` does. A random agent then never falls, in one environment and in a
vector of them (one batched predictor call per step, across autoreset).

Run: ``python examples/wrap_gymnasium_env.py [--steps 5000] [--num-envs 4]``
"""

# sphinx_gallery_thumbnail_path = "cliff_shielded_episode.gif"
from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from shieldkit import oracle_shield
from shieldkit.envs.transition_table import cliff_fall
from shieldkit.wrappers import ShieldWrapper, VectorShieldWrapper


def random_falls(env: gym.Env, steps: int, seed: int) -> int:
    """Steps into the cliff (reward -100) of a uniformly random agent."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    falls = 0
    for _ in range(steps):
        _, reward, terminated, truncated, _ = env.step(int(rng.integers(4)))
        falls += reward <= -100
        if terminated or truncated:
            env.reset()
    return int(falls)


def main(argv: list[str] | None = None) -> dict[str, int]:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--steps", type=int, default=5000, help="random steps")
    parser.add_argument("--num-envs", type=int, default=4, help="sub-environments")
    args = parser.parse_args(argv)

    env = gym.make("CliffWalking-v1")
    shield = oracle_shield(env, cliff_fall)  # exact, precomputed over the 48 cells
    shielded = ShieldWrapper(env, shield, unsafe=cliff_fall)  # unsafe= adds info["cost"]
    falls = {"unshielded": random_falls(gym.make("CliffWalking-v1"), args.steps, 0),
             "shielded": random_falls(shielded, args.steps, 0)}
    print(f"{args.steps} random steps: {falls['unshielded']} falls without the shield, "
          f"{falls['shielded']} with it ({shield.stats.overrides} overrides)")
    obs, _ = shielded.reset(seed=0)
    print(f"permitted in the start cell {obs}: {shielded.action_masks().astype(int)} "
          f"(up, right, down, left)")

    vector = VectorShieldWrapper(
        gym.make_vec("CliffWalking-v1", num_envs=args.num_envs, vectorization_mode="sync",
                     max_episode_steps=100), oracle_shield(env, cliff_fall), unsafe=cliff_fall)
    rng = np.random.default_rng(1)
    vector.reset(seed=1)
    vector_falls = episodes = 0
    for _ in range(max(1, args.steps // args.num_envs)):
        _, rewards, terminated, truncated, _ = vector.step(
            rng.integers(0, 4, args.num_envs))
        vector_falls += int((rewards <= -100).sum())
        episodes += int((terminated | truncated).sum())
    falls["vector_shielded"] = vector_falls
    print(f"{args.num_envs} sub-environments, {episodes} episodes ended: {vector_falls} falls")
    return falls


if __name__ == "__main__":
    main()
