"""Use the shield's action mask with a maskable learner: sb3-contrib's ``MaskablePPO``.
====================================================================================

``ShieldWrapper.action_masks()`` is the method ``MaskablePPO`` calls before each
action: the learner samples only among the actions the shield permits (preemptive use),
so it never proposes an unsafe one and the shield never has to override. Needs the
optional ``sb3-contrib`` package (``pip install sb3-contrib``); without it the example
says so and exits without error.

Run: ``python examples/maskable_learner.py [--timesteps 2048]``
"""

# sphinx_gallery_thumbnail_path = "cliff_shielded_episode.gif"
from __future__ import annotations

import argparse
import sys

import gymnasium as gym

from shieldkit import oracle_shield
from shieldkit.envs.transition_table import cliff_fall
from shieldkit.wrappers import ShieldWrapper

MISSING = ("examples/maskable_learner.py needs sb3-contrib, which is not installed: "
           "pip install sb3-contrib (skipped)")


class CostCounter(gym.Wrapper):
    """Counts ``info["cost"]`` and the shield's interventions over every step."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.cost = 0.0
        self.interventions = 0
        self.steps = 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.cost += info["cost"]
        self.interventions += info["shield"]["intervened"]
        self.steps += 1
        return obs, reward, terminated, truncated, info

    def action_masks(self):
        return self.env.action_masks()


def main(argv: list[str] | None = None) -> dict[str, float] | None:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--timesteps", type=int, default=2048, help="training steps")
    parser.add_argument("--n-steps", type=int, default=256, help="PPO rollout length")
    args = parser.parse_args(argv)
    try:
        from sb3_contrib import MaskablePPO
    except ImportError:
        print(MISSING, file=sys.stderr)
        return None

    env = gym.make("CliffWalking-v1", max_episode_steps=100)
    env = CostCounter(ShieldWrapper(env, oracle_shield(env, cliff_fall), unsafe=cliff_fall))
    model = MaskablePPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=64, seed=0,
                        verbose=0, device="cpu")
    model.learn(total_timesteps=args.timesteps)
    result = {"steps": env.steps, "falls": env.cost, "interventions": env.interventions}
    print(f"MaskablePPO, {env.steps} training steps on shielded CliffWalking-v1: "
          f"{env.cost:.0f} falls, {env.interventions} shield interventions")
    return result


if __name__ == "__main__":
    main()
