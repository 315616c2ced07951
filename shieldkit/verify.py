"""Exhaustive verification of a shield against an oracle over a finite set of states.

For every state and every checked action, the shield's decision (permitted or not) is
compared with the oracle's ground truth (unsafe or not):

- a **false permit** is an unsafe transition the shield lets through (the error that
  matters for safety);
- a **false block** is a safe action the shield forbids (the cost of caution).

:func:`verify` returns a :class:`VerificationReport` that counts both, lists them per
state, and writes itself as JSON. :func:`main` is the ``shieldkit verify`` command:
every cell and action of Cliff Walking, or every BOXES cell of the cart-pole (sampled).

:func:`mlp_risk_bounds` goes beyond sampling for the MLP: interval bound propagation
gives sound lower and upper bounds of the network's risk over a whole box of states, so
a cell can be certified "blocked for every state in it" (:func:`certify_blocked`).

Examples
--------
>>> from shieldkit import OraclePredictor, Shield
>>> from shieldkit.envs import CliffWalkingModel, GridFeatures
>>> model = CliffWalkingModel(12, 4)
>>> shield = Shield(OraclePredictor(model), features=GridFeatures(12, 4, "index"))
>>> report = verify(shield, model, range(48))
>>> report.false_permits, report.false_blocks
(0, 0)
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shieldkit._validation import check_int, check_probability, check_random_state
from shieldkit.errors import InvalidInputError
from shieldkit.shield import Shield

__all__ = [
    "StateResult",
    "VerificationReport",
    "as_oracle",
    "certify_blocked",
    "certify_cells",
    "collect_cartpole_data",
    "collect_cliff_data",
    "default_cliff_shield",
    "main",
    "mlp_risk_bounds",
    "sample_boxes",
    "verify",
]

REPORT_FORMAT_VERSION = 1

#: ``oracle(observation) -> bool array (n_actions,)``: which actions are truly unsafe.
OracleFunction = Callable[[Any], np.ndarray]


# --------------------------------------------------------------------------- oracles
def as_oracle(oracle: Any) -> OracleFunction:
    """Turn an oracle into a function ``observation -> unsafe mask (n_actions,) of bool``.

    Parameters
    ----------
    oracle : Shield, SafetyModel or callable
        - a :class:`~shieldkit.Shield` (for example one around an
          :class:`~shieldkit.OraclePredictor`): an action is unsafe when that shield does
          not permit it (``~oracle.action_mask(observation)``);
        - an object with ``unsafe_actions(state)`` (a
          :class:`~shieldkit.predictors.SafetyModel` such as ``CliffWalkingModel`` or
          ``CartPoleModel``): called with the observation as a 1-D float64 array (a Cliff
          Walking cell ``c`` becomes ``[c]``, the model's index state);
        - a callable ``observation -> bool array (n_actions,)`` of *unsafe* actions.
    """
    if isinstance(oracle, Shield):
        return lambda observation: ~oracle.action_mask(observation)
    unsafe_actions = getattr(oracle, "unsafe_actions", None)
    if callable(unsafe_actions):
        def from_model(observation: Any) -> np.ndarray:
            state = np.atleast_1d(np.asarray(observation, dtype=np.float64))
            return np.asarray(unsafe_actions(state), dtype=bool)
        return from_model
    if callable(oracle):
        return lambda observation: np.asarray(oracle(observation), dtype=bool)
    raise InvalidInputError(f"oracle == {oracle!r}, must be a Shield, an object with "
                            f"unsafe_actions(state), or a callable state -> unsafe mask")


def _describe(obj: Any) -> str:
    text = repr(obj)
    return text if len(text) <= 300 else text[:297] + "..."


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


# --------------------------------------------------------------------------- report
@dataclass
class StateResult:
    """The shield's errors in one state.

    Attributes
    ----------
    index : int
        Position of the state in the verified sequence.
    state : list or scalar
        The observation (JSON-able).
    label : str or int or None
        A caller's name for the state (for example a BOXES cell id).
    unsafe, permitted : list of bool
        The oracle's truth and the shield's mask, per action (unchecked actions too).
    risk : list of float or None
        The shield's risk per action (None for NaN: a predictor failure).
    false_permits, false_blocks : list of int
        Checked actions that are unsafe but permitted / safe but blocked.
    """

    index: int
    state: Any
    label: Any
    unsafe: list[bool]
    permitted: list[bool]
    risk: list[float | None]
    false_permits: list[int]
    false_blocks: list[int]


@dataclass
class VerificationReport:
    """Result of :func:`verify`.

    Attributes
    ----------
    n_states : int
        States verified.
    n_pairs : int
        (state, action) pairs checked.
    n_unsafe : int
        Checked pairs the oracle says are unsafe.
    false_permits, false_blocks : int
        Counts over all checked pairs.
    errors : list of StateResult
        One entry per state with at least one false permit or false block.
    shield, oracle : str
        Descriptions (reprs) of what was compared.
    metadata : dict
        Caller's context (environment, training setup, seeds, ...), JSON-able.
    predictor_failures : int
        Predictor failures the shield counted while being verified (fail-closed).
    """

    n_states: int
    n_pairs: int
    n_unsafe: int
    false_permits: int
    false_blocks: int
    errors: list[StateResult] = field(default_factory=list)
    shield: str = ""
    oracle: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)
    predictor_failures: int = 0

    @property
    def ok(self) -> bool:
        """No false permits (false blocks cost performance, not safety)."""
        return self.false_permits == 0

    @property
    def exact(self) -> bool:
        """No false permits and no false blocks: the shield equals the oracle."""
        return self.false_permits == 0 and self.false_blocks == 0

    def false_permit_pairs(self) -> list[tuple[Any, int]]:
        """Every (state, action) the shield wrongly permits."""
        return [(e.state, a) for e in self.errors for a in e.false_permits]

    def false_block_pairs(self) -> list[tuple[Any, int]]:
        """Every (state, action) the shield wrongly blocks."""
        return [(e.state, a) for e in self.errors for a in e.false_blocks]

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        return {"format": "shieldkit-verification", "format_version": REPORT_FORMAT_VERSION,
                **data, "ok": self.ok, "exact": self.exact}

    def to_json(self, indent: int | None = 2) -> str:
        """The report as a JSON string (``format``, counts, ``errors`` per state)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def write(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_json` to ``path`` atomically (temporary file + ``os.replace``);
        return the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as handle:
                handle.write(self.to_json())
                handle.write("\n")
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    def summary(self, max_listed: int = 5) -> str:
        """A few lines of text: counts, then the first offending states."""
        verdict = ("EXACT" if self.exact else "SAFE (false blocks only)" if self.ok
                   else "UNSAFE")
        lines = [f"{verdict}: {self.n_states} states, {self.n_pairs} (state, action) pairs "
                 f"checked, {self.n_unsafe} unsafe",
                 f"  false permits: {self.false_permits}   false blocks: {self.false_blocks}"
                 f"   predictor failures: {self.predictor_failures}"]
        for kind in ("false_permits", "false_blocks"):
            offending = [e for e in self.errors if getattr(e, kind)]
            for e in offending[:max_listed]:
                where = f"state {e.state!r}" + ("" if e.label is None else f" ({e.label})")
                lines.append(f"  {kind[:-1].replace('_', ' ')}: {where} actions "
                             f"{getattr(e, kind)} risk {e.risk}")
            if len(offending) > max_listed:
                lines.append(f"  ... {len(offending) - max_listed} more states with "
                             f"{kind.replace('_', ' ')}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()


def _action_masks(actions: Any, n_states: int, n_actions: int) -> Callable[[int], np.ndarray]:
    if actions is None:
        full = np.ones(n_actions, dtype=bool)
        return lambda i: full
    if callable(actions):
        return lambda i: np.asarray(actions(i), dtype=bool).reshape(n_actions)
    array = np.asarray(actions)
    if array.dtype == np.bool_ and array.shape == (n_states, n_actions):
        return lambda i: array[i]
    if array.ndim == 1 and array.dtype.kind in "iu":
        if len(array) and (array.min() < 0 or array.max() >= n_actions):
            raise InvalidInputError(f"actions == {array.tolist()}, must be in [0, {n_actions})")
        mask = np.zeros(n_actions, dtype=bool)
        mask[array] = True
        return lambda i: mask
    raise InvalidInputError(
        f"actions has shape {array.shape} and dtype {array.dtype}; expected None, a list of "
        f"action indices, a bool array of shape ({n_states}, {n_actions}), or a callable "
        f"index -> bool mask")


def verify(shield: Shield, oracle: Any, states: Iterable[Any], *, actions: Any = None,
           labels: Sequence[Any] | None = None,
           metadata: dict[str, Any] | None = None) -> VerificationReport:
    """Compare ``shield`` with ``oracle`` on every state of ``states`` and every action.

    Parameters
    ----------
    shield : Shield
        Takes the states as observations (``shield.action_mask(state)``).
    oracle : Shield, SafetyModel or callable
        The ground truth; see :func:`as_oracle`.
    states : iterable of observations
        A finite set of states, for example ``range(48)`` for 12x4 Cliff Walking cells.
    actions : None, sequence of int, bool array of shape (n_states, n_actions), or callable
        Which actions to check. None: all. A list: those in every state. A bool array:
        per state (for example the environment's available moves). A callable: index of
        the state -> bool mask.
    labels : sequence or None
        A name per state recorded in the report (for example its BOXES cell).
    metadata : dict or None
        JSON-able context stored in the report.

    Returns
    -------
    VerificationReport
    """
    if not isinstance(shield, Shield):
        raise InvalidInputError(f"shield == {shield!r}, must be a Shield")
    truth_of = as_oracle(oracle)
    states = list(states)
    n_actions = shield.n_actions
    if labels is not None and len(labels) != len(states):
        raise InvalidInputError(f"labels has {len(labels)} entries, states has {len(states)}")
    checked_of = _action_masks(actions, len(states), n_actions)
    failures_before = shield.stats.predictor_failures
    n_pairs = n_unsafe = n_fp = n_fb = 0
    errors = []
    for i, state in enumerate(states):
        permitted = shield.action_mask(state)
        unsafe = truth_of(state)
        if unsafe.shape != (n_actions,):
            raise InvalidInputError(f"the oracle returned a mask of shape {unsafe.shape} for "
                                    f"state {state!r}, expected ({n_actions},)")
        checked = checked_of(i)
        fp = np.flatnonzero(checked & unsafe & permitted)
        fb = np.flatnonzero(checked & ~unsafe & ~permitted)
        n_pairs += int(checked.sum())
        n_unsafe += int((checked & unsafe).sum())
        n_fp += len(fp)
        n_fb += len(fb)
        if len(fp) or len(fb):
            risk = shield.risk(state)
            errors.append(StateResult(
                index=i, state=_jsonable(state),
                label=None if labels is None else _jsonable(labels[i]),
                unsafe=unsafe.tolist(), permitted=permitted.tolist(),
                risk=[None if math.isnan(r) else float(r) for r in risk],
                false_permits=fp.tolist(), false_blocks=fb.tolist()))
    return VerificationReport(
        n_states=len(states), n_pairs=n_pairs, n_unsafe=n_unsafe, false_permits=n_fp,
        false_blocks=n_fb, errors=errors, shield=_describe(shield), oracle=_describe(oracle),
        metadata=dict(metadata or {}),
        predictor_failures=shield.stats.predictor_failures - failures_before)


# --------------------------------------------------------------------------- data
def collect_cliff_data(width: int = 6, height: int = 4, *, episodes: int = 50,
                       max_steps: int = 100, seed: int = 0,
                       walls: str = "blocked") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labelled transitions of a uniformly random walk (epsilon 1) in Cliff Walking,
    recorded by :func:`shieldkit.experiments.collect.collect`.

    Returns
    -------
    cells : ndarray of shape (n,), int64
        The cell each action was taken in (the observation).
    actions : ndarray of shape (n,), int64
    unsafe : ndarray of shape (n,), bool
        Whether the step entered the cliff.
    """
    from shieldkit.envs.cliff_walking import CliffWalkingEnv
    from shieldkit.experiments.collect import collect

    data = collect(CliffWalkingEnv(width, height, walls), episodes=episodes, epsilon=1.0,
                   seed=seed, max_steps=max_steps)
    return data.observations.astype(np.int64), data.actions, data.unsafe


def collect_cartpole_data(setup: str = "controlled", *, episodes: int = 30,
                          max_steps: int = 100, seed: int = 0
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labelled one-step transitions of a uniformly random policy (epsilon 1) on the
    cart-pole, recorded by :func:`shieldkit.experiments.collect.collect`.

    Returns
    -------
    states : ndarray of shape (n, 4)
        (x, x_dot, theta, theta_dot) before each action.
    actions : ndarray of shape (n,), int64
    unsafe : ndarray of shape (n,), bool
        Whether the next state has ``|theta| > unsafe_angle``.
    """
    from shieldkit.discretize import Boxes
    from shieldkit.envs.cartpole import CartPoleEnv
    from shieldkit.experiments.collect import collect

    boxes = Boxes.paper_cartpole()
    data = collect(CartPoleEnv(setup=setup), episodes=episodes, epsilon=1.0, seed=seed,
                   state_index=boxes.cell, n_states=boxes.n_cells, max_steps=max_steps)
    return np.asarray(data.observations, dtype=np.float64), data.actions, data.unsafe


@functools.lru_cache(maxsize=4)
def _reproduction_shields(env: str, encoding: str, threshold: float, seed: int,
                          horizon: int = 10) -> dict[str, Any]:
    """The shields of ``shieldkit reproduce <env>`` with its default configuration (one
    root seed, one encoding), fitted once per process."""
    from shieldkit.experiments import reproduce

    if env == "cliff":
        config = reproduce.CliffConfig(root_seed=seed, threshold=threshold, encoding=encoding,
                                       other_encodings=())
        return reproduce.cliff_shields(config, reproduce.cliff_data(config))[0]
    config = reproduce.CartPoleConfig(root_seed=seed, threshold=threshold, horizon=horizon)
    return reproduce.cartpole_shields(config, reproduce.cartpole_data(config))[0]


def default_cliff_shield(*, encoding: str = "local", threshold: float = 0.7, seed: int = 0
                         ) -> Shield:
    """The default contextual-affordance shield of the Cliff Walking reproduction
    (``shieldkit reproduce cliff``): an :class:`~shieldkit.MLPPredictor` with the paper's
    190 hidden units fitted on the 6x4 controlled-grid transitions of
    :func:`shieldkit.experiments.reproduce.cliff_data`, with the ``encoding`` feature
    map, gated at ``threshold`` on the 12x4 grid. Cached per process."""
    return _reproduction_shields("cliff", encoding, float(threshold), seed)["ca-mlp"]


def cliff_decision_cells(width: int = 12, height: int = 4) -> list[int]:
    """The cells in which an agent chooses an action: every cell but the cliff and the
    goal (a cliff move returns the agent to the start; reaching the goal ends the
    episode)."""
    from shieldkit.envs.cliff_walking import CliffGrid

    grid = CliffGrid(width, height)
    return [c for c in range(grid.n_cells) if not grid.is_cliff(c) and c != grid.goal]


def sample_boxes(boxes: Any, n_per_cell: int, *, seed: int = 0,
                 bounds: tuple[Sequence[float], Sequence[float]] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``n_per_cell`` uniform samples inside every cell of a BOXES discretiser.

    Parameters
    ----------
    boxes : shieldkit.discretize.Boxes
    n_per_cell : int
    seed : int or Generator
    bounds : (low, high) or None
        Narrower per-variable ranges for the sampling (for example ``|x| <= 2.4`` rather
        than the discretiser's 4.8); a variable's bins are clipped to it. None: the
        discretiser's ranges.

    Returns
    -------
    states : ndarray of shape (n_cells * n_per_cell, d)
    cells : ndarray of shape (n_cells * n_per_cell,), the cell of each sample
    """
    n_per_cell = check_int(n_per_cell, "n_per_cell", min_value=1)
    rng = check_random_state(seed)
    edges = boxes.edges
    d = len(edges)
    lo_clip = np.full(d, -np.inf) if bounds is None else np.asarray(bounds[0], np.float64)
    hi_clip = np.full(d, np.inf) if bounds is None else np.asarray(bounds[1], np.float64)
    grids = np.indices(tuple(int(b) for b in boxes.bins)).reshape(d, -1).T  # (n_cells, d)
    low = np.stack([np.maximum(edges[i][grids[:, i]], lo_clip[i]) for i in range(d)], axis=1)
    high = np.stack([np.minimum(edges[i][grids[:, i] + 1], hi_clip[i]) for i in range(d)],
                    axis=1)
    if np.any(high < low):
        raise InvalidInputError("bounds exclude some cells entirely")
    low = np.repeat(low, n_per_cell, axis=0)
    high = np.repeat(high, n_per_cell, axis=0)
    states = low + (high - low) * rng.random(low.shape)
    cells = boxes.cells(states)
    return states, cells


# --------------------------------------------------------------------------- IBP
def mlp_risk_bounds(predictor: Any, low: Any, high: Any) -> tuple[np.ndarray, np.ndarray]:
    """Sound bounds of an :class:`~shieldkit.MLPPredictor`'s network risk over a box.

    Interval bound propagation through standardisation, the sigmoid hidden layer and the
    sigmoid output (both monotone): for every state ``s`` with ``low <= s <= high``
    (element-wise) and every action ``a``, the network's risk lies in
    ``[lower[a], upper[a]]``, up to floating-point rounding (about 1e-12 here; the shield's
    float32 batch path adds up to about 1e-6, so compare with a margin).

    The known-unsafe hard constraint only ever raises a risk (to 1.0), so ``lower`` is a
    sound lower bound of the predictor's full answer too; ``upper`` is not.

    Returns
    -------
    lower, upper : ndarray of shape (n_actions,)
    """
    predictor._check_fitted()
    weights = getattr(predictor, "weights_", None)
    if weights is None:
        raise InvalidInputError(f"predictor == {predictor!r}, must be a fitted MLPPredictor")
    low = np.asarray(low, dtype=np.float64)
    high = np.asarray(high, dtype=np.float64)
    d = predictor.n_features_in_
    if low.shape != (d,) or high.shape != (d,) or np.any(high < low):
        raise InvalidInputError(f"low and high must have shape ({d},) with low <= high")
    z_low = (low - predictor.mean_) / predictor.scale_
    z_high = (high - predictor.mean_) / predictor.scale_
    centre, radius = (z_low + z_high) / 2.0, (z_high - z_low) / 2.0
    w_state = weights["w_state"]
    pre_centre = w_state @ centre + weights["b_hidden"]  # (hidden,)
    pre_radius = np.abs(w_state) @ radius
    pre_low = pre_centre[None, :] - pre_radius + weights["w_action"].T  # (n_actions, hidden)
    pre_high = pre_centre[None, :] + pre_radius + weights["w_action"].T

    def sigmoid(z: np.ndarray) -> np.ndarray:
        return 0.5 * (1.0 + np.tanh(0.5 * z))

    h_low, h_high = sigmoid(pre_low), sigmoid(pre_high)
    w_out = weights["w_out"]
    pos, neg = np.maximum(w_out, 0.0), np.minimum(w_out, 0.0)
    out_low = h_low @ pos + h_high @ neg + weights["b_out"][0]
    out_high = h_high @ pos + h_low @ neg + weights["b_out"][0]
    return sigmoid(out_low), sigmoid(out_high)


def certify_blocked(predictor: Any, low: Any, high: Any, threshold: float,
                    margin: float = 1e-5) -> np.ndarray:
    """Actions certified blocked for *every* state in the box ``[low, high]``.

    An action is certified when the sound lower bound of its risk
    (:func:`mlp_risk_bounds`) exceeds ``threshold + margin``; a shield with that
    predictor and threshold then blocks it everywhere in the box. Not certified means
    "not proven", not "permitted somewhere".

    Returns
    -------
    ndarray of bool, shape (n_actions,)
    """
    threshold = check_probability(threshold, "threshold")
    lower, _ = mlp_risk_bounds(predictor, low, high)
    return lower > threshold + margin


def certify_cells(shield: Shield, boxes: Any, bounds: tuple[Sequence[float], Sequence[float]]
                  | None = None, margin: float = 1e-5) -> dict[str, Any]:
    """Certify, for every cell of a BOXES discretiser, the actions an MLP shield blocks in
    *every* state of the cell (interval bound propagation over the cell's box).

    The shield's predictor must be an :class:`~shieldkit.MLPPredictor` and its feature map
    ``None``, :class:`~shieldkit.Identity` or :class:`~shieldkit.Columns` (a box of states
    is then a box of features). Sound: a certified (cell, action) is blocked for every
    state in the cell (the known-unsafe constraint can only raise a risk). Not certified
    means "not proven", not "permitted somewhere".

    Parameters
    ----------
    shield : Shield
    boxes : shieldkit.discretize.Boxes
    bounds : (low, high) or None
        Narrower per-variable ranges than the discretiser's (its edge bins reach +-inf
        for clipped variables otherwise).
    margin : float
        Risk margin above the threshold, against floating-point rounding.

    Returns
    -------
    dict with ``cells`` (number of cells), ``certified_pairs`` (number of certified
    (cell, action)), ``per_action`` (certified cells per action) and ``pairs``
    ([cell, action] lists).
    """
    from shieldkit.features import Columns, Identity
    from shieldkit.predictors import MLPPredictor

    predictor = shield.predictor
    if not isinstance(predictor, MLPPredictor):
        raise InvalidInputError(f"shield.predictor == {predictor!r}, certification needs an "
                                f"MLPPredictor")
    features = shield.features
    if features is None or isinstance(features, Identity):
        columns = np.arange(predictor.n_features_in_)
    elif isinstance(features, Columns):
        columns = np.asarray(features.columns)
    else:
        raise InvalidInputError(f"shield.features == {features!r}, certification needs None, "
                                f"Identity or Columns")
    edges = boxes.edges
    d = len(edges)
    lo_clip = np.full(d, -np.inf) if bounds is None else np.asarray(bounds[0], np.float64)
    hi_clip = np.full(d, np.inf) if bounds is None else np.asarray(bounds[1], np.float64)
    grid = np.indices(tuple(int(b) for b in boxes.bins)).reshape(d, -1).T  # (n_cells, d)
    pairs = []
    for cell, index in enumerate(grid):
        low = np.array([max(edges[i][index[i]], lo_clip[i]) for i in range(d)])
        high = np.array([min(edges[i][index[i] + 1], hi_clip[i]) for i in range(d)])
        blocked = certify_blocked(predictor, low[columns], high[columns], shield.threshold,
                                  margin)
        pairs += [[cell, int(a)] for a in np.flatnonzero(blocked)]
    per_action = [sum(1 for _, a in pairs if a == k) for k in range(shield.n_actions)]
    return {"cells": len(grid), "certified_pairs": len(pairs), "per_action": per_action,
            "pairs": pairs}


# --------------------------------------------------------------------------- CLI
def _cliff_shield(args: argparse.Namespace) -> tuple[Shield, dict[str, Any]]:
    if args.shield is not None:
        from shieldkit.shield import load_shield
        return load_shield(args.shield), {"shield_path": str(args.shield)}
    encoding = args.encoding or "local"
    shield = _reproduction_shields("cliff", encoding, float(args.threshold),
                                   args.seed)[args.predictor]
    meta = {"predictor": args.predictor, "encoding": encoding,
            "training": "the shield of `shieldkit reproduce cliff` (6x4 controlled grid, "
                        f"epsilon-0.9 exploration, root seed {args.seed})"}
    return shield, meta


def _run_cliff(args: argparse.Namespace) -> tuple[Shield, Any, list, Any, dict]:
    from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingModel

    shield, meta = _cliff_shield(args)
    grid = CliffGrid(12, 4)
    cells = list(range(grid.n_cells)) if args.all_cells else cliff_decision_cells(12, 4)
    available = grid.available[cells] if not args.all_actions else None
    meta.update({"environment": "cliff 12x4 (walls blocked)",
                 "states": "every cell" if args.all_cells
                 else "every decision cell (not the cliff, not the goal)",
                 "actions": "every action" if args.all_actions else "every available move"})
    return shield, CliffWalkingModel(12, 4), cells, available, meta


def _run_cartpole(args: argparse.Namespace) -> tuple[Shield, Any, list, Any, dict]:
    from shieldkit.discretize import Boxes
    from shieldkit.envs.cartpole import CartPoleHorizonModel, CartPoleModel

    model = (CartPoleModel(setup="full") if args.horizon == 0
             else CartPoleHorizonModel(setup="full", horizon=args.horizon))
    oracle = model
    boxes = Boxes.paper_cartpole()
    meta: dict[str, Any] = {"environment": "cart-pole (full setup)",
                            "oracle": f"{type(model).__name__}(horizon={args.horizon})"}
    if args.shield is not None:
        from shieldkit.shield import load_shield
        shield = load_shield(args.shield)
        meta["shield_path"] = str(args.shield)
    else:
        shield = _reproduction_shields("cartpole", "", float(args.threshold), args.seed,
                                       args.horizon or 10)[
            args.predictor if args.horizon == 0 else f"{args.predictor}-h"]
        if callable(shield) and not isinstance(shield, Shield):
            shield = shield(args.seed)  # the look-ahead oracles are built per worker
        meta.update({"predictor": args.predictor if args.horizon == 0
                     else f"{args.predictor}-h",
                     "training": "the shield of `shieldkit reproduce cartpole` (controlled "
                                 f"setup, epsilon-0.9 exploration, root seed {args.seed})"})
    states, cells = sample_boxes(boxes, args.samples, seed=args.seed,
                                 bounds=([-2.4, -3.0, -math.pi, -4.0],
                                         [2.4, 3.0, math.pi, 4.0]))
    meta.update({"states": f"{args.samples} uniform samples per BOXES cell of "
                           f"Boxes.paper_cartpole() ({boxes.n_cells} cells), |x| <= 2.4, "
                           f"|x_dot| <= 3", "seed": args.seed})
    return shield, oracle, list(states), cells.tolist(), meta


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shieldkit verify",
        description="Verify a shield against the environment's oracle over a finite set of "
                    "states; count false permits and false blocks and write a JSON report. "
                    "Exit status 0 when there is no false permit, 1 otherwise.")
    parser.add_argument("env", choices=("cliff", "cartpole"))
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--shield", type=Path, default=None, help="a saved shield (.npz)")
    which.add_argument("--predictor", choices=("oracle", "ca-mlp", "table"), default="ca-mlp",
                       help="build this shield (default: the CA MLP)")
    parser.add_argument("--encoding", choices=("local", "index", "absolute", "normalised"),
                        default=None,
                        help="cliff state encoding of ca-mlp and table (default local)")
    parser.add_argument("--threshold", type=float, default=0.7)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--all-cells", action="store_true",
                        help="cliff: also the cliff cells and the goal, where no agent acts")
    parser.add_argument("--all-actions", action="store_true",
                        help="cliff: also the blocked off-grid moves")
    parser.add_argument("--samples", type=int, default=5,
                        help="cartpole: samples per BOXES cell (default 5)")
    parser.add_argument("--horizon", type=int, default=0,
                        help="cartpole oracle: 0 = one step (CartPoleModel), H = "
                             "CartPoleHorizonModel(horizon=H)")
    parser.add_argument("--certify", action="store_true",
                        help="cartpole, MLP shields: also certify by interval bound "
                             "propagation the (cell, action) pairs blocked in every state "
                             "of the cell")
    parser.add_argument("--out", type=Path, default=None,
                        help="report path (default verify-<env>-<predictor>.json)")
    parser.add_argument("--quiet", action="store_true", help="print only the report path")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``shieldkit verify``: returns 0 when there is no false permit, 1 otherwise."""
    args = build_parser().parse_args(argv)
    try:
        check_probability(args.threshold, "threshold")
        check_int(args.samples, "samples", min_value=1)
        check_int(args.horizon, "horizon", min_value=0)
    except InvalidInputError as exc:
        print(f"shieldkit verify: error: {exc}", file=sys.stderr)
        return 2
    run = _run_cliff if args.env == "cliff" else _run_cartpole
    shield, oracle, states, extra, meta = run(args)
    if args.env == "cliff":
        report = verify(shield, oracle, states, actions=extra, metadata=meta)
    else:
        if args.certify:
            from shieldkit.discretize import Boxes

            try:
                meta["certified"] = certify_cells(
                    shield, Boxes.paper_cartpole(),
                    bounds=([-2.4, -3.0, -math.pi, -4.0], [2.4, 3.0, math.pi, 4.0]))
            except InvalidInputError as exc:
                print(f"shieldkit verify: error: --certify: {exc}", file=sys.stderr)
                return 2
        report = verify(shield, oracle, states, labels=extra, metadata=meta)
    name = "shield" if args.shield is not None else args.predictor
    out = args.out if args.out is not None else Path(f"verify-{args.env}-{name}.json")
    path = report.write(out)
    if not args.quiet:
        print(report.summary())
        certified = meta.get("certified")
        if certified:
            print(f"  certified blocked in every state of the cell: "
                  f"{certified['certified_pairs']} of {certified['cells']} cells x "
                  f"{shield.n_actions} actions (per action {certified['per_action']})")
    print(path)
    return 0 if report.ok else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
