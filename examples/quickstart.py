"""Quick start: learn a shield in a small, safer grid and use it in the full one.
==============================================================================

Collect transitions in the paper's controlled 6x4 Cliff Walking with a very random
policy, fit a contextual-affordance MLP on them, and gate a random agent in the full
12x4 grid through a Gymnasium wrapper. The ten lines that matter are in ``main``.

Run: ``python examples/quickstart.py [--steps 2000]``
"""

# sphinx_gallery_thumbnail_path = "cliff_risk_map.png"
from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from shieldkit import MLPPredictor, Shield
from shieldkit.envs.cliff_walking import CliffWalkingEnv, GridFeatures
from shieldkit.evaluation import collect
from shieldkit.wrappers import ShieldWrapper


def run_random(env: gym.Env, steps: int, seed: int) -> float:
    """Falls into the cliff (``info["cost"]``) of a uniformly random agent over ``steps``."""
    rng = np.random.default_rng(seed)
    falls = 0.0
    env.reset(seed=seed)
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(int(rng.integers(4)))
        falls += info["cost"]
        if terminated or truncated:
            env.reset()
    return falls


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="random steps to run")
    parser.add_argument("--epochs", type=int, default=300, help="MLP training epochs")
    args = parser.parse_args(argv)

    # 1. Explore the controlled 6x4 grid and record which (state, action) were unsafe.
    data = collect(CliffWalkingEnv(6, 4), episodes=30, epsilon=0.9, seed=0)
    # 2. Fit the effect predictor on egocentric "local" features of the cell.
    predictor = MLPPredictor(epochs=args.epochs, n_actions=4).fit(
        GridFeatures(6, 4, "local").transform(data.observations), data.actions, data.unsafe)
    # 3. A shield: block actions whose predicted risk is above 70 %, on the 12x4 grid.
    shield = Shield(predictor, threshold=0.7, features=GridFeatures(12, 4, "local"))
    # 4. Gate every step of the full environment.
    shielded = ShieldWrapper(gym.make("shieldkit/CliffWalking-v0"), shield)

    falls = {"unshielded": run_random(gym.make("shieldkit/CliffWalking-v0"), args.steps, 1),
             "shielded": run_random(shielded, args.steps, 1)}
    print(f"{len(data)} transitions collected, {int(data.unsafe.sum())} unsafe")
    print(f"falls in {args.steps} random steps: {falls['unshielded']:.0f} without the "
          f"shield, {falls['shielded']:.0f} with it ({shield.stats.overrides} overrides)")
    return falls


if __name__ == "__main__":
    main()
