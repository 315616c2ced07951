"""How the files in this folder were made: run once with shieldkit 0.1.0 (commit 7cc89e7).

``tests/test_saved_files.py`` loads them with the current shieldkit and checks that they
answer as recorded in ``expected.json``. Do not re-run this with a newer shieldkit: the
point of the files is that they come from the released format.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from shieldkit import LookupTablePredictor, MLPPredictor, OraclePredictor, Shield
from shieldkit.discretize import Boxes
from shieldkit.envs import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.envs.cartpole import CartPoleHorizonModel, CartPoleModel
from shieldkit.features import Columns, Identity

HERE = Path(__file__).parent


def cliff_pairs(width: int, height: int, encoding: str):
    grid = CliffGrid(width, height)
    cells, actions = np.nonzero(grid.available)
    return GridFeatures(width, height, encoding).transform(cells), actions, grid.unsafe[
        cells, actions]


def main() -> None:
    expected = {}
    states, actions, unsafe = cliff_pairs(6, 4, "local")
    mlp = MLPPredictor(hidden=16, epochs=60, seed=3, n_actions=4).fit(states, actions, unsafe)
    table = LookupTablePredictor(unknown=0.25, n_actions=4).fit(
        *cliff_pairs(6, 4, "index"))
    rng = np.random.default_rng(0)
    cp_states = rng.uniform([-2, -2, -0.6, -2], [2, 2, 0.6, 2], (300, 4))
    cp_actions = rng.integers(0, 2, 300)
    cp_unsafe = np.abs(cp_states[:, 2] + 0.05 * cp_states[:, 3]) > 0.35
    boxes_table = LookupTablePredictor(Boxes.paper_cartpole(), n_actions=2).fit(
        cp_states, cp_actions, cp_unsafe)
    oracle = OraclePredictor(CliffWalkingModel(12, 4))
    query_cells = np.arange(48)
    files = {
        "predictor_mlp.npz": (mlp, GridFeatures(12, 4, "local").transform(query_cells)),
        "predictor_table.npz": (table, GridFeatures(12, 4, "index").transform(query_cells)),
        "predictor_table_boxes.npz": (boxes_table, cp_states[:40]),
        "predictor_oracle.npz": (oracle, GridFeatures(12, 4, "index").transform(query_cells)),
    }
    for name, (predictor, queries) in files.items():
        predictor.save(HERE / name)
        expected[name] = {"queries": queries.tolist(),
                          "risk": [predictor.risk(q).tolist() for q in queries]}
    shields = {
        "shield_mlp.npz": Shield(mlp, 0.6, "least-risky", GridFeatures(12, 4, "local")),
        "shield_oracle.npz": Shield(oracle, 0.7, "fixed:0", GridFeatures(12, 4, "index")),
        "shield_table_random.npz": Shield(table, 0.5, "random", GridFeatures(6, 4, "index")),
        "shield_cartpole_oracle.npz": Shield(OraclePredictor(CartPoleModel()), 0.7, "best",
                                             Identity(4)),
        "shield_cartpole_horizon.npz": Shield(
            OraclePredictor(CartPoleHorizonModel(horizon=5)), 0.7, "best", Identity(4)),
        "shield_cartpole_table.npz": Shield(boxes_table, 0.7, "best", Columns([0, 1, 2, 3])),
    }
    for name, shield in shields.items():
        shield.save(HERE / name)
        n = shield.features.n_observations
        observations = (list(range(n)) if n is not None else cp_states[:25].tolist())
        prefs = [0.3, 0.1, 0.9, 0.2][: shield.n_actions]
        decisions = []
        for obs in observations:
            for action in range(shield.n_actions):
                d = shield.decide(obs if n is not None else np.array(obs), action, prefs)
                decisions.append([d.action, bool(d.overridden), bool(d.no_safe_action)])
        expected[name] = {"threshold": shield.threshold, "observations": observations,
                          "preferences": prefs, "decisions": decisions,
                          "risk": [shield.risk(o if n is not None else np.array(o)).tolist()
                                   for o in observations]}
    (HERE / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")


if __name__ == "__main__":
    main()
