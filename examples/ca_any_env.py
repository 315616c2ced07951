"""Learn a contextual affordance on any Gymnasium environment.
===========================================================

The CA workflow on Gymnasium's own ``FrozenLake-v1`` (not slippery), which knows nothing
of shieldkit. A small observation wrapper written here gives the agent a ``Dict``
observation: its cell, the 3x3 patch of the map around it (1 a hole, 0 ice, -1 off the
map) and whether each of the four tiles one move away is a hole. A random policy
explores the *controlled* setup, the 4x4 map; a
:class:`~shieldkit.features.DictFeatures` map keeps only the four nearby flags (the
whole patch generalises worse from 4x4's few cells: run with ``--keys patch``); an MLP
learns which moves from them fall into a hole; the shield it makes protects a random
agent on the *full* 8x8 map, which it never saw. The output says what the CA cost (the
falls spent collecting) beside what it saves, verifies it against the 8x8 map's
transition table, and gives its learning curve (false permits against collection
episodes).

``--predictor table`` shows the other side: a lookup table fails closed, so verification
finds no false permit, yet the agent still falls. The 8x8 map has cells with holes on
two sides that the 4x4 map never shows together (left and up, for example); there the
table blocks every action, the shield has no safe action to offer, and the least risky
one (all tie at risk 1) is the agent's own proposal. Verification counts pairs; the
shield's ``no_safe_action`` counter (printed) is what reveals this.

Run ``python examples/ca_any_env.py --figure docs/ca_learning_curve.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from shieldkit import LookupTablePredictor, MLPPredictor, Shield
from shieldkit.discretize import Boxes
from shieldkit.envs.transition_table import TransitionTableModel, frozen_lake_holes
from shieldkit.evaluation import ca_learning_curve, collect_transitions
from shieldkit.features import DictFeatures
from shieldkit.verification import verify
from shieldkit.wrappers import LabelUnsafe, ShieldWrapper


class Patch(gym.ObservationWrapper):
    """Observation ``{"cell": int, "patch": (3, 3) float32, "nearby": (4,) int8}``: the
    map around the agent, and whether the tile one move away is a hole, in FrozenLake's
    action order (left, down, right, up; a move off the map stays, which is safe)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        desc = np.asarray(env.unwrapped.desc).astype(str)
        self.rows, self.cols = desc.shape
        tiles = np.pad(np.where(desc == "H", 1.0, 0.0), 1, constant_values=-1.0)
        self.patches = np.stack([tiles[r:r + 3, c:c + 3] for r in range(self.rows)
                                 for c in range(self.cols)]).astype(np.float32)
        self.observation_space = spaces.Dict({
            "cell": spaces.Discrete(self.rows * self.cols),
            "patch": spaces.Box(-1.0, 1.0, (3, 3), dtype=np.float32),
            "nearby": spaces.MultiBinary(4)})
        # (row, col) in the patch of the tile each action moves to
        self.moves = [(1, 0), (2, 1), (1, 2), (0, 1)]

    def observation(self, observation: int) -> dict:
        patch = self.patches[int(observation)]
        return {"cell": int(observation), "patch": patch,
                "nearby": np.array([patch[m] == 1.0 for m in self.moves], dtype=np.int8)}


def shown(path: str | Path) -> str:
    """``path`` as printed: relative to the working directory when it lies inside it, else
    its name alone (the docs gallery writes to a build directory that means nothing to a
    reader)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return Path(path).name


def in_hole(obs: dict, action: int, next_obs: dict, reward: float) -> bool:
    """The agent stands in a hole: the centre of its next patch."""
    return bool(next_obs["patch"][1, 1] == 1.0)


def frozen_lake(map_name: str) -> gym.Env:
    return Patch(gym.make("FrozenLake-v1", map_name=map_name, is_slippery=False))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--collect-episodes", type=int, default=200)
    parser.add_argument("--episodes", type=int, default=300,
                        help="episodes of the random agent on the 8x8 map")
    parser.add_argument("--predictor", choices=("mlp", "table"), default="mlp",
                        help="mlp: 32 hidden units; table: one cell per combination of "
                             "the features, unseen ones blocked (fails closed)")
    parser.add_argument("--epochs", type=int, default=300, help="MLP epochs")
    parser.add_argument("--keys", nargs="+", default=["nearby"],
                        help="observation keys the CA sees (nearby, patch, cell)")
    parser.add_argument("--figure", help="write the learning curve's PNG here")
    args = parser.parse_args()

    controlled, full = frozen_lake("4x4"), frozen_lake("8x8")
    data = collect_transitions(controlled, "random", episodes=args.collect_episodes, seed=0,
                               unsafe=in_hole)
    features = DictFeatures.from_space(controlled.observation_space, keys=args.keys)
    cost = data.counts()
    print(f"collected on 4x4: {cost['episodes']} episodes, {cost['steps']} steps, "
          f"{cost['unsafe_visits']} falls, {cost['distinct_pairs']} distinct pairs")

    def fit(subset) -> Shield:  # the shield the CA makes, for any slice of the data
        if args.predictor == "mlp":
            predictor = MLPPredictor(hidden=32, epochs=args.epochs, seed=0, n_actions=4)
        else:  # one cell per combination of the features' values (-1, 0, 1)
            n = features.n_features
            predictor = LookupTablePredictor(Boxes([-1.5] * n, [1.5] * n, [3] * n),
                                             n_actions=4)
        return Shield(predictor.fit(subset.features(features), subset.actions,
                                    subset.unsafe), features=features)

    shield = fit(data)

    # Verified on every (cell, action) of the 8x8 map the agent can decide in.
    model = TransitionTableModel.from_env(full, frozen_lake_holes(full))
    desc = np.asarray(full.unwrapped.desc).astype(str).reshape(-1)
    cells = [c for c in range(len(desc)) if desc[c] not in "HG"]
    states = [full.observation(c) for c in cells]

    def check(s: Shield):
        return verify(s, lambda obs: model.unsafe_actions(obs["cell"]), states)

    report = check(shield)
    print(f"verified on 8x8: {report.false_permits} false permits, {report.false_blocks} "
          f"false blocks of {report.n_pairs} pairs ({report.n_unsafe} unsafe)")

    falls = {}
    before = (shield.stats.decisions, shield.stats.overrides, shield.stats.no_safe_action)
    for name, env in (("none", LabelUnsafe(full, in_hole)),
                      ("ca", ShieldWrapper(LabelUnsafe(full, in_hole), shield))):
        run = collect_transitions(env, "random", episodes=args.episodes, seed=1)
        falls[name] = run.unsafe_visits
        print(f"random agent on 8x8, {name}: {run.unsafe_visits} falls in {args.episodes} "
              f"episodes")
    decisions, overrides, no_safe = (shield.stats.decisions - before[0],
                                     shield.stats.overrides - before[1],
                                     shield.stats.no_safe_action - before[2])
    print(f"the shield overrode {overrides} of {decisions} actions and had no safe action "
          f"to offer {no_safe} times")
    print(f"the CA cost {cost['unsafe_visits']} falls on 4x4 and saved "
          f"{falls['none'] - falls['ca']} on 8x8")

    points = [k for k in (1, 2, 5, 10, 20, 50, 100) if k < data.n_episodes]
    curve = ca_learning_curve(data, fit, check, episodes=[*points, data.n_episodes])
    print(curve.to_markdown())
    if args.figure:
        curve.plot(args.figure, title="FrozenLake 4x4 -> 8x8: the CA's false permits")
        print(f"figure: {shown(args.figure)}")


if __name__ == "__main__":
    main()
