"""``shieldkit reproduce cliff|cartpole|frozenlake|minigrid``: the paper's experiments,
the FrozenLake formal-shield reproduction and the MiniGrid lava transfer, end to end."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from typing import Any

from shieldkit.cli._args import Parser, any_int, fail, jobs, positive_int

#: The reproductions ``shieldkit reproduce`` runs.
ENVS = ("cliff", "cartpole", "frozenlake", "minigrid")
#: ``--learner`` choices (``shieldkit.learners.make_learner`` names).
MINIGRID_LEARNERS = ("random", "tabular", "dqn", "ppo", "a2c", "maskable-ppo")
#: The deep learners' defaults on minigrid: a step budget and one map.
DEEP_STEPS = 10_000
DEEP_EVAL_ENV = "MiniGrid-LavaGapS7-v0"


def add_parser(sub: argparse._SubParsersAction) -> Parser:
    parser = sub.add_parser(
        "reproduce", help="reproduce the paper's experiments",
        description="Collect in the controlled setup, fit the predictors, train SARSA agents "
                    "in the full setup with and without shields, and write results.json, "
                    "summary.md and a figure. minigrid: learn a contextual affordance in a "
                    "small lava map with a random walk and shield agents (--learner) in "
                    "larger maps with it, unchanged.")
    parser.add_argument("env", choices=ENVS)
    parser.add_argument("--seeds", type=positive_int,
                        help="agents per shield (default 10; minigrid: 5 per map)")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--episodes", type=positive_int,
                        help="episodes per agent (default: 250 cliff, 500 cartpole, 500 "
                             "frozenlake, 20 minigrid with the random or tabular learner)")
    budget.add_argument("--steps", type=positive_int,
                        help="minigrid: environment steps per agent instead of episodes "
                             f"(default {DEEP_STEPS} for the deep learners)")
    parser.add_argument("--root-seed", type=any_int, dest="root_seed",
                        help="root seed every run's seed derives from (default 0)")
    parser.add_argument("--algorithm", choices=("sarsa", "q-learning"),
                        help="tabular learner (default sarsa, the paper's)")
    minigrid = parser.add_argument_group("minigrid only")
    minigrid.add_argument("--learner", choices=MINIGRID_LEARNERS,
                          help="what is trained with and without the shield (default "
                               "random: the transfer table)")
    minigrid.add_argument("--train-env", dest="train_env", metavar="ID",
                          help="MiniGrid id the CA is learned in (default "
                               "MiniGrid-LavaGapS5-v0)")
    minigrid.add_argument("--eval-env", dest="eval_env", metavar="ID", action="append",
                          help="MiniGrid id to shield agents in; repeat for several (default: "
                               "every lava map for the random learner, "
                               f"{DEEP_EVAL_ENV} for the others)")
    parser.add_argument("--out", help="output folder (default runs/<env>; minigrid with a "
                                      "--learner other than random: runs/minigrid-<learner>)")
    parser.add_argument("--jobs", type=jobs, default=os.cpu_count() or 1,
                        help="worker processes, -1 for every core (default: every core)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    parser.set_defaults(run=run)
    return parser


def _minigrid_only(args: argparse.Namespace) -> None:
    for flag, name in (("--learner", "learner"), ("--train-env", "train_env"),
                       ("--eval-env", "eval_env"), ("--steps", "steps")):
        if getattr(args, name) is not None:
            fail("shieldkit reproduce", f"argument {flag}: applies to minigrid only, not "
                                        f"{args.env}")


def _minigrid_config(args: argparse.Namespace) -> Any:
    """The MiniGridConfig of the arguments, its map ids checked (before any work)."""
    from shieldkit.errors import InvalidInputError
    from shieldkit.experiments.minigrid import check_env_id, check_env_ids
    from shieldkit.experiments.minigrid_config import MiniGridConfig

    learner = args.learner or "random"
    deep = learner not in ("random", "tabular")
    overrides: dict[str, Any] = {"learner": learner}
    if args.algorithm is not None:
        if learner != "tabular":
            fail("shieldkit reproduce", f"argument --algorithm: applies to the tabular "
                                        f"learner only, not --learner {learner}")
        overrides["learner_params"] = {"algorithm": args.algorithm}
    if args.steps is not None:
        overrides.update(steps=args.steps, episodes=None)
    elif deep and args.episodes is None:
        overrides.update(steps=DEEP_STEPS, episodes=None)
    elif args.episodes is not None:
        overrides["episodes"] = args.episodes
    if args.train_env is not None:
        overrides["train_env"] = args.train_env
    if args.eval_env is not None:
        overrides["eval_envs"] = tuple(args.eval_env)
    elif deep:
        overrides["eval_envs"] = (DEEP_EVAL_ENV,)
    for name in ("seeds", "root_seed"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    try:
        for flag, ids in (("--train-env", [args.train_env]), ("--eval-env", args.eval_env)):
            for env_id in ids or ():
                if env_id is not None:
                    check_env_id(env_id, f"argument {flag}: ID")
        config = MiniGridConfig(**overrides)
        check_env_ids(config)
        from shieldkit.experiments.minigrid import build_learner

        build_learner(config)  # a missing Stable-Baselines3 is one line, before any work
    except (InvalidInputError, ImportError) as exc:
        fail("shieldkit reproduce", str(exc))
    return config


def run(args: argparse.Namespace) -> int:
    from shieldkit._io import check_writable_dir
    from shieldkit.errors import InvalidInputError

    config: Any = None  # one of the reproductions' configuration dataclasses
    if args.env != "minigrid":
        _minigrid_only(args)
    else:
        config = _minigrid_config(args)
    folder = args.env
    if args.env == "minigrid" and args.learner not in (None, "random"):
        folder = f"minigrid-{args.learner}"  # one per learner: none overwrites another
    out = args.out or os.path.join("runs", folder)
    try:  # before any computation: a run must not end in a write error
        check_writable_dir(out, name="--out")
        check_writable_dir(os.path.join(out, "checkpoints"), name="--out")
    except InvalidInputError as exc:
        fail("shieldkit reproduce", str(exc))
    from shieldkit.experiments.reproduce import CartPoleConfig, CliffConfig, FrozenLakeConfig
    from shieldkit.experiments.reproduce import run as run_experiment

    if config is None:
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
        cut = "## The learned table" if args.env == "minigrid" else "## Predictors"
        print(results.to_markdown().split(cut)[0].rstrip())
        print()
    steps = getattr(config, "steps", None)
    budget = f"{steps} steps" if steps is not None else f"{config.episodes} episodes"
    print(f"{args.env}: {len(results.comparison.seeds)} seeds x {budget} in {elapsed:.1f} s")
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0
