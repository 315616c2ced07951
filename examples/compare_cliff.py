"""Compare four shields on Cliff Walking and plot their learning curves.
=====================================================================

The shields (the paper's CA-MLP on local features, the same MLP on absolute (row,
column) features, a lookup table and the exact oracle) are fitted on transitions from
the controlled 6x4 grid and compared with unshielded SARSA agents on the full 12x4
grid, on the same seeds. Prints the comparison table and writes a PNG figure.

Run: ``python examples/compare_cliff.py [--seeds 3] [--episodes 60] [--out cliff.png]``
(the figure goes to a temporary directory when ``--out`` is not given).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from shieldkit.envs.cliff_walking import CliffWalkingEnv
from shieldkit.evaluation import Comparison, collect, compare
from shieldkit.experiments.reproduce import CliffConfig, cliff_shields


def make_full_env() -> CliffWalkingEnv:
    return CliffWalkingEnv(12, 4)


def shown(path: str | Path) -> str:
    """``path`` as printed: relative to the working directory when it lies inside it, else
    its name alone (the docs gallery writes to a build directory that means nothing to a
    reader)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return Path(path).name


def main(argv: list[str] | None = None) -> Comparison:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--seeds", type=int, default=3, help="agents per shield")
    parser.add_argument("--episodes", type=int, default=60, help="episodes per agent")
    parser.add_argument("--max-steps", type=int, default=100, help="steps per episode")
    parser.add_argument("--epochs", type=int, default=500, help="MLP training epochs")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (-1: all)")
    parser.add_argument("--out", type=Path, default=None, help="PNG path of the figure")
    args = parser.parse_args(argv)

    config = CliffConfig(other_encodings=("absolute",), epochs=args.epochs)
    data = collect(CliffWalkingEnv(6, 4), episodes=config.collect_episodes,
                   epsilon=config.collect_epsilon, seed=0, max_steps=args.max_steps)
    shields, quality = cliff_shields(config, data)  # ca-mlp, ca-mlp-absolute, table, oracle
    comparison = compare(make_full_env, shields, seeds=args.seeds, episodes=args.episodes,
                         max_steps=args.max_steps, jobs=args.jobs, progress=False)
    print(comparison.to_markdown(metrics=("reward", "unsafe", "overrides")))
    for name, q in quality.items():
        print(f"{name}: recall {q['recall']:.2f}, precision {q['precision']:.2f} of "
              f"'blocked' against the oracle on the 12x4 grid")
    out = args.out
    if out is None:
        out = Path(tempfile.mkdtemp(prefix="shieldkit-")) / "compare_cliff.png"
        print(f"--out not given: the figure goes to the temporary directory {out.parent}")
    comparison.plot(out, window=max(1, min(10, args.episodes // 5)),
                    title=f"Cliff Walking 12x4, {args.seeds} agents per shield")
    print(f"figure: {shown(out)}")
    return comparison


if __name__ == "__main__":
    main()
