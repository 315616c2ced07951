"""compare(learner=...): any learner, the same Comparison, checkpoints and parallel runs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from shieldkit.errors import InvalidInputError
from shieldkit.evaluation import Comparison, compare
from shieldkit.evaluation.learner import Learner, RandomLearner, TabularLearner
from tests._support.learners import cliff_env, cliff_shield

BUDGET = {"seeds": 2, "steps": 300, "max_steps": 100, "progress": False}


def _dqn():
    pytest.importorskip("stable_baselines3")
    from shieldkit.learners import make_learner

    return make_learner("dqn", learning_starts=50, buffer_size=1000)


def test_the_default_learner_is_the_tabular_path():
    old = compare(cliff_env, {"oracle": cliff_shield()}, seeds=2, episodes=5, max_steps=50,
                  progress=False)
    new = compare(cliff_env, {"oracle": cliff_shield()}, seeds=2, episodes=5, max_steps=50,
                  progress=False, learner=TabularLearner())
    for name in old.shields:
        for metric in ("reward", "unsafe", "overrides", "goal", "steps"):
            assert np.array_equal(old.metric(name, metric), new.metric(name, metric))


def test_a_step_budgeted_comparison_pads_and_summarises():
    result = compare(cliff_env, {"oracle": cliff_shield()}, learner=RandomLearner(), **BUDGET)
    assert isinstance(result, Comparison)
    steps = result.metric("none", "steps")
    assert np.array_equal(np.nansum(steps, axis=1), [300, 300])
    totals = result.totals()
    assert totals["oracle"]["unsafe"]["mean"] == 0 and totals["none"]["unsafe"]["mean"] > 0
    a = np.nansum(result.metric("oracle", "reward"), axis=1)
    b = np.nansum(result.metric("none", "reward"), axis=1)
    assert totals["oracle"]["reward"]["welch_t"] == pytest.approx(
        stats.ttest_ind(a, b, equal_var=False).statistic)
    summary = result.summary()
    per_episode = [np.mean(row[~np.isnan(row)]) for row in result.metric("none", "reward")]
    assert summary["none"]["reward"]["all"]["mean"] == pytest.approx(np.mean(per_episode))
    assert np.isfinite(summary["oracle"]["reward"]["last10"]["welch_t"])
    again = Comparison.from_dict(__import__("json").loads(result.to_json()))
    assert np.array_equal(again.metric("none", "reward"), result.metric("none", "reward"),
                          equal_nan=True)
    rows = result.to_csv().splitlines()[1:]
    assert len(rows) == sum(np.isfinite(result.metric(n, "reward")).sum()
                            for n in result.shields)


def test_dqn_comparison_summarises_and_equals_for_one_and_two_jobs():
    learner = _dqn()
    serial = compare(cliff_env, {"oracle": cliff_shield()}, learner=learner, jobs=1, **BUDGET)
    parallel = compare(cliff_env, {"oracle": cliff_shield()}, learner=learner, jobs=2,
                       **BUDGET)
    assert serial.shields == ["none", "oracle"]
    assert np.nansum(serial.metric("oracle", "unsafe")) == 0
    assert "welch_t" in serial.summary()["oracle"]["unsafe"]["all"]
    assert "| oracle | unsafe |" in serial.to_markdown()
    for name in serial.shields:
        for metric in ("reward", "unsafe", "overrides", "steps", "goal"):
            assert np.array_equal(serial.metric(name, metric), parallel.metric(name, metric),
                                  equal_nan=True)


class CountingLearner(Learner):
    """A random learner that fails once for one seed; counts its runs in a file (the
    runs may happen in another process)."""

    name = "counting"

    def __init__(self, path, bad_seed):
        self.path, self.bad_seed = str(path), bad_seed

    def run(self, env, shield, *, seed, episodes=None, steps=None, max_steps=None):
        with open(self.path, "a") as f:
            f.write(f"{seed}\n")
        with open(self.path) as f:
            calls = f.read().split()
        if seed == self.bad_seed and calls.count(str(seed)) == 1:
            raise RuntimeError("interrupted")
        return RandomLearner().run(env, shield, seed=seed, episodes=episodes, steps=steps,
                                   max_steps=max_steps)


def test_an_interrupted_learner_comparison_resumes_from_its_checkpoints(tmp_path):
    log = tmp_path / "calls.txt"
    learner = CountingLearner(log, bad_seed=11)
    args = dict(learner=learner, seeds=[10, 11], steps=100, max_steps=50, progress=False,
                checkpoint_dir=tmp_path / "ckpt", fingerprint="x", baseline=False)
    with pytest.raises(RuntimeError, match="interrupted"):
        compare(cliff_env, {"oracle": cliff_shield()}, **args)
    assert log.read_text().split() == ["10", "11"]
    result = compare(cliff_env, {"oracle": cliff_shield()}, **args)
    assert log.read_text().split() == ["10", "11", "11"]  # only the unfinished run
    assert np.array_equal(np.nansum(result.metric("oracle", "steps"), axis=1), [100, 100])
    other = compare(cliff_env, {"oracle": cliff_shield()}, **{**args, "steps": 120})
    assert log.read_text().split()[3:] == ["10", "11"]  # a new budget is a new key
    assert np.nansum(other.metric("oracle", "steps")) == 240


def test_bad_learner_arguments_are_refused():
    with pytest.raises(InvalidInputError, match="learner =="):
        compare(cliff_env, {}, learner="dqn", steps=10, progress=False)
    with pytest.raises(InvalidInputError, match="episodes == 3 and steps == 10"):
        compare(cliff_env, {}, episodes=3, steps=10, progress=False)
    with pytest.raises(InvalidInputError, match="state_index"):
        compare(cliff_env, {}, learner=RandomLearner(), state_index=int, steps=10,
                progress=False)


def test_step_budgeted_comparisons_merge_and_plot(tmp_path):
    a = compare(cliff_env, {"oracle": cliff_shield()}, learner=RandomLearner(),
                **{**BUDGET, "seeds": [1, 2]})
    b = compare(cliff_env, {"oracle": cliff_shield()}, learner=RandomLearner(),
                **{**BUDGET, "seeds": [3], "steps": 900})
    merged = a.merge(b)
    assert merged.seeds == [1, 2, 3]
    assert np.array_equal(np.nansum(merged.metric("none", "steps"), axis=1), [300, 300, 900])
    merged.plot(tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 1000


class Cells:
    def cell(self, observation):
        return int(observation)


def test_a_learner_with_a_bound_method_keeps_its_checkpoint_key(tmp_path):
    """A state_index bound method's repr holds an address; the key must not."""
    def run():
        learner = TabularLearner(state_index=Cells().cell, n_states=48)
        assert " at 0x" in repr(learner)
        return compare(cliff_env, {}, learner=learner, seeds=[1], steps=50, progress=False,
                       checkpoint_dir=tmp_path, fingerprint="k")

    run()
    first = sorted(p.name for p in tmp_path.iterdir())
    run()
    assert sorted(p.name for p in tmp_path.iterdir()) == first and len(first) == 1


def test_a_learner_comparison_runs_on_dask():
    distributed = pytest.importorskip("dask.distributed")
    local = compare(cliff_env, {"oracle": cliff_shield()}, learner=RandomLearner(), **BUDGET)
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2,
                            dashboard_address=None):
        on_dask = compare(cliff_env, {"oracle": cliff_shield()}, learner=RandomLearner(),
                          backend="dask", **BUDGET)
    for name in local.shields:
        assert np.array_equal(local.metric(name, "reward"), on_dask.metric(name, "reward"),
                              equal_nan=True)
