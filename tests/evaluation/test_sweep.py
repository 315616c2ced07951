"""Sweeps over grids of shields: local cores, merging, and a cluster engine's local mode."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from shieldkit import InvalidInputError, LookupTablePredictor, OraclePredictor, Shield
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.evaluation import Comparison, compare, grid_points, point_name, sweep

ENV = "shieldkit/CliffWalking-v0"
TINY = {"seeds": [3, 4], "episodes": 2, "max_steps": 15, "progress": False}


@functools.cache
def _table(encoding: str) -> LookupTablePredictor:
    """A lookup table on the 12x4 grid's index or local features (cheap to fit)."""
    grid = CliffGrid(12, 4)
    cells, actions = np.nonzero(grid.available)
    features = GridFeatures(12, 4, encoding)
    states = features.transform(cells)
    discretizer = None if encoding == "index" else _LocalCells()
    return LookupTablePredictor(discretizer, n_actions=4).fit(states, actions,
                                                              grid.unsafe[cells, actions])


class _LocalCells:
    """Maps the 4 local features (each 0..2) to one cell id."""

    def cells(self, states):
        return (np.asarray(states) @ np.array([27, 9, 3, 1])).astype(np.int64)

    def cell(self, state):
        return int(np.asarray(state) @ np.array([27, 9, 3, 1]))


def make_shield(threshold: float, encoding: str) -> Shield:
    return Shield(_table(encoding), threshold, features=GridFeatures(12, 4, encoding))


def make_oracle(threshold: float, seed: int | None = None) -> Shield:
    make_oracle.seeds.append(seed)
    return Shield(OraclePredictor(CliffWalkingModel(12, 4)), threshold,
                  features=GridFeatures(12, 4, "index"))


make_oracle.seeds = []


def _same_runs(a: Comparison, b: Comparison) -> None:
    assert a.shields == b.shields and a.seeds == b.seeds
    for name in a.shields:
        for metric, values in a.runs[name].items():
            if metric != "gate_us":
                np.testing.assert_array_equal(values, b.runs[name][metric],
                                              err_msg=f"{name} {metric}")


def test_grid_points():
    assert grid_points({"t": [0.3, 0.7], "e": ["a", "b"]}) == [
        {"t": 0.3, "e": "a"}, {"t": 0.3, "e": "b"}, {"t": 0.7, "e": "a"}, {"t": 0.7, "e": "b"}]
    assert grid_points([{"t": 1}]) == [{"t": 1}]
    assert point_name({"t": 0.3, "e": "a"}) == "t=0.3,e=a"
    for bad in ({"t": []}, {"t": "abc"}, []):
        with pytest.raises(InvalidInputError):
            grid_points(bad)


def test_sweep_local_threads_equals_sequential_compare():
    grid = {"threshold": [0.3, 0.7], "encoding": ["index", "local"]}
    result = sweep(ENV, make_shield, grid, jobs=2, backend="threading", **TINY)
    names = [point_name(p) for p in grid_points(grid)]
    assert result.shields == ["none", *names]
    assert result.meta["sweep"]["points"][names[1]] == {"threshold": 0.3, "encoding": "local"}
    assert result.meta["sweep"]["axes"] == ["threshold", "encoding"]
    sequential = compare(ENV, {n: make_shield(**p) for n, p in zip(
        names, grid_points(grid), strict=True)}, jobs=1, **TINY)
    _same_runs(result, sequential)
    assert result.metric(names[0], "unsafe").sum() == 0  # exact shields never fall


def test_sweep_default_local_processes():
    result = sweep(ENV, make_shield, {"threshold": [0.7], "encoding": ["index"]}, jobs=2,
                   **TINY)
    assert result.metric("threshold=0.7,encoding=index", "unsafe").shape == (2, 2)


def test_per_seed_factories_and_merge():
    make_oracle.seeds.clear()
    first = sweep(ENV, make_oracle, {"threshold": [0.7]}, per_seed=True, jobs=1, **TINY)
    assert sorted(make_oracle.seeds) == [3, 4]
    more = sweep(ENV, make_oracle, {"threshold": [0.2]}, per_seed=True, jobs=1, into=first,
                 name=lambda p: f"oracle@{p['threshold']}", **TINY)
    assert more.shields == ["none", "threshold=0.7", "oracle@0.2"]
    assert set(more.meta["sweep"]["points"]) == {"threshold=0.7", "oracle@0.2"}
    seeds = sweep(ENV, make_oracle, {"threshold": [0.7]}, per_seed=True, jobs=1,
                  into=first, **{**TINY, "seeds": [5]})
    assert seeds.seeds == [3, 4, 5] and seeds.metric("none", "reward").shape == (3, 2)


def test_sweep_validation():
    with pytest.raises(InvalidInputError, match="reserved"):
        sweep(ENV, make_oracle, {"threshold": [0.7]}, name=lambda p: "none", **TINY)
    with pytest.raises(InvalidInputError, match="not unique"):
        sweep(ENV, make_oracle, {"threshold": [0.7, 0.5]}, name=lambda p: "x", **TINY)
    with pytest.raises(InvalidInputError, match="make_shield"):
        sweep(ENV, "oracle", {"threshold": [0.7]}, **TINY)


def test_sweep_on_dask_local_cluster():
    distributed = pytest.importorskip("dask.distributed")
    grid = {"threshold": [0.3, 0.7], "encoding": ["index"]}
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2,
                            dashboard_address=None):
        on_dask = sweep(ENV, make_shield, grid, backend="dask", **TINY)
    _same_runs(on_dask, sweep(ENV, make_shield, grid, jobs=1, **TINY))


def test_sweep_on_ray_local_mode():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True)
    try:
        grid = {"threshold": [0.7], "encoding": ["index"]}
        on_ray = sweep(ENV, make_shield, grid, backend="ray", **TINY)
        _same_runs(on_ray, sweep(ENV, make_shield, grid, jobs=1, **TINY))
    finally:
        ray.shutdown()


def _factory_of_oracle(threshold: float, seed: int | None = None):
    return lambda s: make_oracle(threshold, s)


def test_per_seed_make_must_return_the_shield():
    with pytest.raises(InvalidInputError, match=r"per_seed=True it must return the Shield"):
        sweep(ENV, _factory_of_oracle, {"threshold": [0.7]}, per_seed=True, jobs=1, **TINY)


def test_without_per_seed_make_may_return_a_factory():
    runs = sweep(ENV, _factory_of_oracle, {"threshold": [0.7]}, jobs=1, **TINY)
    assert runs.metric("threshold=0.7", "unsafe").shape == (2, 2)
