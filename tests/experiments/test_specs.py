"""The specifications reproduction on tiny configurations: through the CLI into a
folder, every row in results.json, determinism, and the guarantees on deterministic
maps (the product shields never violate; the unsafe-set shield does, on a formula it
cannot express)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from shieldkit._io import jsonable
from shieldkit.cli import main
from shieldkit.errors import InvalidInputError
from shieldkit.experiments.configs import SPEC_CASES, SpecCase, SpecsConfig
from shieldkit.experiments.reproduce import planned_runs, run
from shieldkit.experiments.specs import case_models, goal_probability, shield_names

ROWS = ("none", "unsafe-set", "winning-region", "delta-0.05", "budget-0.1")
#: Deterministic models, delta 0 and unbounded: the product shields' guarantee is sure.
SURE = SpecsConfig(
    seeds=2, episodes=40, delta=0.0, delta_horizon=None, budget=0.0,
    cases=(SpecCase("lake", "frozenlake", "G (goal -> O checkpoint)",
                    (("checkpoint", ((0, 3),)),), ("SFFF", "FHFH", "FFFH", "HFFG"),
                    slippery=False),
           SPEC_CASES[2]))
TINY = SpecsConfig(seeds=2, episodes=6)


def _numbers(results):
    """results.json's content without the wall times (NaN as JSON writes it)."""
    def drop(data):
        if isinstance(data, dict):
            return {k: drop(v) for k, v in data.items() if k not in ("gate_us", "timings")}
        return data

    return drop(json.loads(json.dumps(jsonable(results.to_dict()))))


def test_the_cli_writes_every_row_and_a_rerun_reuses_every_run(tmp_path, capsys):
    argv = ["reproduce", "specs", "--seeds", "2", "--episodes", "6", "--out", str(tmp_path),
            "--jobs", "1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "## lake-checkpoint:" in out and "## Guarantees" not in out  # the key tables
    assert f"figure: {tmp_path / 'specs_reward_violations.png'}" in out
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["env"] == "specs" and data["config"]["episodes"] == 6
    names = {f"{case.name}/{row}" for case in SPEC_CASES for row in ROWS}
    assert set(data["shields"]) == names and set(data["summary"]) == names
    for metrics in data["shields"].values():
        assert len(metrics["unsafe"]) == 2 and len(metrics["unsafe"][0]) == 6
    for case in SPEC_CASES:
        facts = data["cases"][case.name]
        assert set(facts["guarantees"]) == set(facts["key"]) == set(ROWS)
        assert facts["facts"]["product_states"] > 0
    assert "| unsafe-set | for ever, the unsafe set only |" in (
        tmp_path / "summary.md").read_text()
    assert (tmp_path / "specs_reward_violations.png").stat().st_size > 10_000
    total = planned_runs(dataclasses.replace(SpecsConfig(), seeds=2, episodes=6))
    assert total == len(ROWS) * 2 * len(SPEC_CASES)
    assert len(list(tmp_path.glob("checkpoints/*/*.json"))) == total
    assert main(argv) == 0
    assert capsys.readouterr().err == f"resuming: {total} of {total} runs reused from {tmp_path}\n"


def test_same_root_seed_same_numbers():
    first = _numbers(run(TINY))
    assert first == _numbers(run(TINY))
    other = _numbers(run(dataclasses.replace(TINY, root_seed=1)))
    assert other["shields"]["lake-checkpoint/none"] != first["shields"]["lake-checkpoint/none"]


@pytest.fixture(scope="module")
def sure():
    return run(SURE)


def test_the_product_shields_keep_the_specification_where_they_promise_it(sure):
    """Deterministic lake and cliff, start winning: zero violations under the product's
    winning region, delta 0 (unbounded) and budget 0."""
    for name, result in sure.cases.items():
        assert result.facts["start_winning"], name
        for row in ("winning-region", "delta-0", "budget-0"):
            assert result.comparison.metric(row, "unsafe").sum() == 0, (name, row)
            assert result.guarantees[row]["bound"] == 0.0


def test_the_unsafe_set_shield_violates_a_formula_it_cannot_express(sure):
    lake = sure.cases["lake"].comparison
    assert lake.metric("unsafe-set", "unsafe").sum() > 0
    for name, result in sure.cases.items():
        unsafe = result.comparison.metric("unsafe-set", "unsafe")
        # every violation is the formula's: the shield keeps the (winning) start out of
        # the holes and the cliff, and each one is an episode reaching the goal too early
        assert (unsafe <= result.comparison.metric("unsafe-set", "goal")).all(), name


def test_goal_probability_by_hand():
    """The 4x4 lake without slips: the goal is 6 moves from the start; through the
    checkpoint (0, 3) it is 8 (right x3, back left, down x3 by column 2, right)."""
    models = case_models(SURE.cases[0])
    assert goal_probability(models.plain, 6)[0] == 1.0
    assert goal_probability(models.plain, 5)[0] == 0.0
    start = models.product.start(0)
    assert goal_probability(models.product, 8)[start] == 1.0
    assert goal_probability(models.product, 7)[start] == 0.0
    # only through the checkpoint: without it every way ends in a violation
    assert goal_probability(models.product, 8, np.zeros_like(models.product.available)
                            )[start] == 0.0


def test_bad_cases_are_named():
    with pytest.raises(InvalidInputError, match="env == 'maze'"):
        run(dataclasses.replace(TINY, cases=(SpecCase("x", "maze", "G !p"),)))
    twice = dataclasses.replace(TINY, cases=(SPEC_CASES[0], SPEC_CASES[0]))
    with pytest.raises(InvalidInputError, match="repeat"):
        run(twice)
    assert shield_names(SURE) == ["none", "unsafe-set", "winning-region", "delta-0",
                                  "budget-0"]
