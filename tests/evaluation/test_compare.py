"""compare(): same seeds for every shield, summary statistics, exports, checkpoints."""

import json

import numpy as np
import pytest
from scipy import stats

from shieldkit import OraclePredictor, Shield
from shieldkit._seeding import derive_seeds
from shieldkit.envs.cliff_walking import CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.evaluation import Comparison, compare, smooth


def oracle_shield(seed=None):
    return Shield(OraclePredictor(CliffWalkingModel(12, 4)), features=GridFeatures(12, 4, "index"))


def small(**kwargs):
    args = {"seeds": 2, "episodes": 5, "max_steps": 100, "progress": False}
    args.update(kwargs)
    return compare(lambda: CliffWalkingEnv(12, 4), {"oracle": oracle_shield()}, **args)


def test_compare_adds_the_baseline_and_shapes_metrics():
    result = small()
    assert result.shields == ["none", "oracle"]
    assert result.metric("oracle", "reward").shape == (2, 5)
    assert result.metric("oracle", "unsafe").sum() == 0
    assert result.seeds == derive_seeds(0, 2)


def test_summary_welch_t_matches_scipy():
    result = small(seeds=3)
    summary = result.summary()
    a = result.metric("oracle", "reward").mean(axis=1)
    b = result.metric("none", "reward").mean(axis=1)
    expected = stats.ttest_ind(a, b, equal_var=False).statistic
    assert summary["oracle"]["reward"]["all"]["welch_t"] == pytest.approx(expected)
    assert summary["oracle"]["reward"]["all"]["change"] == pytest.approx(
        (a.mean() - b.mean()) / abs(b.mean()))
    assert "welch_t" not in summary["none"]["reward"]["all"]


def test_exports_round_trip(tmp_path):
    result = small()
    data = json.loads(result.to_json(tmp_path / "c.json"))
    again = Comparison.from_dict(data)
    for name in result.shields:
        assert np.array_equal(again.metric(name, "reward"), result.metric(name, "reward"))
    csv_text = result.to_csv(tmp_path / "c.csv")
    assert csv_text.splitlines()[0].startswith("shield,seed,episode,reward")
    assert len(csv_text.splitlines()) == 1 + 2 * 2 * 5
    assert "| oracle | unsafe |" in result.to_markdown()
    result.plot(tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 1000


def test_parallel_runs_equal_serial_runs():
    serial = small(jobs=1)
    parallel = small(jobs=2)
    for name in serial.shields:
        for metric in ("reward", "unsafe", "overrides", "steps"):
            assert np.array_equal(serial.metric(name, metric), parallel.metric(name, metric))


class FailsOnce:
    """A shield factory that raises for one seed the first time it is called."""

    def __init__(self, bad_seed):
        self.bad_seed, self.calls = bad_seed, []

    def __call__(self, seed):
        self.calls.append(seed)
        if seed == self.bad_seed and self.calls.count(seed) == 1:
            raise RuntimeError("interrupted")
        return oracle_shield()


def test_interrupted_comparison_keeps_finished_runs(tmp_path):
    seeds = derive_seeds(0, 2)
    factory = FailsOnce(seeds[1])
    with pytest.raises(RuntimeError, match="interrupted"):
        compare(lambda: CliffWalkingEnv(12, 4), {"f": factory}, seeds=2, episodes=3,
                progress=False, checkpoint_dir=tmp_path, fingerprint="x")
    kept = sorted(p.name for p in tmp_path.glob("*.json"))
    assert any(p.startswith("none__") for p in kept)
    assert any(p.startswith(f"f__{seeds[0]}__") for p in kept)
    before = list(factory.calls)
    result = compare(lambda: CliffWalkingEnv(12, 4), {"f": factory}, seeds=2, episodes=3,
                     progress=False, checkpoint_dir=tmp_path, fingerprint="x")
    assert factory.calls[len(before):] == [seeds[1]]  # only the run that had not finished
    assert result.metric("f", "reward").shape == (2, 3)


def test_merge_appends_seeds_and_adds_shields():
    a = small(seeds=[1, 2])
    b = small(seeds=[3])
    merged = a.merge(b)
    assert merged.seeds == [1, 2, 3]
    assert merged.metric("oracle", "reward").shape == (3, 5)


def test_smooth_is_a_trailing_moving_average():
    values = np.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    assert smooth(values, 2).tolist() == [[1.0, 1.5, 2.5, 3.5, 4.5]]
    assert smooth(values, 1).tolist() == values.tolist()


def test_a_shield_with_state_gives_the_same_runs_for_any_jobs():
    """A random fallback's generator is state: every run gets its own copy, reseeded
    from the run's seed, so serial and parallel comparisons agree."""
    shield = Shield(OraclePredictor(CliffWalkingModel(12, 4)), fallback="random",
                    features=GridFeatures(12, 4, "index"))
    runs = [compare(lambda: CliffWalkingEnv(12, 4), {"random": shield}, seeds=3, episodes=4,
                    progress=False, jobs=jobs) for jobs in (1, 2)]
    assert np.array_equal(runs[0].metric("random", "reward"), runs[1].metric("random", "reward"))
    assert shield.stats.decisions == 0  # the caller's shield is not used up


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"seeds": [1, 1]}, "distinct"),
    ({"jobs": 0}, "jobs == 0"),
    ({"episodes": 0}, "episodes == 0"),
    ({"checkpoint_dir": "x"}, "fingerprint"),
])
def test_compare_validates_its_arguments(kwargs, message):
    from shieldkit import InvalidInputError

    args = {"seeds": 2, "episodes": 3, "progress": False, **kwargs}
    with pytest.raises(InvalidInputError, match=message):
        compare(lambda: CliffWalkingEnv(12, 4), {}, **args)


def test_numpy_integer_seeds_are_accepted():
    result = small(seeds=np.int64(2))
    assert len(result.seeds) == 2


def test_collection_seed_is_not_an_agent_seed():
    from shieldkit._seeding import collection_seed

    assert collection_seed(0) not in derive_seeds(0, 100)


@pytest.mark.parametrize(("env_id", "fragments"), [
    ("CliffWalkin-v1", ["NameNotFound", "closest registered: ['CliffWalking-v1'"]),
    ("shieldkit/CliffWalkng-v0", ["NameNotFound", "'shieldkit/CliffWalking-v0'"]),
    ("nowhere/CliffWalking-v0", ["NamespaceNotFound"]),
    ("CliffWalking-v9", ["VersionNotFound", "'CliffWalking-v1'"]),
    ("MiniGrid-NoSuchMap-v0", ["importing minigrid"]),
])
def test_an_unknown_environment_id_is_named_with_what_is_registered(env_id, fragments):
    """Gymnasium's NameNotFound & co. came through unwrapped, from inside a run."""
    from shieldkit.errors import InvalidInputError

    with pytest.raises(InvalidInputError) as info:
        compare(env_id, {"oracle": oracle_shield()}, seeds=1, episodes=1, progress=False)
    message = str(info.value)
    assert message.startswith(f"env == {env_id!r} is not a registered Gymnasium id")
    assert "shieldkit registers ['shieldkit/CliffWalking-v0'" in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
