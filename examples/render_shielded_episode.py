"""Pictures of what a shield does: shielded episodes as GIFs, and risk maps.
=========================================================================

Two GIFs of one episode each, every step the shield overrode framed in red with a
caption such as ``blocked: down -> up``:

- Cliff Walking 12x4: an epsilon-greedy agent that cuts the corner (greedy: down as
  soon as it has left the start column, else right; epsilon 0.1: a random available
  move) behind the exact oracle shield, which turns each of its falls into its next
  preference;
- the cart-pole (full setup, pole free): a uniformly random agent behind the horizon
  oracle of the cart-pole reproduction (an action is blocked when the balancing backup
  controller cannot then keep ``|theta| <= 20`` degrees for 10 steps), or with
  ``--cartpole-shield ca-mlp-h`` the CA-MLP learned from those horizon labels.

And two risk maps, each a learned shield of the reproductions beside the oracle: the
Cliff Walking CA-MLP's blocked moves on the 12x4 grid, and the cart-pole CA-MLP-h's
blocked region over the (theta, theta_dot) plane per action.

Run: ``python examples/render_shielded_episode.py [--out-dir docs] [--seed 0]``
(the files go to a temporary directory when ``--out-dir`` is not given; ``--no-maps``
skips the risk maps, which fit the learned shields first, about 10 s).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cartpole import BalanceController, CartPoleEnv, CartPoleHorizonModel
from shieldkit.envs.cliff_walking import DOWN, LEFT, RIGHT, UP, CliffWalkingEnv
from shieldkit.evaluation.risk_maps import plot_cartpole_risk_map, plot_cliff_risk_map
from shieldkit.evaluation.video import EpisodeRecording, record_episode
from shieldkit.experiments.reproduce import (
    CartPoleConfig,
    CliffConfig,
    cartpole_data,
    cartpole_shields,
    cliff_data,
    cliff_shields,
)
from shieldkit.features import Identity
from shieldkit.wrappers import ShieldWrapper


def shown(path: str | Path) -> str:
    """``path`` as printed: relative to the working directory when it lies inside it, else
    its name alone (the docs gallery writes to a build directory that means nothing to a
    reader)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return Path(path).name


def cliff_oracle(env: CliffWalkingEnv) -> Shield:
    """The exact shield of the Cliff Walking reproduction (its ``oracle``)."""
    return Shield(OraclePredictor(env.model()), features=env.features("index"))


class CornerCutter:
    """An epsilon-greedy agent that heads for the goal diagonally.

    Its preferences (a Q row, highest first): down once it has left the start column,
    then right, up, left; with probability ``epsilon`` it takes a random available move.
    Along the cliff's edge its greedy move falls: the shield blocks it and its "best"
    fallback executes the agent's most preferred permitted move instead (right).
    """

    def __init__(self, width: int, epsilon: float, seed: int) -> None:
        self.width = width
        self.epsilon = epsilon
        self.rng = np.random.default_rng(seed)

    def preferences(self, observation: int) -> np.ndarray:
        prefs = np.zeros(4)
        prefs[[UP, RIGHT, LEFT]] = 0.0, 1.5, -1.0
        prefs[DOWN] = 2.0 if observation % self.width >= 1 else 0.5
        return prefs

    def __call__(self, observation: int, info: dict[str, Any]) -> int:
        available = np.flatnonzero(info["action_mask"])
        if self.rng.random() < self.epsilon:
            return int(self.rng.choice(available))
        prefs = self.preferences(observation)
        return int(available[np.argmax(prefs[available])])


def cliff_gif(path: Path, *, seed: int, max_steps: int, epsilon: float) -> EpisodeRecording:
    env = CliffWalkingEnv(12, 4, render_mode="rgb_array")
    agent = CornerCutter(env.grid.width, epsilon, seed)
    shielded = ShieldWrapper(env, cliff_oracle(env), preferences=agent.preferences)
    return record_episode(shielded, agent, path=path, seed=seed, max_steps=max_steps,
                          scale=2 / 3)


def cartpole_oracle_h(horizon: int = 10, gain: float = 0.5) -> Shield:
    """The reproduction's ``oracle-h`` (CartPoleConfig's horizon and backup gain)."""
    model = CartPoleHorizonModel(None, "full", horizon, BalanceController(gain))
    return Shield(OraclePredictor(model), 0.7, "best", Identity(4))


def cartpole_gif(path: Path, shield: Shield, *, seed: int, max_steps: int
                 ) -> EpisodeRecording:
    rng = np.random.default_rng(seed)
    shielded = ShieldWrapper(CartPoleEnv("full", render_mode="rgb_array"), shield)
    return record_episode(shielded, lambda obs, info: int(rng.integers(2)), path=path,
                          seed=seed, max_steps=max_steps, fps=25, scale=0.5)


def learned_shields(epochs: int | None, collect_episodes: int | None
                    ) -> tuple[dict[str, Shield], dict[str, Any]]:
    """The reproductions' learned and oracle shields (default configurations unless
    ``epochs``/``collect_episodes`` are given)."""
    overrides: dict[str, Any] = {}
    if epochs is not None:
        overrides["epochs"] = epochs
    if collect_episodes is not None:
        overrides["collect_episodes"] = collect_episodes
    cliff = CliffConfig(other_encodings=(), **overrides)
    cart = CartPoleConfig(**overrides)
    return cliff_shields(cliff, cliff_data(cliff))[0], cartpole_shields(cart,
                                                                       cartpole_data(cart))[0]


def main(argv: list[str] | None = None) -> dict[str, Path]:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--out-dir", type=Path, default=None, help="where the files go")
    parser.add_argument("--seed", type=int, default=0, help="episode and agent seed")
    parser.add_argument("--max-steps", type=int, default=100, help="steps per episode")
    parser.add_argument("--epsilon", type=float, default=0.1, help="Cliff agent's epsilon")
    parser.add_argument("--cartpole-shield", choices=("oracle-h", "ca-mlp-h"),
                        default="oracle-h", help="the cart-pole GIF's shield")
    parser.add_argument("--no-maps", action="store_true", help="skip the risk maps")
    parser.add_argument("--map-resolution", type=int, default=121,
                        help="cart-pole risk map: grid points along theta (theta_dot: 2/3)")
    parser.add_argument("--epochs", type=int, default=None,
                        help="MLP epochs of the learned shields (default: the reproductions')")
    parser.add_argument("--collect-episodes", type=int, default=None,
                        help="controlled-setup episodes the learned shields learn from")
    args = parser.parse_args(argv)
    out = args.out_dir
    if out is None:
        out = Path(tempfile.mkdtemp(prefix="shieldkit-"))
        print(f"--out-dir not given: the pictures go to the temporary directory {out}")
    written: dict[str, Path] = {}

    need_learned = not args.no_maps or args.cartpole_shield == "ca-mlp-h"
    cliff, cart = learned_shields(args.epochs, args.collect_episodes) if need_learned else (
        {}, {})

    rec = cliff_gif(out / "cliff_shielded_episode.gif", seed=args.seed,
                    max_steps=args.max_steps, epsilon=args.epsilon)
    written["cliff_gif"] = rec.path  # type: ignore[assignment]
    print(f"Cliff Walking: {len(rec.proposed)} steps, {rec.n_overridden} overridden, "
          f"{int(rec.unsafe.sum())} falls -> {shown(rec.path)}")

    shield = cart["ca-mlp-h"] if args.cartpole_shield == "ca-mlp-h" else cartpole_oracle_h()
    rec = cartpole_gif(out / "cartpole_shielded_episode.gif", shield, seed=args.seed,
                       max_steps=args.max_steps)
    written["cartpole_gif"] = rec.path  # type: ignore[assignment]
    print(f"cart-pole ({args.cartpole_shield}): {len(rec.proposed)} steps, "
          f"{rec.n_overridden} overridden, {int(rec.unsafe.sum())} unsafe -> {shown(rec.path)}")

    if not args.no_maps:
        grid = CliffWalkingEnv(12, 4).grid
        path = out / "cliff_risk_map.png"
        plot_cliff_risk_map({"ca-mlp (learned on 6x4)": cliff["ca-mlp"],
                             "oracle": cliff["oracle"]}, grid, path, reference="oracle")
        written["cliff_map"] = path
        print(f"Cliff Walking risk map -> {shown(path)}")
        path = out / "cartpole_risk_map.png"
        plot_cartpole_risk_map({"ca-mlp-h (learned)": cart["ca-mlp-h"],
                                "oracle-h": cart["oracle-h"](args.seed)}, path,
                               resolution=(args.map_resolution,
                                           max(2, args.map_resolution * 2 // 3)))
        written["cartpole_map"] = path
        print(f"cart-pole risk map -> {shown(path)}")
    return written


if __name__ == "__main__":
    main()
