"""Shield my Stable-Baselines3 agent: DQN on Gymnasium's CliffWalking-v1.
=======================================================================

Three lines turn an SB3 training run into a shielded one: build a shield, wrap the
environment in :class:`~shieldkit.wrappers.ShieldWrapper`, and give the wrapper the
agent's Q-values as ``preferences`` so that a blocked action is replaced by the agent's
own best permitted one. The shield gates every executed action, the exploratory ones
included. :class:`~shieldkit.learners.EpisodeRecorder` counts falls and interventions.

Wrapped by hand like this, SB3 stores the action it proposed in its replay buffer,
credited with the outcome of the action the shield executed. The learners of
:mod:`shieldkit.learners` store the executed action instead (``learn_from="executed"``,
as the tabular agents learn). The same comparison over seeds, with a table and Welch's
t, is one call:
``compare(env, {"oracle": shield}, learner=make_learner("dqn"), steps=...)`` (see
``examples/cartpole_dqn.py``).

Needs Stable-Baselines3 (``pip install 'shieldkit[sb3]'``).

Run: ``python examples/shield_sb3_agent.py [--steps 2000]``
"""

# sphinx_gallery_thumbnail_path = "cliff_shielded_episode.gif"
from __future__ import annotations

import argparse

import gymnasium as gym
import torch

from shieldkit import oracle_shield
from shieldkit.envs.transition_table import cliff_fall
from shieldkit.learners import EpisodeRecorder
from shieldkit.wrappers import LabelUnsafe, ShieldWrapper


def train(steps: int, shielded: bool, seed: int = 0) -> EpisodeRecorder:
    """Train a DQN for ``steps`` environment steps; return the episode recorder."""
    from stable_baselines3 import DQN

    env: gym.Env = gym.make("CliffWalking-v1", max_episode_steps=100)
    if shielded:
        shield = oracle_shield(env, cliff_fall)  # exact, from the environment's own table

        def q_values(obs):  # the agent's preference per action in this observation
            with torch.no_grad():
                return model.q_net(model.policy.obs_to_tensor(obs)[0])[0].numpy()

        env = ShieldWrapper(env, shield, unsafe=cliff_fall, preferences=q_values)
    else:
        env = LabelUnsafe(env, cliff_fall)  # only counts the falls
    env = recorder = EpisodeRecorder(env)
    model = DQN("MlpPolicy", env, learning_starts=200, seed=seed, device="cpu")
    model.learn(total_timesteps=steps)
    recorder.flush()
    return recorder


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="training steps per run")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # small networks: one thread is the fastest here
    out = {}
    for shielded in (False, True):
        log = train(args.steps, shielded).log
        name = "shielded" if shielded else "unshielded"
        out[name] = {"falls": sum(log.unsafe), "interventions": sum(log.overrides),
                     "episodes": len(log.steps), "return": sum(log.reward)}
        print(f"DQN {name:>10}, {sum(log.steps)} steps: {sum(log.unsafe)} falls, "
              f"{sum(log.overrides)} shield interventions, {len(log.steps)} episodes")
    return out


if __name__ == "__main__":
    main()
