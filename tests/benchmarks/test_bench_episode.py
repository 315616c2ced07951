"""A whole SARSA episode on Cliff Walking 12x4, shielded per backend against unshielded.

There is no agents module yet, so the episode loop is written here, minimal and tight:
tabular SARSA (alpha 0.1, gamma 0.99, epsilon-greedy over the available moves, epsilon
0.3), Q as a list of lists, the environment as the grid's transition table in Python
lists. The shielded loop gates every executed action with
``shield.decide(cell, a, preferences=Q[cell])``. Every round replays the same episode
(a fresh Q and the same pre-drawn random numbers), so the number of steps is fixed and
the report divides the episode's median by it: the per-step ratio shielded/unshielded.

The shield is not given the environment's action mask (that would leave the
precomputed path); a fallback that picks an unavailable move executes as "stay",
exactly as the environment does.
"""

from __future__ import annotations

import numpy as np
import pytest

from shieldkit import Shield
from shieldkit.features import DiscreteIndex
from tests.benchmarks.constants import EPISODE_GROUP, measure

ALPHA, GAMMA, EPSILON, MAX_STEPS = 0.1, 0.99, 0.3, 100


def make_episode(grid, shield=None, seed=0):
    """Return ``episode() -> steps``: one SARSA episode from the start cell."""
    next_cell, reward, _unsafe, terminal = grid.lists()
    available = [np.flatnonzero(row).tolist() for row in grid.available]
    n_cells, start = grid.n_cells, grid.start
    uniforms = np.random.default_rng(seed).random(4 * MAX_STEPS + 4).tolist()
    decide = shield.decide if shield is not None else None

    def episode() -> int:
        q = [[0.0] * 4 for _ in range(n_cells)]
        draws = iter(uniforms)

        def choose(cell):
            moves = available[cell]
            if next(draws) < EPSILON:
                action = moves[int(next(draws) * len(moves))]
            else:
                row = q[cell]
                action = moves[0]
                for m in moves:
                    if row[m] > row[action]:
                        action = m
            if decide is not None:
                action = decide(cell, action, preferences=q[cell]).action
            return action

        cell = start
        action = choose(cell)
        for step in range(1, MAX_STEPS + 1):
            nxt = next_cell[cell][action]
            done = terminal[cell][action]
            target = reward[cell][action]
            if done:
                q[cell][action] += ALPHA * (target - q[cell][action])
                return step
            nxt_action = choose(nxt)
            target += GAMMA * q[nxt][nxt_action]
            q[cell][action] += ALPHA * (target - q[cell][action])
            cell, action = nxt, nxt_action
        return MAX_STEPS

    return episode


def test_baseline_sarsa_unshielded(benchmark, grid):
    episode = make_episode(grid)
    steps = episode()
    assert measure(benchmark, EPISODE_GROUP, episode, baseline=True, steps=steps) == steps


SHIELDED = ("table-precomputed", "table-live", "oracle-precomputed", "oracle-live",
            "mlp-local-precomputed", "mlp-local-live")


@pytest.mark.parametrize("case", SHIELDED)
def test_sarsa_shielded(benchmark, grid, backends, case):
    """``-live``: ``precompute=False``; the table and the oracle then encode the cell with
    ``DiscreteIndex`` (cheap), the MLP with its ``GridFeatures`` map."""
    name, mode = case.rsplit("-", 1)
    backend = backends[name]
    features = backend.features
    if mode == "live" and name in ("table", "oracle"):
        features = DiscreteIndex(grid.n_cells)
    shield = Shield(backend.predictor, features=features, precompute=mode == "precomputed")
    episode = make_episode(grid, shield)
    steps = episode()
    shield.reset_stats()
    assert measure(benchmark, EPISODE_GROUP, episode, steps=steps) == steps
    if name != "mlp-local":  # exact shields always have a permitted move here
        stats = shield.stats
        assert stats.decisions > 0 and stats.no_safe_action == 0
