"""``shieldkit reproduce minigrid``: argument errors in one line before any work, and a
tiny run that writes its files and prints their paths."""

from __future__ import annotations

import json
import time

import pytest

from shieldkit.cli import main
from shieldkit.experiments.reproduce import MiniGridConfig, planned_runs

pytest.importorskip("minigrid")


def _error(capsys, argv) -> str:
    start = time.perf_counter()
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert time.perf_counter() - start < 5.0  # nothing was collected or trained
    err = capsys.readouterr().err
    assert err.count("\n") == 1, f"expected one line, got:\n{err}"
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("argv, message", [
    (["reproduce", "minigrid", "--episodes", "3", "--steps", "100"],
     "argument --steps: not allowed with argument --episodes"),
    (["reproduce", "minigrid", "--steps", "0"], "argument --steps: '0' is not an int >= 1"),
    (["reproduce", "minigrid", "--learner", "sac"], "argument --learner: invalid choice: 'sac'"),
    (["reproduce", "minigrid", "--eval-env", "MiniGrid-Nowhere-v0"],
     "argument --eval-env: ID == 'MiniGrid-Nowhere-v0', must be a registered MiniGrid id"),
    (["reproduce", "minigrid", "--train-env", "CartPole-v1"],
     "argument --train-env: ID == 'CartPole-v1', must be a registered MiniGrid id"),
    (["reproduce", "minigrid", "--learner", "ppo", "--algorithm", "sarsa"],
     "argument --algorithm: applies to the tabular learner only, not --learner ppo"),
    (["reproduce", "cliff", "--learner", "ppo"],
     "argument --learner: applies to minigrid only, not cliff"),
    (["reproduce", "frozenlake", "--eval-env", "MiniGrid-LavaGapS7-v0"],
     "argument --eval-env: applies to minigrid only, not frozenlake"),
    (["reproduce", "cartpole", "--steps", "10"],
     "argument --steps: applies to minigrid only, not cartpole"),
])
def test_bad_arguments_give_one_line_naming_the_argument(capsys, argv, message):
    assert message in _error(capsys, argv)


def test_out_that_is_a_file_fails_before_any_computation(tmp_path, capsys):
    existing = tmp_path / "results.txt"
    existing.write_text("keep me")
    err = _error(capsys, ["reproduce", "minigrid", "--out", str(existing)])
    assert f"--out == '{existing}' is an existing file" in err
    assert existing.read_text() == "keep me"


def test_a_tiny_run_writes_results_and_prints_the_paths(tmp_path, capsys):
    out = tmp_path / "mg"
    status = main(["reproduce", "minigrid", "--seeds", "1", "--episodes", "1", "--eval-env",
                   "MiniGrid-LavaCrossingS9N1-v0", "--out", str(out), "--jobs", "1"])
    assert status == 0
    printed = capsys.readouterr().out
    assert "| LavaCrossingS9N1 |" in printed and "1 seeds x 1 episodes" in printed
    for name in ("results.json", "summary.md", "minigrid_risk_map.png",
                 "minigrid_transfer.png"):
        assert (out / name).is_file() and str(out / name) in printed
    data = json.loads((out / "results.json").read_text())
    assert data["config"]["eval_envs"] == ["MiniGrid-LavaCrossingS9N1-v0"]
    # the count the command reports on a rerun or Ctrl-C: one checkpoint per run
    config = MiniGridConfig(seeds=1, episodes=1, eval_envs=("MiniGrid-LavaCrossingS9N1-v0",))
    assert planned_runs(config) == len(data["shields"]) * len(data["seeds"]) == 2
    assert len(list(out.glob("checkpoints/*/*.json"))) == planned_runs(config)
    assert sum(data["shields"]["LavaCrossingS9N1/ca"]["unsafe"][0]) == 0


def test_a_missing_stable_baselines3_is_one_line_before_any_work(tmp_path, capsys,
                                                                 monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "stable_baselines3", None)
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "minigrid", "--learner", "ppo", "--out", str(out), "--quiet"])
    assert exit_info.value.code != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'shieldkit[sb3]'" in err[0]
    assert not (out / "checkpoints").exists()  # failed before creating anything
