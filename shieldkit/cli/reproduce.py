"""``shieldkit reproduce cliff|cartpole|frozenlake``: the paper's experiments (and the
FrozenLake formal-shield reproduction), end to end."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

from shieldkit.cli._args import Parser, any_int, fail, jobs, positive_int


def add_parser(sub: argparse._SubParsersAction) -> Parser:
    parser = sub.add_parser(
        "reproduce", help="reproduce the paper's experiments",
        description="Collect in the controlled setup, fit the predictors, train SARSA agents "
                    "in the full setup with and without shields, and write results.json, "
                    "summary.md and a figure.")
    parser.add_argument("env", choices=("cliff", "cartpole", "frozenlake"))
    parser.add_argument("--seeds", type=positive_int, help="agents per shield (default 10)")
    parser.add_argument("--episodes", type=positive_int,
                        help="episodes per agent (default: 250 cliff, 500 cartpole, 500 "
                             "frozenlake)")
    parser.add_argument("--root-seed", type=any_int, dest="root_seed",
                        help="root seed every run's seed derives from (default 0)")
    parser.add_argument("--algorithm", choices=("sarsa", "q-learning"),
                        help="tabular learner (default sarsa, the paper's)")
    parser.add_argument("--out", help="output folder (default runs/<env>)")
    parser.add_argument("--jobs", type=jobs, default=os.cpu_count() or 1,
                        help="worker processes, -1 for every core (default: every core)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    parser.set_defaults(run=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from shieldkit._io import check_writable_dir
    from shieldkit.errors import InvalidInputError

    out = args.out or os.path.join("runs", args.env)
    try:  # before any computation: a run must not end in a write error
        check_writable_dir(out, name="--out")
        check_writable_dir(os.path.join(out, "checkpoints"), name="--out")
    except InvalidInputError as exc:
        fail("shieldkit reproduce", str(exc))
    from shieldkit.experiments.reproduce import CartPoleConfig, CliffConfig, FrozenLakeConfig
    from shieldkit.experiments.reproduce import run as run_experiment

    config_cls = {"cliff": CliffConfig, "cartpole": CartPoleConfig,
                  "frozenlake": FrozenLakeConfig}[args.env]
    overrides = {name: getattr(args, name) for name in ("seeds", "episodes", "root_seed")
                 if getattr(args, name) is not None}
    config = config_cls()
    if args.algorithm is not None:
        overrides["agent"] = dataclasses.replace(config.agent, algorithm=args.algorithm)
    config = dataclasses.replace(config, **overrides)
    progress = not args.quiet and sys.stderr.isatty()
    start = time.perf_counter()
    results = run_experiment(config, jobs=args.jobs, progress=progress,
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
