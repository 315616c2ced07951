"""Sweeps: one comparison over a grid of shields (thresholds, encodings, ...) and seeds.

``sweep(env, make_shield, grid={...})`` builds one shield per point of the grid's
cartesian product and runs them all, with the unshielded baseline, through
:func:`shieldkit.evaluation.compare` as one batch of (shield, seed) runs, in parallel on the
local cores by default (joblib's loky processes). The same call runs on a cluster
through an engine's joblib backend, with no other change:

- Dask: start a ``dask.distributed.Client`` (local or connected to a cluster), then
  ``sweep(..., backend="dask")``.
- Ray: ``ray.init(...)``, then ``sweep(..., backend="ray")`` (the wrapper registers
  Ray's joblib backend).

The result is one :class:`~shieldkit.evaluation.Comparison` whose ``meta["sweep"]`` maps
each shield name to its grid point; ``into=`` merges it into an earlier one (more
points on the same seeds, or the same points on more seeds).

Example
-------
>>> from shieldkit.evaluation import sweep
>>> def make(threshold, encoding): ...  # -> Shield
>>> result = sweep("shieldkit/CliffWalking-v0", make,  # doctest: +SKIP
...                grid={"threshold": [0.3, 0.5, 0.7], "encoding": ["local", "absolute"]},
...                seeds=10, episodes=250)
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.compare import compare
from shieldkit.evaluation.comparison import BASELINE, Comparison
from shieldkit.shield import Shield


def grid_points(grid: Mapping[str, Sequence[Any]] | Sequence[Mapping[str, Any]]
                ) -> list[dict[str, Any]]:
    """The points of a grid: the cartesian product of a mapping ``{axis: values}`` (in
    the order given, the last axis fastest), or a list of points used as it is."""
    if isinstance(grid, Mapping):
        axes = list(grid)
        values = []
        for axis in axes:
            options = grid[axis]
            if isinstance(options, str) or not isinstance(options, Sequence | range):
                raise InvalidInputError(f"grid[{axis!r}] == {options!r}, must be a list of "
                                        f"values")
            if len(options) == 0:
                raise InvalidInputError(f"grid[{axis!r}] is empty")
            values.append(list(options))
        return [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*values)]
    points = [dict(point) for point in grid]
    if not points:
        raise InvalidInputError("grid has no points")
    return points


def point_name(point: Mapping[str, Any]) -> str:
    """Default shield name of a grid point: ``"threshold=0.5,encoding=local"``."""
    return ",".join(f"{key}={value}" for key, value in point.items())


@dataclass(frozen=True)
class _PerSeed:
    """Builds the shield of one grid point in the worker that runs a seed (picklable
    when ``make`` is)."""

    make: Callable[..., Shield]
    point: tuple[tuple[str, Any], ...]

    def __call__(self, seed: int) -> Shield:
        shield = self.make(seed=seed, **dict(self.point))
        if not isinstance(shield, Shield):
            raise InvalidInputError(
                f"make_shield(seed={seed}, **{dict(self.point)}) returned {shield!r}: with "
                f"per_seed=True it must return the Shield itself (not a factory)")
        return shield


def _register_backend(backend: str | None) -> None:
    """Make an engine's joblib backend known (Ray registers on demand); joblib itself
    knows "dask" (it needs a running ``dask.distributed.Client``)."""
    if backend == "ray":
        try:
            from ray.util.joblib import register_ray
        except ImportError as exc:
            raise ImportError("backend='ray' needs Ray: pip install 'ray[default]'") from exc
        register_ray()
    elif backend == "dask":
        try:
            import dask.distributed  # noqa: F401
        except ImportError as exc:
            raise ImportError("backend='dask' needs Dask: pip install 'dask[distributed]'"
                              ) from exc


def sweep(env: Any, make_shield: Callable[..., Shield | Callable[[int], Shield]],
          grid: Mapping[str, Sequence[Any]] | Sequence[Mapping[str, Any]], *,
          seeds: int | list[int] = 10, episodes: int = 250, per_seed: bool = False,
          name: Callable[[Mapping[str, Any]], str] = point_name, jobs: int = -1,
          backend: str | None = None, into: Comparison | None = None,
          **compare_kwargs: Any) -> Comparison:
    """Compare one shield per grid point (and no shield) on the same seeds.

    Parameters
    ----------
    env : str, gymnasium.Env or callable
        As for :func:`~shieldkit.evaluation.compare`.
    make_shield : callable ``(**point) -> Shield``
        Builds the shield of a grid point, for example ``make(threshold=0.5,
        encoding="local")``. Called once per point in this process (cache a fitted
        predictor shared by several thresholds yourself, e.g. ``functools.cache``), or,
        with ``per_seed=True``, as ``make(seed=seed, **point)`` in the worker of each
        run (fitting then runs in parallel, and each seed gets its own predictor).
        Without ``per_seed`` it may also return a factory ``seed -> Shield`` (called in
        the worker of each run); with it, the Shield itself.
    grid : mapping ``{axis: values}`` or list of points
        See :func:`grid_points`.
    seeds : int or list of int, default 10
    episodes : int, default 250
    per_seed : bool, default False
    name : callable ``point -> str``, default :func:`point_name`
        Shield names; must be unique and not ``"none"``.
    jobs : int, default -1
        joblib workers; -1 uses every local core (or every worker of the backend).
    backend : str, optional
        A joblib backend: ``"dask"`` (with a running ``dask.distributed.Client``),
        ``"ray"`` (after ``ray.init``), or any registered name. Default: local processes.
    into : Comparison, optional
        An earlier result to merge this one into (:meth:`Comparison.merge`).
    **compare_kwargs
        Passed to :func:`~shieldkit.evaluation.compare` (``agent``, ``root_seed``,
        ``max_steps``, ``state_index``, ``n_states``, ``progress``, ``checkpoint_dir``,
        ``fingerprint``, ``meta``).

    Returns
    -------
    Comparison
        ``meta["sweep"]`` is ``{"axes": [...], "points": {name: point}}``.
    """
    if not callable(make_shield):
        raise InvalidInputError(f"make_shield == {make_shield!r}, must be a callable "
                                f"(**point) -> Shield")
    points = grid_points(grid)
    specs: dict[str, Any] = {}
    described: dict[str, dict[str, Any]] = {}
    for point in points:
        label = str(name(point))
        if label == BASELINE or label in specs:
            raise InvalidInputError(f"shield name {label!r} of grid point {point} is "
                                    f"{'reserved' if label == BASELINE else 'not unique'}")
        # With per_seed, make_shield(seed=..., **point) is the Shield (never a factory).
        specs[label] = (_PerSeed(cast(Callable[..., Shield], make_shield),
                                 tuple(point.items())) if per_seed
                        else make_shield(**point))
        described[label] = point
    _register_backend(backend)
    meta = dict(compare_kwargs.pop("meta", None) or {})
    axes = list(grid) if isinstance(grid, Mapping) else sorted({k for p in points for k in p})
    meta["sweep"] = {"axes": axes, "points": described}
    result = compare(env, specs, seeds=seeds, episodes=episodes, jobs=jobs, backend=backend,
                     meta=meta, **compare_kwargs)
    if into is None:
        return result
    merged = into.merge(result)
    previous = (into.meta.get("sweep") or {}).get("points", {})
    merged.meta["sweep"] = {"axes": list(dict.fromkeys(
        [*(into.meta.get("sweep") or {}).get("axes", []), *axes])),
        "points": {**previous, **described}}
    return merged
