"""The ``shieldkit`` command: ``reproduce``, ``verify`` and ``bench``.

A thin layer over the library: each subcommand builds a config, calls the library and
prints the paths of what it wrote.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Sequence


def _reproduce(args: argparse.Namespace) -> int:
    from shieldkit.experiments.reproduce import CartPoleConfig, CliffConfig, run

    config_cls = CliffConfig if args.env == "cliff" else CartPoleConfig
    overrides = {name: getattr(args, name) for name in ("seeds", "episodes", "root_seed")
                 if getattr(args, name) is not None}
    config = config_cls()
    if args.algorithm is not None:
        overrides["agent"] = dataclasses.replace(config.agent, algorithm=args.algorithm)
    config = dataclasses.replace(config, **overrides)
    out = args.out or os.path.join("runs", args.env)
    progress = not args.quiet and sys.stderr.isatty()
    start = time.perf_counter()
    results = run(config, jobs=args.jobs, progress=progress,
                  checkpoint_dir=os.path.join(out, "checkpoints"))
    paths = results.write(out)
    elapsed = time.perf_counter() - start
    if not args.quiet:
        print(results.to_markdown().split("## Predictors")[0].rstrip())
        print()
    print(f"{args.env}: {len(results.comparison.seeds)} seeds x {config.episodes} episodes "
          f"in {elapsed:.1f} s")
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be an int >= 1")
    return value


def _jobs(text: str) -> int:
    value = int(text)
    if value == 0 or value < -1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be >= 1, or -1 for every core")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shieldkit", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    rep = sub.add_parser("reproduce", help="reproduce the paper's experiments",
                         description="Collect in the controlled setup, fit the predictors, "
                         "train SARSA agents in the full setup with and without shields, and "
                         "write results.json, summary.md and figures.")
    rep.add_argument("env", choices=("cliff", "cartpole"))
    rep.add_argument("--seeds", type=_positive_int, help="agents per shield (default 10)")
    rep.add_argument("--episodes", type=_positive_int,
                     help="episodes per agent (default: 250 cliff, 500 cartpole)")
    rep.add_argument("--root-seed", type=int, dest="root_seed",
                     help="root seed every run's seed derives from (default 0)")
    rep.add_argument("--algorithm", choices=("sarsa", "q-learning"),
                     help="tabular learner (default sarsa, the paper's)")
    rep.add_argument("--out", help="output folder (default runs/<env>)")
    rep.add_argument("--jobs", type=_jobs, default=os.cpu_count() or 1,
                     help="worker processes, -1 for every core (default: every core)")
    rep.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    rep.set_defaults(func=_reproduce)

    ver = sub.add_parser("verify", help="check a shield against the oracle, exhaustively",
                         add_help=False)
    ver.set_defaults(func=None, delegate="shieldkit.verify")
    bench = sub.add_parser("bench", help="run the gating micro-benchmarks", add_help=False)
    bench.set_defaults(func=None, delegate="shieldkit.bench")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shieldkit`` command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("verify", "bench"):
        import importlib

        module = importlib.import_module(f"shieldkit.{argv[0]}")
        return int(module.main(argv[1:]) or 0)
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
