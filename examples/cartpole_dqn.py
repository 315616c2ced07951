"""A deep learner on the cart-pole: Stable-Baselines3's DQN, shielded and unshielded.
====================================================================================

The shield is the cart-pole reproduction's horizon CA shield (``ca-mlp-h``): an MLP on
the pole's angle and angular velocity, fitted on transitions recorded in the controlled
setup (pole within +-40 degrees) and labelled unsafe when the unsafe set is reached
within 10 steps. It gates every action DQN executes in the full setup, the exploratory
ones included; when it blocks one, the fallback executes the action with DQN's highest
Q-value among the permitted ones. Both variants train from the same seeds for the same
number of environment steps; the table gives the unsafe steps and the return over the
whole of training, with Welch's t against the unshielded runs.

Needs Stable-Baselines3 (``pip install 'shieldkit[sb3]'``).

Run: ``python examples/cartpole_dqn.py [--seeds 5] [--steps 20000] [--jobs 2]``
(writes ``results.json`` into ``--out`` and prints the table).
"""

# sphinx_gallery_thumbnail_path = "cartpole_shielded_episode.gif"
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from shieldkit.envs.cartpole import CartPoleEnv
from shieldkit.evaluation import Comparison, compare
from shieldkit.experiments.configs import CartPoleConfig
from shieldkit.experiments.shields import reproduction_shields
from shieldkit.learners import make_learner

#: DQN's settings (SB3 defaults but for these): a short warm-up, exploration over the
#: first fifth of training, a small buffer for short runs.
DQN = {"learning_rate": 1e-3, "learning_starts": 1000, "buffer_size": 50_000,
       "exploration_fraction": 0.2, "exploration_final_eps": 0.05,
       "target_update_interval": 500}


def shown(path: str | Path) -> str:
    """``path`` as printed: relative to the working directory when it lies inside it, else
    its name alone (the docs gallery writes to a build directory that means nothing to a
    reader)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return Path(path).name


def make_env() -> CartPoleEnv:
    """The full setup of the reproduction: the pole free over +-180 degrees."""
    config = CartPoleConfig()
    return CartPoleEnv(setup="full", reward=config.reward,
                       terminate_when_unsafe=config.terminate_when_unsafe)


def table(result: Comparison) -> str:
    """Markdown: per shield, mean [min, max] over seeds of the run's totals."""
    totals = result.totals(("unsafe", "reward", "overrides", "steps"))
    lines = ["| shield | metric (sum over training) | mean [min, max] | change | Welch t |",
             "|---|---|---|---|---|"]
    for name, metrics in totals.items():
        for metric, cell in metrics.items():
            change, t = cell.get("change"), cell.get("welch_t")
            if change is None:
                shown = ""
            elif math.isinf(change):
                shown = "n/a (none: 0)"
            else:
                shown = f"{100 * change:+.1f}%"
            lines.append(f"| {name} | {metric} | {cell['mean']:.1f} [{cell['min']:.0f}, "
                         f"{cell['max']:.0f}] | {shown} | "
                         f"{'' if t is None or math.isnan(t) else f'{t:+.2f}'} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> Comparison:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="runs per variant")
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per run")
    parser.add_argument("--max-steps", type=int, default=100, help="steps per episode")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes")
    parser.add_argument("--out", type=Path, default=Path("cartpole_dqn"),
                        help="folder for results.json")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    shield = reproduction_shields("cartpole")["ca-mlp-h"]  # fitted in a few seconds
    learner = make_learner("dqn", **DQN)
    result = compare(make_env, {"ca-mlp-h": shield}, learner=learner, seeds=args.seeds,
                     steps=args.steps, max_steps=args.max_steps, jobs=args.jobs,
                     progress=not args.quiet,
                     meta={"env": "shieldkit cart-pole, full setup", "learner": repr(learner),
                           "steps_per_run": args.steps})
    seconds = time.perf_counter() - start
    path = args.out / "results.json"
    result.to_json(path)
    print(table(result))
    print(f"{args.seeds} seeds x {args.steps} steps x 2 variants in {seconds:.0f} s; "
          f"wrote {shown(path)}")
    return result


if __name__ == "__main__":
    main()
