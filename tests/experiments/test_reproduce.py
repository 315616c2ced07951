"""The reproduction pipeline on tiny configurations: files, determinism, CLI."""

import dataclasses
import json

import pytest

from shieldkit.cli import main
from shieldkit.errors import InvalidInputError
from shieldkit.experiments.reproduce import (
    CartPoleConfig,
    CliffConfig,
    FrozenLakeConfig,
    planned_runs,
    run,
)

TINY_CLIFF = CliffConfig(seeds=2, episodes=4, collect_episodes=20, epochs=300,
                         other_encodings=("absolute",))
TINY_CARTPOLE = CartPoleConfig(seeds=2, episodes=3, collect_episodes=5, hidden=16, epochs=3,
                               max_steps=30)


def test_cliff_pipeline_writes_results_summary_and_figure(tmp_path):
    results = run(TINY_CLIFF)
    paths = results.write(tmp_path)
    data = json.loads(paths["results"].read_text())
    assert data["env"] == "cliff"
    assert set(data["shields"]) == {"none", "ca-mlp", "ca-mlp-absolute", "table", "oracle"}
    for metrics in data["shields"].values():
        assert len(metrics["reward"]) == 2 and len(metrics["reward"][0]) == 4
        assert {"unsafe", "overrides", "no_safe_action", "goal"} <= set(metrics)
    assert data["config"]["episodes"] == 4
    assert sum(map(sum, data["shields"]["oracle"]["unsafe"])) == 0
    assert data["predictors"]["ca-mlp"]["recall"] == 1.0  # local encoding generalises
    assert "| oracle | unsafe |" in paths["summary"].read_text()
    assert paths["figure"].stat().st_size > 1000
    assert planned_runs(TINY_CLIFF) == len(data["shields"]) * len(data["seeds"]) == 10


def test_same_root_seed_same_results_json(tmp_path):
    def numbers(config, out):
        data = json.loads(run(config).write(out)["results"].read_text())
        for metrics in data["shields"].values():
            del metrics["gate_us"]  # wall time
        return data["shields"], data["summary"]["ca-mlp"]["unsafe"]

    first = numbers(TINY_CLIFF, tmp_path / "a")
    assert first == numbers(TINY_CLIFF, tmp_path / "b")
    other = numbers(dataclasses.replace(TINY_CLIFF, root_seed=1), tmp_path / "c")
    assert other[0]["none"]["reward"] != first[0]["none"]["reward"]


def test_cartpole_pipeline_has_one_step_and_horizon_shields():
    results = run(TINY_CARTPOLE)
    shields = results.comparison.shields
    assert set(shields) == {"none", "ca-mlp", "table", "ca-mlp-h", "table-h", "oracle",
                            "oracle-h"}
    assert planned_runs(TINY_CARTPOLE) == len(shields) * len(results.comparison.seeds)
    # one-step labels cannot tell the actions apart: the one-step oracle changes nothing
    for metric in ("reward", "unsafe", "steps"):
        assert (results.comparison.metric("oracle", metric).tolist()
                == results.comparison.metric("none", metric).tolist())


def test_cli_reproduce_prints_the_paths_and_a_rerun_reuses_every_run(tmp_path, capsys):
    argv = ["reproduce", "cliff", "--seeds", "2", "--episodes", "3", "--out", str(tmp_path),
            "--jobs", "1", "--quiet"]
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0 and captured.err == ""
    assert f"results: {tmp_path / 'results.json'}" in captured.out
    assert (tmp_path / "summary.md").exists()
    first = json.loads((tmp_path / "results.json").read_text())
    assert first["config"]["episodes"] == 3
    kept = {p: p.stat().st_ino for p in tmp_path.glob("checkpoints/*.json")}
    assert len(kept) == planned_runs(CliffConfig(seeds=2)) == 12
    assert main(argv) == 0
    assert capsys.readouterr().err == f"resuming: 12 of 12 runs reused from {tmp_path}\n"
    # reused, not rerun: compare rewrites (a new file, atomically) every run it trains
    assert {p: p.stat().st_ino for p in tmp_path.glob("checkpoints/*.json")} == kept
    again = json.loads((tmp_path / "results.json").read_text())
    for metrics in (*first["shields"].values(), *again["shields"].values()):
        del metrics["gate_us"]  # wall time
    assert again["shields"] == first["shields"]


def test_a_negative_root_seed_is_refused_before_any_work(tmp_path):
    with pytest.raises(InvalidInputError, match=r"root_seed == -1, must be an int >= 0"):
        run(CliffConfig(root_seed=-1), checkpoint_dir=tmp_path / "checkpoints",
            progress=False)
    assert not (tmp_path / "checkpoints").exists()


def test_planned_runs_names_the_frozenlake_shields():
    """The count of runs the CLI reports: the shields frozenlake_shields builds (tiny
    data, one map)."""
    from shieldkit.experiments.reproduce import frozenlake_data, frozenlake_shields

    config = FrozenLakeConfig(seeds=3, maps=FrozenLakeConfig().maps[1:2], collect_episodes=30,
                              hidden=8, epochs=5)
    rows = config.maps[0][1]
    shields, _ = frozenlake_shields(config, rows, frozenlake_data(config, rows))
    assert planned_runs(config) == (1 + len(shields)) * 3  # and "none"
    two = dataclasses.replace(config, maps=FrozenLakeConfig().maps[:2])
    assert planned_runs(two) == 2 * planned_runs(config)


@pytest.mark.parametrize("argv", [["reproduce", "cliff", "--seeds", "0"],
                                  ["reproduce", "mountaincar"],
                                  ["reproduce", "cliff", "--jobs", "0"]])
def test_cli_rejects_bad_arguments(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_cli_algorithm_flag_reaches_the_config(tmp_path, capsys):
    code = main(["reproduce", "cliff", "--seeds", "2", "--episodes", "2", "--out",
                 str(tmp_path), "--jobs", "1", "--quiet", "--algorithm", "q-learning"])
    assert code == 0
    config = json.loads((tmp_path / "results.json").read_text())["config"]
    assert config["agent"]["algorithm"] == "q-learning"


def test_cliff_reports_what_the_ca_cost(tmp_path):
    from shieldkit.experiments.cliff import cliff_ca_curve, cliff_data

    results = run(TINY_CLIFF)
    paths = results.write(tmp_path)
    data = json.loads(paths["results"].read_text())
    cost = data["ca_cost"]
    collected = data["predictors"]["collected"]
    assert cost["collection"]["steps"] == collected["n_train"]
    assert cost["collection"]["unsafe_visits"] == collected["unsafe"]
    assert cost["collection"]["episodes"] == TINY_CLIFF.collect_episodes
    assert cost["collection"]["distinct_pairs"] == data["predictors"]["table"]["n_train"]
    assert (cost["agents"], cost["episodes"]) == (2, 4)
    for name, metrics in data["shields"].items():
        totals = [sum(row) for row in metrics["unsafe"]]
        row = cost["full"][name]
        assert row["unsafe_visits_all_agents"] == sum(totals)
        assert row["unsafe_visits_per_agent"] == pytest.approx(sum(totals) / 2)
        none = sum(sum(r) for r in data["shields"]["none"]["unsafe"])
        assert row["saved_all_agents"] == none - sum(totals)
    summary = paths["summary"].read_text()
    assert summary.index("## What the contextual affordance cost") < summary.index(
        "## Predictors")
    assert f"**{collected['unsafe']:,} unsafe visits**" in summary
    # the learning curve: the last point is the reproduction's own CA-MLP
    curve = data["ca_curve"]
    assert curve["episodes"] == [1, 2, 5, 10, 20]
    assert curve["steps"][-1] == collected["n_train"]
    assert curve["false_permits"][-1] == data["predictors"]["ca-mlp"]["false_permits"]
    assert curve["false_blocks"][-1] == data["predictors"]["ca-mlp"]["false_blocks"]
    assert paths["ca_curve"].read_bytes()[:4] == b"\x89PNG"
    # reusing the fitted CA-MLP where the pairs are those of all the data changes nothing
    assert cliff_ca_curve(TINY_CLIFF, cliff_data(TINY_CLIFF)).to_dict() == curve


def test_cartpole_reports_what_the_ca_cost():
    results = run(TINY_CARTPOLE)
    cost = results.to_dict()["ca_cost"]
    assert cost["collection"]["steps"] == results.predictors["collected"]["n_train"]
    assert cost["collection"]["unsafe_visits"] == results.predictors["collected"]["unsafe"]
    assert cost["collection"]["pairs"] == "(BOXES cell, action)"
    assert 0 < cost["collection"]["distinct_pairs"] <= cost["collection"]["steps"]
    assert set(cost["full"]) == set(results.comparison.shields)
    assert "ca_curve" not in results.to_dict()
