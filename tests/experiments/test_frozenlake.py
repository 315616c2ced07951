"""The FrozenLake reproduction on tiny configurations: files and layout, determinism, the
controlled setup's holes, the map facts, the CLI."""

import dataclasses
import json
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.toy_text.frozen_lake import MAPS, generate_random_map

from shieldkit._io import jsonable
from shieldkit.cli import main
from shieldkit.evaluation import METRICS
from shieldkit.experiments import reproduce
from shieldkit.experiments.configs import FROZEN_LAKE_MAPS
from shieldkit.experiments.frozenlake import trusted_counts
from shieldkit.experiments.frozenlake_env import (
    ControlledFrozenLake,
    FrozenLakeFactory,
    NeighbourFeatures,
    map_facts,
)
from shieldkit.experiments.reproduce import FrozenLakeConfig, run
from shieldkit.formal import IntervalRiskPredictor
from shieldkit.shield import Shield

TINY = FrozenLakeConfig(seeds=2, episodes=4, collect_episodes=30, hidden=16, epochs=100)
SHIELDS = {"none", "oracle", "winning-region", "delta-0.01", "delta-0.05", "delta-0.2",
           "delta-0.5", "budget-0.05", "budget-0.2", "budget-0.5", "learned-delta-0.05",
           "learned-delta-0.2", "learned-budget-0.2", "ca-mlp"}
#: Fields that hold wall time, not results.
TIMING = ("gate_us", "fit_seconds", "timings")


@pytest.fixture(scope="module")
def tiny():
    return run(TINY)


def _without_timing(data):
    if isinstance(data, dict):
        return {k: _without_timing(v) for k, v in data.items() if k not in TIMING}
    return data


def test_pipeline_writes_results_summary_and_figures(tiny, tmp_path):
    paths = tiny.write(tmp_path)
    data = json.loads(paths["results"].read_text())
    assert data["env"] == "frozenlake" and data["config"]["episodes"] == 4
    names = {f"{m}/{s}" for m, _ in TINY.maps for s in SHIELDS}
    assert set(data["shields"]) == names and set(data["summary"]) == names
    for metrics in data["shields"].values():  # the other reproductions' layout
        assert set(metrics) == set(METRICS)
        assert len(metrics["reward"]) == 2 and len(metrics["reward"][0]) == 4
    assert data["summary"]["8x8/budget-0.05"]["unsafe"]["all"]["welch_t"] is not None
    for name, _ in TINY.maps:
        facts = data["maps"][name]
        assert set(facts["guarantees"]) == SHIELDS
        assert facts["collected"]["unsafe"] > 0  # the controlled setup's cost is reported
        assert 0 <= facts["predictors"]["ca-mlp"]["recall"] <= 1
    # sure safety from a winning start: no fall, ever
    assert sum(map(sum, data["shields"]["8x8/winning-region"]["unsafe"])) == 0
    summary = paths["summary"].read_text()
    assert "## Winning regions" in summary and "| 8x8 | 64 | 10 | 28 | yes | yes |" in summary
    assert "with probability >= 1 - alpha over the collected data" in summary
    for key in ("figure", "curves_8x8", "curves_4x4", "curves_5x5"):
        assert paths[key].suffix == ".png" and paths[key].stat().st_size > 1000


def test_same_root_seed_same_results_json(tiny):
    def numbers(results):
        return _without_timing(json.loads(json.dumps(jsonable(results.to_dict()))))

    first = numbers(tiny)
    assert first == numbers(run(TINY))
    other = numbers(run(dataclasses.replace(TINY, root_seed=1, maps=TINY.maps[:1])))
    assert other["shields"]["8x8/none"] != first["shields"]["8x8/none"]


def test_winning_region_facts_of_the_maps():
    facts = {name: map_facts(rows, FrozenLakeFactory(rows).mdp())
             for name, rows in FROZEN_LAKE_MAPS}
    assert (facts["8x8"]["winning_states"], facts["8x8"]["states"]) == (28, 64)
    assert facts["8x8"]["start_winning"] and facts["8x8"]["goal_reachable_inside"]
    assert facts["4x4"]["start_winning"] and not facts["4x4"]["goal_reachable_inside"]
    assert facts["4x4"]["winning_states_reaching_goal"] == 0
    assert not facts["5x5"]["start_winning"]
    assert facts["5x5"]["winning_states_reaching_goal"] > 0
    assert facts["5x5"]["start_risk"] == pytest.approx(0.2, abs=1e-8)


def test_maps_are_gymnasiums():
    maps = dict(FROZEN_LAKE_MAPS)
    assert list(maps["8x8"]) == MAPS["8x8"] and list(maps["4x4"]) == MAPS["4x4"]
    assert list(maps["5x5"]) == generate_random_map(5, p=0.8, seed=109)


def test_controlled_setup_returns_to_start_after_a_hole():
    env = ControlledFrozenLake(["SFFF", "FHFH", "FFFH", "HFFG"], is_slippery=False)
    obs, _ = env.reset(seed=0)
    obs, _, terminated, _, info = env.step(1)  # down to 4
    assert (obs, terminated, info["unsafe"], info["cost"]) == (4, False, False, 0.0)
    obs, reward, terminated, truncated, info = env.step(2)  # right into the hole 5
    assert (obs, reward, terminated, truncated) == (0, 0.0, False, False)
    assert info["unsafe"] is True and info["cost"] == 1.0 and not info["goal"]
    assert env.s == 0
    for action in (1, 1, 2, 1, 2, 2):  # 4, 8, 9, 13, 14, 15: the goal
        obs, reward, terminated, _, info = env.step(action)
    assert (obs, reward, terminated, info["goal"], info["unsafe"]) == (15, 1.0, True, True,
                                                                        False)


def test_real_setup_ends_the_episode_in_a_hole():
    env = FrozenLakeFactory(("SFFF", "FHFH", "FFFH", "HFFG"), is_slippery=False)()
    env.reset(seed=0)
    env.step(1)
    obs, _, terminated, _, info = env.step(2)
    assert (obs, terminated, info["unsafe"], info["cost"]) == (5, True, True, 1.0)
    assert env.spec.max_episode_steps == 100


def test_controlled_setup_rejects_a_map_without_one_start():
    with pytest.raises(ValueError, match="exactly one start"):
        ControlledFrozenLake(["FFF", "FHG"])


def test_neighbour_features_see_holes_and_walls():
    features = NeighbourFeatures(["SFFF", "FHFH", "FFFH", "HFFG"])
    assert features.n_features == 8 and features.n_observations == 16
    # cell 1: left frozen, down a hole, right frozen, up the wall
    assert features(1).tolist() == [0, 0, 1, 0, 0, 0, 0, 1]
    assert NeighbourFeatures.from_config(features.to_config()) == features
    with pytest.raises(ValueError):
        features.transform([16])


def test_learned_bounds_answer_a_plain_shield():
    rows = ("SFFF", "FHFH", "FFFH", "HFFG")
    data = reproduce.frozenlake_data(dataclasses.replace(TINY, collect_episodes=50), rows)
    counts = trusted_counts(data, 16, 30)
    shield = Shield(IntervalRiskPredictor(counts, 0.05, 10, p_min=1 / 3).fit(), threshold=0.05)
    risk = shield.decide(0, 0, preferences=np.zeros(4)).risk
    assert np.isfinite(risk).all()  # the library's own check raised: every risk NaN
    untrusted = counts.visits.sum(axis=1) == 0
    assert (shield.predictor.risk_table_[untrusted] == 1.0).all()  # unknown: fail closed


@pytest.mark.parametrize("argv, message", [
    (["reproduce", "frozenlake", "--seeds", "0"], "argument --seeds: '0' is not an int >= 1"),
    (["reproduce", "frozenlake", "--episodes", "x"], "argument --episodes: 'x'"),
    (["reproduce", "frozenlake", "--jobs", "0"], "argument --jobs"),
    (["reproduce", "frozen"], "argument env: invalid choice: 'frozen'"),
])
def test_cli_rejects_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_cli_out_that_is_a_file_fails_before_computing(tmp_path, capsys):
    existing = tmp_path / "results.txt"
    existing.write_text("keep me")
    start = time.perf_counter()
    with pytest.raises(SystemExit):
        main(["reproduce", "frozenlake", "--out", str(existing)])
    assert time.perf_counter() - start < 1.0  # nothing was collected, fitted or trained
    assert "is an existing file" in capsys.readouterr().err
    assert existing.read_text() == "keep me"


@dataclasses.dataclass(frozen=True)
class _SmallFrozenLake(FrozenLakeConfig):
    """The CLI's defaults made small: one map, little data, a small MLP."""

    maps: tuple = TINY.maps[1:2]
    collect_episodes: int = 30
    hidden: int = 16
    epochs: int = 50


def test_cli_runs_frozenlake_and_prints_the_paths(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(reproduce, "FrozenLakeConfig", _SmallFrozenLake)
    code = main(["reproduce", "frozenlake", "--seeds", "2", "--episodes", "3", "--out",
                 str(tmp_path), "--jobs", "1", "--quiet"])
    out = capsys.readouterr().out
    assert code == 0
    assert f"results: {tmp_path / 'results.json'}" in out
    assert f"curves_4x4: {tmp_path / 'frozenlake_4x4_reward_unsafe.png'}" in out
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["config"]["episodes"] == 3 and len(data["seeds"]) == 2
    assert gym.make("FrozenLake-v1").spec.id == "FrozenLake-v1"  # nothing re-registered
