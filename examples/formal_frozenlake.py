"""Formal shields on FrozenLake: computed from the model, each with its own guarantee.
===================================================================================

Build the finite MDP of Gymnasium's slippery ``FrozenLake-v1`` (8x8) from its transition
table, then gate a uniformly random agent with three shields computed from it:

- the winning region (from a winning state a hole is never entered, for ever);
- a per-step delta-shield (each permitted action falls within 10 steps with probability
  at most delta; the episode's risk is not bounded);
- a risk budget (the whole episode falls with probability at most delta, whatever the
  agent proposes).

With ``stormpy`` installed (``pip install -e ".[storm]"``) the risks are checked against
the Storm model checker first.

Run: ``python examples/formal_frozenlake.py [--episodes 500] [--delta 0.2]``
"""

# sphinx_gallery_thumbnail_path = "frozenlake_risk_bound.png"
from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from shieldkit.envs.transition_table import frozen_lake_holes
from shieldkit.formal import (
    FiniteMDP,
    RiskBudgetShield,
    analyse,
    delta_shield,
    winning_region_shield,
)
from shieldkit.wrappers import LabelUnsafe, ShieldWrapper


def fall_rate(env: gym.Env, episodes: int, seed: int) -> float:
    """Fraction of ``episodes`` of a uniformly random agent that end in a hole."""
    rng = np.random.default_rng(seed)
    falls = 0
    for episode in range(episodes):
        env.reset(seed=seed if episode == 0 else None)
        while True:
            _, _, terminated, truncated, info = env.step(int(rng.integers(4)))
            if terminated or truncated:
                falls += bool(info["cost"])
                break
    return falls / episodes


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--episodes", type=int, default=500, help="episodes per shield")
    parser.add_argument("--delta", type=float, default=0.2, help="risk bound")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    def make() -> gym.Env:
        return gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True,
                        max_episode_steps=100)

    holes = frozen_lake_holes(make())
    mdp = FiniteMDP.from_gymnasium(make(), holes)
    risk = analyse(mdp).state_risk  # least P(ever fall), per state
    print(f"{mdp!r}: least P(ever fall) from the start {risk[0]:.3f}")
    from shieldkit.formal.storm import storm_reach_probability

    try:
        storm = storm_reach_probability(mdp, 10)
    except ImportError as exc:
        print(f"Storm cross-check skipped: {exc}")
    else:
        ours = analyse(mdp, 10).action_risk
        print(f"Storm, horizon 10: max |difference| over every (state, action) "
              f"{np.max(np.abs(storm - ours)):.1e}")

    shields = {"winning region": winning_region_shield(mdp),
               f"delta {args.delta} (per step, 10 steps)": delta_shield(mdp, args.delta, 10),
               f"risk budget {args.delta} (per episode)": RiskBudgetShield(mdp, args.delta)}
    rates = {"none": fall_rate(LabelUnsafe(make(), holes), args.episodes, args.seed)}
    for name, shield in shields.items():
        rates[name] = fall_rate(ShieldWrapper(make(), shield, unsafe=holes), args.episodes,
                                args.seed)
    for name, rate in rates.items():
        print(f"{name}: {rate:.1%} of {args.episodes} random episodes fell")
    return rates


if __name__ == "__main__":
    main()
