"""``shieldkit reproduce cliff|cartpole|frozenlake|minigrid|specs``: the paper's
experiments, the FrozenLake formal-shield reproduction, the MiniGrid lava transfer and
the temporal specifications (shields on the product with an automaton), end to end.

The output folder holds one configuration (its ``run.json``): a rerun of the same one
resumes from the kept runs and says how many it reuses; another configuration is refused
in one line unless ``--fresh``. Ctrl-C ends in one line with the number of runs kept
and the command that resumes (exit status 130).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import shlex
import sys
import time
import warnings
from typing import Any

from shieldkit.cli._args import (
    EXIT_OK,
    Interrupted,
    Parser,
    fail,
    ignore_sigint,
    jobs,
    positive_int,
    seed,
)

PROG = "shieldkit reproduce"

#: The reproductions ``shieldkit reproduce`` runs.
ENVS = ("cliff", "cartpole", "frozenlake", "minigrid", "specs")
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
                    "larger maps with it, unchanged. specs: temporal specifications on "
                    "FrozenLake and Cliff Walking, shields on the product of the MDP with "
                    "the specification's automaton against the plain unsafe-set shield.")
    parser.add_argument("env", choices=ENVS)
    parser.add_argument("--seeds", type=positive_int,
                        help="agents per shield (default 10; minigrid: 5 per map)")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--episodes", type=positive_int,
                        help="episodes per agent (default: 250 cliff, 500 cartpole, 500 "
                             "frozenlake, 20 minigrid with the random or tabular learner, "
                             "500 specs)")
    budget.add_argument("--steps", type=positive_int,
                        help="minigrid: environment steps per agent instead of episodes "
                             f"(default {DEEP_STEPS} for the deep learners)")
    parser.add_argument("--root-seed", type=seed, dest="root_seed",
                        help="root seed every run's seed derives from, an int >= 0 "
                             "(default 0)")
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
                                      "--learner other than random: runs/minigrid-<learner>)."
                                      " It holds one configuration: a rerun of the same "
                                      "resumes from its finished runs, another is refused")
    parser.add_argument("--fresh", action="store_true",
                        help="discard the run --out holds (its checkpoints/, run.json, "
                             "results.json, summary.md and figures) and start anew")
    parser.add_argument("--jobs", type=jobs, default=os.cpu_count() or 1,
                        help="worker processes, -1 for every core (default: every core)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    parser.set_defaults(run=run)
    return parser


def _minigrid_only(args: argparse.Namespace) -> None:
    for flag, name in (("--learner", "learner"), ("--train-env", "train_env"),
                       ("--eval-env", "eval_env"), ("--steps", "steps")):
        if getattr(args, name) is not None:
            fail(PROG, f"argument {flag}: applies to minigrid only, not "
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
            fail(PROG, f"argument --algorithm: applies to the tabular "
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
        fail(PROG, str(exc))
    return config


def _config(args: argparse.Namespace) -> Any:
    """The configuration of the arguments (minigrid's checked before any work)."""
    if args.env == "minigrid":
        return _minigrid_config(args)
    _minigrid_only(args)
    from shieldkit.experiments import reproduce as experiments

    config_cls = {"cliff": experiments.CliffConfig, "cartpole": experiments.CartPoleConfig,
                  "frozenlake": experiments.FrozenLakeConfig,
                  "specs": experiments.SpecsConfig}[args.env]
    overrides = {name: getattr(args, name) for name in ("seeds", "episodes", "root_seed")
                 if getattr(args, name) is not None}
    config = config_cls()
    if args.algorithm is not None:
        overrides["agent"] = dataclasses.replace(config.agent, algorithm=args.algorithm)
    return dataclasses.replace(config, **overrides)


def _ignore_cancelled_tasks() -> None:
    """Hide joblib's warning that the tasks of an abandoned run were cancelled (the
    interrupt line says what was kept); joblib issues it when an interrupted run's
    generator is closed, which happens only when it is collected."""
    warnings.filterwarnings("ignore", message=r"\d+ tasks (have been|which were) ",
                            category=UserWarning, module=r"joblib\.")


def _resume_command(args: argparse.Namespace) -> str:
    """The command line as given, without ``--fresh`` (which would discard the runs)."""
    kept = [a for a in args.argv if not (a.startswith("--f") and "--fresh".startswith(a))]
    return "shieldkit " + shlex.join(kept)


def run(args: argparse.Namespace) -> int:
    from shieldkit.errors import InvalidInputError
    from shieldkit.experiments.reproduce import RunFolder, planned_runs
    from shieldkit.experiments.reproduce import run as run_experiment

    config = _config(args)
    folder_name = args.env
    if args.env == "minigrid" and args.learner not in (None, "random"):
        folder_name = f"minigrid-{args.learner}"  # one per learner: none overwrites another
    out = args.out or os.path.join("runs", folder_name)
    try:  # before any computation: a run must not end in a write error or mix two runs
        folder = RunFolder.open(out, args.env, config, fresh=args.fresh, name="--out",
                                hint="choose a new --out, or add --fresh to discard that run")
    except InvalidInputError as exc:
        fail(PROG, str(exc))
    total = planned_runs(config)
    reused = folder.kept()
    if reused:
        sys.stderr.write(f"resuming: {reused} of {total} runs reused from {out}\n")
    progress = not args.quiet and sys.stderr.isatty()
    start = time.perf_counter()
    from joblib import parallel_config

    interrupted = False
    with warnings.catch_warnings():
        _ignore_cancelled_tasks()
        try:
            # The worker processes ignore SIGINT (see ignore_sigint); the initializer is
            # a parameter of joblib's loky backend (its executor's).
            with parallel_config(backend="loky", initializer=ignore_sigint):
                results = run_experiment(config, jobs=args.jobs, progress=progress,
                                         checkpoint_dir=folder.checkpoints)
            paths = folder.write(results)
        except KeyboardInterrupt:
            interrupted = True
        if interrupted:  # out of the except block: the interrupted frames are released
            gc.collect()
    if interrupted:
        _ignore_cancelled_tasks()  # the process is about to exit: the filter stays
        raise Interrupted(f"{PROG}: interrupted: {folder.kept()} of {total} runs finished "
                          f"and kept in {folder.checkpoints}; resume with: "
                          f"{_resume_command(args)}")
    elapsed = time.perf_counter() - start
    if not args.quiet:
        cut = {"minigrid": "## The learned table",
               "specs": "## Guarantees"}.get(args.env, "## Predictors")
        print(results.to_markdown().split(cut)[0].rstrip())
        print()
    steps = getattr(config, "steps", None)
    budget = f"{steps} steps" if steps is not None else f"{config.episodes} episodes"
    print(f"{args.env}: {len(results.comparison.seeds)} seeds x {budget} in {elapsed:.1f} s")
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return EXIT_OK
