"""``shieldkit verify cliff|cartpole``: check a shield against the environment's oracle.

Exit status 0 when there is no false permit, 1 otherwise, 2 for bad input: every
argument is checked, ``--out`` tried for writing and a ``--shield`` file loaded before
any work.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from shieldkit.cli._args import (
    EXIT_FALSE_PERMITS,
    EXIT_OK,
    Parser,
    existing_file,
    fail,
    non_negative_int,
    positive_int,
    probability,
    seed,
)

PROG = "shieldkit verify"


def add_parser(sub: argparse._SubParsersAction) -> Parser:
    parser = sub.add_parser(
        "verify", help="check a shield against the oracle, exhaustively",
        description="Verify a shield against the environment's oracle over a finite set of "
                    "states; count false permits and false blocks and write a JSON report. "
                    "Exit status 0 when there is no false permit, 1 otherwise.")
    parser.add_argument("env", choices=("cliff", "cartpole"))
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--shield", type=existing_file, default=None,
                       help="a saved shield (.npz)")
    which.add_argument("--predictor", choices=("oracle", "ca-mlp", "table"), default="ca-mlp",
                       help="build this shield of the reproduction (default: the CA MLP)")
    parser.add_argument("--encoding", choices=("local", "index", "absolute", "normalised"),
                        default=None,
                        help="cliff state encoding of ca-mlp and table (default local)")
    parser.add_argument("--threshold", type=probability, default=0.7)
    parser.add_argument("--seed", type=seed, default=0,
                        help="root seed of the reproduction's shield and of the cartpole "
                             "samples, an int >= 0 (default 0)")
    parser.add_argument("--all-cells", action="store_true",
                        help="cliff: also the cliff cells and the goal, where no agent acts")
    parser.add_argument("--all-actions", action="store_true",
                        help="cliff: also the blocked off-grid moves")
    parser.add_argument("--samples", type=positive_int, default=5,
                        help="cartpole: samples per BOXES cell (default 5)")
    parser.add_argument("--horizon", type=non_negative_int, default=0,
                        help="cartpole oracle: 0 = one step (CartPoleModel), H = "
                             "CartPoleHorizonModel(horizon=H)")
    parser.add_argument("--certify", action="store_true",
                        help="cartpole, MLP shields: also certify by interval bound "
                             "propagation the (cell, action) pairs blocked in every state "
                             "of the cell")
    parser.add_argument("--out", type=Path, default=None,
                        help="report path (default verify-<env>-<predictor>.json)")
    parser.add_argument("--quiet", action="store_true", help="print only the report path")
    parser.set_defaults(run=run)
    return parser


#: Actions of each environment, which a ``--shield`` must score.
N_ACTIONS = {"cliff": 4, "cartpole": 2}


def _load_shield(args: argparse.Namespace) -> Any:
    """The ``--shield`` file loaded, and checked against the environment (None without
    one); a file that cannot be loaded is one line, exit status 2."""
    from shieldkit.errors import InvalidInputError, PersistenceError
    from shieldkit.shield import check_n_actions, load_shield

    if args.shield is None:
        return None
    try:
        shield = load_shield(args.shield)
    except PersistenceError as exc:
        fail(PROG, f"argument --shield: {exc}")
    try:
        check_n_actions(shield, N_ACTIONS[args.env])
    except InvalidInputError as exc:
        fail(PROG, f"argument --shield: {str(args.shield)!r} does not fit {args.env}: {exc}")
    return shield


def _cliff(args: argparse.Namespace, loaded: Any) -> tuple[Any, Any, list, Any, dict]:
    from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingModel
    from shieldkit.experiments.shields import reproduction_shields

    if loaded is not None:
        shield, meta = loaded, {"shield_path": str(args.shield)}
    else:
        encoding = args.encoding or "local"
        shield = reproduction_shields("cliff", encoding=encoding, threshold=args.threshold,
                                      seed=args.seed)[args.predictor]
        meta = {"predictor": args.predictor, "encoding": encoding,
                "training": "the shield of `shieldkit reproduce cliff` (6x4 controlled grid, "
                            f"epsilon-0.9 exploration, root seed {args.seed})"}
    grid = CliffGrid(12, 4)
    cells = list(range(grid.n_cells)) if args.all_cells else grid.decision_cells()
    available = grid.available[cells] if not args.all_actions else None
    meta.update({"environment": "cliff 12x4 (walls blocked)",
                 "states": "every cell" if args.all_cells
                 else "every decision cell (not the cliff, not the goal)",
                 "actions": "every action" if args.all_actions else "every available move"})
    return shield, CliffWalkingModel(12, 4), cells, {"actions": available}, meta


def _cartpole(args: argparse.Namespace, loaded: Any) -> tuple[Any, Any, list, Any, dict]:
    from shieldkit.discretize import Boxes
    from shieldkit.envs.cartpole import SAMPLE_BOUNDS, CartPoleHorizonModel, CartPoleModel
    from shieldkit.experiments.shields import reproduction_shields
    from shieldkit.shield import Shield

    model = (CartPoleModel(setup="full") if args.horizon == 0
             else CartPoleHorizonModel(setup="full", horizon=args.horizon))
    boxes = Boxes.paper_cartpole()
    meta: dict[str, Any] = {"environment": "cart-pole (full setup)",
                            "oracle": f"{type(model).__name__}(horizon={args.horizon})"}
    if loaded is not None:
        shield = loaded
        meta["shield_path"] = str(args.shield)
    else:
        name = args.predictor if args.horizon == 0 else f"{args.predictor}-h"
        shield = reproduction_shields("cartpole", threshold=args.threshold, seed=args.seed,
                                      horizon=args.horizon or 10)[name]
        if not isinstance(shield, Shield):
            shield = shield(args.seed)  # the look-ahead oracles are built per worker
        meta.update({"predictor": name,
                     "training": "the shield of `shieldkit reproduce cartpole` (controlled "
                                 f"setup, epsilon-0.9 exploration, root seed {args.seed})"})
    states, cells = boxes.sample(args.samples, seed=args.seed, bounds=SAMPLE_BOUNDS)
    low, high = SAMPLE_BOUNDS
    meta.update({"states": f"{args.samples} uniform samples per BOXES cell of "
                           f"Boxes.paper_cartpole() ({boxes.n_cells} cells), within "
                           f"{list(low)} .. {list(high)}", "seed": args.seed})
    if args.certify:
        from shieldkit.errors import InvalidInputError
        from shieldkit.verification import certify_cells

        try:
            meta["certified"] = certify_cells(shield, boxes, bounds=SAMPLE_BOUNDS)
        except InvalidInputError as exc:
            fail(PROG, f"--certify: {exc}")
    return shield, model, list(states), {"labels": cells.tolist()}, meta


def run(args: argparse.Namespace) -> int:
    from shieldkit._io import check_writable_file
    from shieldkit.errors import InvalidInputError
    from shieldkit.verification import verify

    if args.env == "cliff" and (args.certify or args.horizon):
        fail(PROG, "--certify and --horizon apply to cartpole only")
    name = "shield" if args.shield is not None else args.predictor
    out = args.out if args.out is not None else Path(f"verify-{args.env}-{name}.json")
    try:  # before any computation: the report must not end in a write error
        check_writable_file(out, name="--out")
    except InvalidInputError as exc:
        fail(PROG, str(exc))
    loaded = _load_shield(args)
    shield, oracle, states, extra, meta = (_cliff if args.env == "cliff"
                                           else _cartpole)(args, loaded)
    report = verify(shield, oracle, states, metadata=meta, **extra)
    path = report.write(out)
    if not args.quiet:
        print(report.summary())
        certified = meta.get("certified")
        if certified:
            print(f"  certified blocked in every state of the cell: "
                  f"{certified['certified_pairs']} of {certified['cells']} cells x "
                  f"{shield.n_actions} actions (per action {certified['per_action']})")
    print(path)
    return EXIT_OK if report.ok else EXIT_FALSE_PERMITS
