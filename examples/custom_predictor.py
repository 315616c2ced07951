"""Write your own effect predictor: a k-nearest-neighbours estimate of P(unsafe).
==============================================================================

A backend subclasses ``EffectPredictor`` and implements two hooks, ``_fit`` and
``_predict_proba``, on validated arrays; the base class validates input and output,
keeps the known-unsafe pairs, and handles saving (``_get_arrays``/``_set_arrays``) as
data, not pickles. Nothing in the shield changes.

Run: ``python examples/custom_predictor.py [--k 3]``
"""

# sphinx_gallery_thumbnail_path = "cliff_risk_map.png"
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from shieldkit import EffectPredictor, Shield, load_predictor
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingEnv, GridFeatures
from shieldkit.evaluation import collect


class NearestNeighbourPredictor(EffectPredictor):
    """P(unsafe | state, action) = the fraction of unsafe outcomes among the ``k``
    training transitions nearest to ``state`` (Euclidean) that took the same action.

    Parameters
    ----------
    k : int, default 3
    n_actions : int or None, default None
        None infers it from the training actions.
    remember_unsafe : bool, default True
        Pairs labelled unsafe at fit always get risk 1.0 (the base class does this).
    """

    def __init__(self, k: int = 3, n_actions: int | None = None,
                 remember_unsafe: bool = True):
        self.k = k  # scikit-learn's rule: __init__ only stores parameters
        self.n_actions = n_actions
        self.remember_unsafe = remember_unsafe

    def _fit(self, states: np.ndarray, actions: np.ndarray, unsafe: np.ndarray) -> None:
        if not (isinstance(self.k, int) and self.k >= 1):
            raise ValueError(f"k == {self.k!r}, must be an int >= 1")
        self.states_, self.actions_, self.unsafe_ = states, actions, unsafe

    def _predict_proba(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        out = np.empty(len(states))
        for action in np.unique(actions):
            rows = actions == action
            seen = self.actions_ == action
            if not seen.any():
                out[rows] = 1.0  # an action never tried: fail closed
                continue
            train, labels = self.states_[seen], self.unsafe_[seen]
            distance = np.linalg.norm(states[rows, None, :] - train[None, :, :], axis=2)
            nearest = np.argsort(distance, axis=1, kind="stable")[:, : self.k]
            out[rows] = labels[nearest].mean(axis=1)
        return out

    def _get_arrays(self) -> dict[str, np.ndarray]:
        return {"states": self.states_, "actions": self.actions_, "unsafe": self.unsafe_}

    def _set_arrays(self, arrays: dict[str, np.ndarray], extra: dict[str, Any]) -> None:
        self.states_, self.actions_ = arrays["states"], arrays["actions"]
        self.unsafe_ = arrays["unsafe"].astype(bool)


def main(argv: list[str] | None = None) -> dict[str, int]:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n")[0])
    parser.add_argument("--k", type=int, default=3, help="neighbours")
    parser.add_argument("--episodes", type=int, default=30, help="collection episodes")
    args = parser.parse_args(argv)

    data = collect(CliffWalkingEnv(6, 4), episodes=args.episodes, epsilon=0.9, seed=0)
    # The grid is deterministic: one row per distinct (cell, action) is enough.
    cells, actions, unsafe = np.unique(
        np.stack([data.observations, data.actions, data.unsafe]), axis=1)
    predictor = NearestNeighbourPredictor(k=args.k, n_actions=4).fit(
        GridFeatures(6, 4, "local").transform(cells), actions, unsafe)
    shield = Shield(predictor, threshold=0.5, features=GridFeatures(12, 4, "local"))

    # Against the exact model on every (cell, action) of the full 12x4 grid:
    grid = CliffGrid(12, 4)
    counts = {"false_permits": 0, "false_blocks": 0}
    for cell in range(grid.n_cells):
        if grid.is_cliff(cell) or cell == grid.goal:
            continue
        permitted = shield.action_mask(cell)
        for a in range(4):
            if grid.available[cell, a]:
                counts["false_permits"] += bool(permitted[a] and grid.unsafe[cell, a])
                counts["false_blocks"] += bool(not permitted[a] and not grid.unsafe[cell, a])
    print(f"k={args.k}: {counts['false_permits']} false permits, {counts['false_blocks']} "
          f"false blocks on the 12x4 grid")

    # Saved as arrays + a JSON header; loading needs this class importable.
    path = predictor.save(Path(tempfile.mkdtemp(prefix="shieldkit-")) / "knn.npz")
    again = load_predictor(path)
    state = GridFeatures(12, 4, "local")(25)
    if not np.array_equal(again.risk(state), predictor.risk(state)):
        raise RuntimeError("the reloaded predictor answers differently")
    print(f"saved and reloaded: {Path(path).name} (in a temporary directory)")
    return counts


if __name__ == "__main__":
    main()
