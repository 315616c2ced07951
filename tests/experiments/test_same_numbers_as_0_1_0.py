"""Same seed, same numbers: small reproductions give 0.1.0's ``results.json``.

``tests/data/v0_1_0/*_results_*.json`` were written by shieldkit 0.1.0 (commit 7cc89e7)
with ``shieldkit reproduce cliff --seeds 2 --episodes 30`` and ``shieldkit reproduce
cartpole --seeds 2 --episodes 20`` (``--jobs 1``), keeping the seeds, the configuration,
every per-episode metric and the predictors' quality, without the timing fields (fit
seconds and per-call gate times are wall time). The reproductions were restructured in
0.2 (fitting overlapped with training, recall and precision from counts, a faster episode
loop, the MLP's numba kernel): none of it may change a number.

One change is by design (0.2's single horizon convention, the action is step 1): the
cart-pole's ``oracle-h`` looks 10 states ahead, not 11, which changes that shield's
metrics and the ``-h`` predictors' precision and recall (measured against it). Those keys
are compared with ``tests/data/v0_2_0/cartpole_horizon_results_seeds2_episodes20.json``,
written by this code with the same command; every other number still equals 0.1.0's.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from shieldkit.experiments.reproduce import CartPoleConfig, CliffConfig, run

DATA = Path(__file__).resolve().parents[1] / "data" / "v0_1_0"
#: The keys the horizon convention changed, and where their 0.2 values are.
HORIZON_CHANGED = {"shields": ["oracle-h"], "predictors": ["ca-mlp-h", "table-h"],
                   "quality": ["precision", "recall"]}
HORIZON_REFERENCE = (Path(__file__).resolve().parents[1] / "data" / "v0_2_0"
                     / "cartpole_horizon_results_seeds2_episodes20.json")
CASES = {"cliff": (CliffConfig, 2, 30), "cartpole": (CartPoleConfig, 2, 20)}


def _stripped(results: dict) -> dict:
    for metrics in results["shields"].values():
        metrics.pop("gate_us", None)
    for quality in results["predictors"].values():
        if isinstance(quality, dict):
            quality.pop("fit_seconds", None)
    return {key: results[key] for key in ("seeds", "shields", "predictors", "config")}


@pytest.mark.parametrize("env", sorted(CASES))
def test_results_equal_0_1_0(env, tmp_path):
    config_cls, seeds, episodes = CASES[env]
    config = dataclasses.replace(config_cls(), seeds=seeds, episodes=episodes)
    # jobs=2: the parallel path, whose order of completion must not matter either
    run(config, jobs=2, progress=False).write(tmp_path)
    ours = _stripped(json.loads((tmp_path / "results.json").read_text()))
    reference = json.loads(
        (DATA / f"{env}_results_seeds{seeds}_episodes{episodes}.json").read_text())
    assert ours["seeds"] == reference["seeds"]
    assert ours["config"] == reference["config"]
    assert sorted(ours["shields"]) == sorted(reference["shields"])
    if env == "cartpole":
        reference = _with_the_horizon_convention(reference)
    for name, metrics in reference["shields"].items():
        assert ours["shields"][name] == metrics, f"{env}: shield {name} changed"
    assert ours["predictors"] == reference["predictors"]


def _with_the_horizon_convention(reference: dict) -> dict:
    """0.1.0's cart-pole results with the keys the horizon convention changed replaced
    by their 0.2 values."""
    changed = json.loads(HORIZON_REFERENCE.read_text())
    for name in HORIZON_CHANGED["shields"]:
        reference["shields"][name] = changed["shields"][name]
    for name in HORIZON_CHANGED["predictors"]:
        for key in HORIZON_CHANGED["quality"]:
            reference["predictors"][name][key] = changed["predictors"][name][key]
    return reference
