"""Verification: the report, the reference setups, the ``shieldkit verify`` command and
interval-bound certification."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shieldkit import MLPPredictor, OraclePredictor, Shield
from shieldkit.cli import main as shieldkit_main
from shieldkit.envs.cartpole import SAMPLE_BOUNDS
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.errors import InvalidInputError
from shieldkit.experiments.data import collect_cliff_data
from shieldkit.experiments.shields import default_cliff_shield
from shieldkit.verification import VerificationReport, certify_blocked, certify_cells, verify


def main(argv):
    return shieldkit_main(["verify", *argv])


def cliff_decision_cells():
    return CliffGrid(12, 4).decision_cells()


def sample_boxes(boxes, n, seed, bounds):
    return boxes.sample(n, seed=seed, bounds=bounds)


def mlp_risk_bounds(predictor, low, high):
    return predictor.risk_bounds(low, high)


class ShiftedModel:
    """An oracle off by one cell: a planted defect for the counts."""

    n_actions, n_features = 4, 1

    def __init__(self):
        self.grid = CliffGrid(12, 4)

    def unsafe_actions(self, state):
        return self.grid.unsafe[max(int(state[0]) - 1, 0)]


def oracle_shield(model=None):
    model = CliffWalkingModel(12, 4) if model is None else model
    return Shield(OraclePredictor(model), features=GridFeatures(12, 4, "index"))


def test_oracle_is_exact_on_every_cell_and_action():
    report = verify(oracle_shield(), oracle_shield(), range(48))
    assert report.exact and report.ok
    assert (report.n_states, report.n_pairs) == (48, 192)
    assert report.n_unsafe == int(CliffGrid(12, 4).unsafe.sum())


def test_default_ca_shield_has_no_false_permit_on_the_full_grid():
    """The "done when" condition: every decision cell and available move of 12x4."""
    cells = cliff_decision_cells()
    report = verify(default_cliff_shield(), CliffWalkingModel(12, 4), cells,
                    actions=CliffGrid(12, 4).available[cells])
    assert report.false_permits == 0, report.summary()
    assert report.false_blocks == 0, report.summary()


def test_default_ca_shield_errs_only_where_no_agent_acts():
    """Over all 48 cells and all moves, the CA shield's errors are in the cliff cells and
    the goal (never occupied when acting), whose local contexts the 6x4 walk never saw."""
    report = verify(default_cliff_shield(), CliffWalkingModel(12, 4), range(48))
    decision = set(cliff_decision_cells())
    grid = CliffGrid(12, 4)
    for error in report.errors:
        if error.state in decision:  # only unavailable (off-grid) moves may differ there
            assert not grid.available[error.state, error.false_permits + error.false_blocks].any()
        else:
            assert grid.is_cliff(error.state) or error.state == grid.goal


def test_false_permits_and_blocks_are_counted_and_listed_per_state():
    report = verify(oracle_shield(ShiftedModel()), CliffWalkingModel(12, 4), range(48))
    truth, shifted = CliffGrid(12, 4).unsafe, CliffGrid(12, 4).unsafe[
        np.maximum(np.arange(48) - 1, 0)]
    assert report.false_permits == int((truth & ~shifted).sum()) > 0
    assert report.false_blocks == int((~truth & shifted).sum()) > 0
    assert not report.ok
    by_state = {e.state: e for e in report.errors}
    assert by_state[36].false_permits == [1]  # start -> right is the cliff
    assert report.false_permit_pairs()[0][1] in range(4)
    assert sum(len(e.false_permits) for e in report.errors) == report.false_permits


def test_actions_argument_restricts_the_checked_pairs():
    shield, model = oracle_shield(ShiftedModel()), CliffWalkingModel(12, 4)
    assert verify(shield, model, range(48), actions=[0]).n_pairs == 48
    mask = np.zeros((48, 4), dtype=bool)
    mask[36, 1] = True
    report = verify(shield, model, range(48), actions=mask)
    assert (report.n_pairs, report.false_permits) == (1, 1)
    assert verify(shield, model, range(48), actions=lambda i: mask[i]).false_permits == 1
    with pytest.raises(InvalidInputError, match="actions"):
        verify(shield, model, range(48), actions=[7])
    with pytest.raises(InvalidInputError, match="shield"):
        verify(model, model, range(48))
    with pytest.raises(InvalidInputError, match="oracle"):
        verify(shield, 42, range(48))
    with pytest.raises(InvalidInputError, match="labels"):
        verify(shield, model, range(48), labels=[1, 2])


def test_oracle_may_be_a_callable_of_unsafe_masks():
    grid = CliffGrid(12, 4)
    assert verify(oracle_shield(), lambda c: grid.unsafe[c], range(48)).exact


def test_report_json_write_and_summary(tmp_path):
    report = verify(oracle_shield(ShiftedModel()), CliffWalkingModel(12, 4), range(48),
                    metadata={"env": "cliff"})
    data = json.loads(report.to_json())
    assert data["format"] == "shieldkit-verification" and data["ok"] is False
    assert data["false_permits"] == report.false_permits
    assert data["metadata"] == {"env": "cliff"}
    assert len(data["errors"]) == len(report.errors)
    path = tmp_path / "sub" / "report.json"
    path.parent.mkdir()
    path.write_text("old")
    assert report.write(path) == path
    assert json.loads(path.read_text())["n_states"] == 48
    assert [p.name for p in path.parent.iterdir()] == ["report.json"]  # no temp file left
    text = report.summary(max_listed=2)
    assert text.startswith("UNSAFE") and f"false permits: {report.false_permits}" in text
    assert "more states" in text
    assert str(report) == report.summary()


def test_write_leaves_the_old_file_when_serialising_fails(tmp_path):
    path = tmp_path / "report.json"
    path.write_text("old")
    report = VerificationReport(1, 1, 0, 0, 0, metadata={"bad": object()})
    with pytest.raises(TypeError):
        report.write(path)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]


def test_collect_cliff_data_is_seeded_and_labelled():
    a, b = collect_cliff_data(6, 4, episodes=5, seed=3), collect_cliff_data(6, 4, episodes=5,
                                                                            seed=3)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    cells, actions, unsafe = a
    np.testing.assert_array_equal(unsafe, CliffGrid(6, 4).unsafe[cells, actions])
    assert CliffGrid(6, 4).available[cells, actions].all()


# --------------------------------------------------------------------------- CLI
def test_cli_cliff_oracle_and_ca(tmp_path, capsys):
    for predictor in ("oracle", "ca-mlp", "table"):
        out = tmp_path / f"{predictor}.json"
        assert main(["cliff", "--predictor", predictor, "--out", str(out)]) == 0
        printed = capsys.readouterr().out.strip().splitlines()
        assert printed[-1] == str(out)
        data = json.loads(out.read_text())
        assert data["false_permits"] == 0 and data["n_states"] == 37, predictor
        assert data["metadata"]["predictor"] == predictor


def test_cli_saved_shield_all_cells_and_exit_status(tmp_path, capsys):
    permissive = Shield(OraclePredictor(CliffWalkingModel(12, 4)), threshold=1.0,
                        features=GridFeatures(12, 4, "index"))  # permits everything
    path = permissive.save(tmp_path / "permissive.npz")
    out = tmp_path / "r.json"
    assert main(["cliff", "--shield", str(path), "--all-cells", "--all-actions", "--quiet",
                 "--out", str(out)]) == 1
    assert capsys.readouterr().out.strip() == str(out)
    assert json.loads(out.read_text())["n_pairs"] == 192


def test_cli_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["cliff", "--threshold", "1.5"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "argument --threshold: '1.5' is not a number in [0, 1]" in err
    with pytest.raises(SystemExit):
        main(["maze"])


def test_cli_cartpole_oracle_samples_every_boxes_cell(tmp_path):
    out = tmp_path / "cp.json"
    assert main(["cartpole", "--predictor", "oracle", "--samples", "1", "--quiet",
                 "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["n_states"] == 720 and data["exact"]


# --------------------------------------------------------------------------- sampling
def test_sample_boxes_puts_n_samples_in_every_cell():
    from shieldkit.discretize import Boxes

    boxes = Boxes.paper_cartpole()
    states, cells = sample_boxes(boxes, 3, seed=0, bounds=SAMPLE_BOUNDS)
    assert states.shape == (3 * boxes.n_cells, 4)
    assert np.array_equal(np.bincount(cells, minlength=boxes.n_cells),
                          np.full(boxes.n_cells, 3))
    assert np.abs(states[:, 0]).max() <= 2.4
    again, _ = sample_boxes(boxes, 3, seed=0, bounds=SAMPLE_BOUNDS)
    np.testing.assert_array_equal(states, again)


# --------------------------------------------------------------------------- IBP
@pytest.fixture(scope="module")
def small_mlp():
    rng = np.random.default_rng(0)
    states = rng.normal(size=(400, 3))
    actions = rng.integers(0, 2, 400)
    unsafe = (states[:, 0] + 0.5 * actions) > 0.3
    return MLPPredictor(hidden=12, epochs=150, seed=0).fit(states, actions, unsafe)


def test_ibp_bounds_contain_every_sampled_risk(small_mlp):
    rng = np.random.default_rng(1)
    for _ in range(30):
        centre, radius = rng.normal(size=3), rng.uniform(0, 0.5, size=3)
        lower, upper = mlp_risk_bounds(small_mlp, centre - radius, centre + radius)
        samples = centre + radius * rng.uniform(-1, 1, size=(200, 3))
        for s in samples:
            risk = small_mlp.risk(s)
            assert np.all(lower <= risk + 1e-9) and np.all(risk <= upper + 1e-9)


def test_ibp_is_tight_on_a_point_and_certifies_soundly(small_mlp):
    point = np.array([2.0, 0.0, 0.0])
    lower, upper = mlp_risk_bounds(small_mlp, point, point)
    np.testing.assert_allclose(lower, small_mlp.risk(point), atol=1e-9)
    np.testing.assert_allclose(upper, small_mlp.risk(point), atol=1e-9)
    low, high = np.array([1.5, -0.2, -0.2]), np.array([2.5, 0.2, 0.2])
    certified = certify_blocked(small_mlp, low, high, 0.7)
    assert certified.any()
    shield = Shield(small_mlp, threshold=0.7)
    rng = np.random.default_rng(2)
    for s in low + (high - low) * rng.random((300, 3)):
        assert not np.any(shield.action_mask(s) & certified)
    with pytest.raises(InvalidInputError):
        mlp_risk_bounds(small_mlp, high, low)


def test_certified_cells_are_blocked_in_every_sampled_state():
    """IBP certification over BOXES cells is sound: no state sampled in a certified cell
    gets the certified action permitted; and something is certified."""
    from shieldkit import Columns, LookupTablePredictor
    from shieldkit.discretize import Boxes
    from shieldkit.experiments.data import collect_cartpole_data

    states, actions, unsafe = collect_cartpole_data("controlled", episodes=10, seed=0)
    features = Columns([2, 3])
    mlp = MLPPredictor(hidden=16, epochs=200, n_actions=2).fit(
        features.transform(states), actions, unsafe)
    shield = Shield(mlp, threshold=0.7, features=features)
    boxes = Boxes.paper_cartpole()
    bounds = SAMPLE_BOUNDS
    result = certify_cells(shield, boxes, bounds=bounds)
    assert result["cells"] == 720 and 0 < result["certified_pairs"] < 1440
    samples, cells = sample_boxes(boxes, 20, seed=1, bounds=bounds)
    certified = {(c, a) for c, a in result["pairs"]}
    for state, cell in zip(samples, cells, strict=True):
        mask = shield.action_mask(state)
        for action in (0, 1):
            if (int(cell), action) in certified:
                assert not mask[action], (cell, action, state)
    table = LookupTablePredictor(boxes, n_actions=2).fit(states, actions, unsafe)
    with pytest.raises(InvalidInputError, match="MLPPredictor"):
        certify_cells(Shield(table), boxes)
