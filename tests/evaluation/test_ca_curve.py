"""The CA learning curve on a tiny Cliff Walking case: lookup tables on the local
encoding, learned in a 4x2 grid and verified on a 6x2 grid, whose errors follow from
which (features, action) pairs the first k episodes saw."""

from __future__ import annotations

import pytest

from shieldkit import LookupTablePredictor, Shield
from shieldkit.envs import CliffGrid, CliffWalkingEnv, CliffWalkingModel, GridFeatures
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.ca_curve import CALearningCurve, ca_learning_curve
from shieldkit.evaluation.dataset import collect_transitions
from shieldkit.evaluation.figures import new_figure
from shieldkit.verification import verify

CONTROLLED, FULL = (4, 2), (6, 2)


def _data():
    return collect_transitions(CliffWalkingEnv(*CONTROLLED), "random", episodes=4, seed=2,
                               max_steps=6)


def _curve(unknown, episodes=(1, 2, 3, 4)):
    grid = CliffGrid(*FULL)
    cells = grid.decision_cells()
    model = CliffWalkingModel(*FULL)
    local = GridFeatures(*CONTROLLED, "local")

    def fit(subset):
        table = LookupTablePredictor(_local_boxes(), unknown=unknown, n_actions=4)
        table.fit(local.transform(subset.observations), subset.actions, subset.unsafe)
        return Shield(table, features=GridFeatures(*FULL, "local"))

    return ca_learning_curve(_data(), fit,
                             lambda s: verify(s, model, cells, actions=grid.available[cells]),
                             episodes=list(episodes))


def _local_boxes():
    from shieldkit.discretize import Boxes

    return Boxes(low=[-0.5] * 4, high=[2.5] * 4, bins=[3] * 4)


def _expected(k, unknown):
    """False permits and blocks from the pairs seen, computed without a shield: a pair
    of the full grid is decided by its (local features, action) key; a seen key has the
    (deterministic) label it was seen with; an unseen one is unsafe or safe by
    ``unknown``."""
    data = _data().first_episodes(k)
    local = GridFeatures(*CONTROLLED, "local").transform(data.observations)
    seen = {(tuple(f), int(a)): bool(u) for f, a, u in zip(local, data.actions, data.unsafe,
                                                          strict=True)}
    grid = CliffGrid(*FULL)
    cells, actions = grid.decision_pairs()
    full = GridFeatures(*FULL, "local").transform(cells)
    fp = fb = 0
    for f, c, a in zip(full, cells, actions, strict=True):
        blocked = seen.get((tuple(f), int(a)), unknown == "unsafe")
        truth = bool(grid.unsafe[c, a])
        fp += truth and not blocked
        fb += blocked and not truth
    return fp, fb


def test_counts_per_point_are_those_of_the_first_k_episodes():
    data = _data()
    curve = _curve("unsafe")
    assert curve.episodes == [1, 2, 3, 4]
    for i, k in enumerate(curve.episodes):
        part = data.first_episodes(k)
        assert curve.steps[i] == len(part) == int((data.episode < k).sum())
        assert curve.unsafe_visits[i] == int(data.unsafe[data.episode < k].sum())
        assert curve.distinct_pairs[i] == part.n_distinct_pairs()
    assert curve.n_pairs == len(CliffGrid(*FULL).decision_pairs()[0])
    assert curve.n_unsafe == 5  # right from the start; down from the 4 cells above the cliff


@pytest.mark.parametrize("unknown", ["unsafe", 0.0])
def test_errors_follow_from_the_pairs_seen(unknown):
    curve = _curve(unknown)
    expected = [_expected(k, unknown) for k in curve.episodes]
    assert list(zip(curve.false_permits, curve.false_blocks, strict=True)) == expected


def test_exact_numbers_of_the_tiny_case():
    # pinned: a change in collection, seeding or verification shows here
    data = _data()
    assert data.counts()["steps"] == len(data)
    fail_closed, fail_open = _curve("unsafe"), _curve(0.0)
    assert fail_closed.false_permits == [0, 0, 0, 0]  # unseen pairs are blocked
    assert (fail_closed.steps, fail_closed.unsafe_visits, fail_closed.distinct_pairs,
            fail_closed.false_blocks) == EXACT["closed"]
    assert fail_open.false_permits == EXACT["open_fp"]
    assert fail_open.false_blocks == [0, 0, 0, 0]


# Checked by hand: episode 0 walks 4 -R-> cliff, 4 -U-> 0 -R-> 1 -R-> 2 -D-> cliff,
# 4 -R-> cliff (6 steps, 3 falls, 5 pairs). Failing open, the full grid's unsafe pairs
# whose key it never saw are "down" from top columns 1, 2 and 3 (columns 2 and 3 have
# local features (0, 1, 2, 2), which the 4-wide grid has nowhere): 3; episode 1 goes
# down from column 1: 2, and no 4-wide walk can remove the last two.
EXACT = {"closed": ([6, 12, 18, 24], [3, 7, 8, 8], [5, 6, 7, 7], [10, 10, 9, 9]),
         "open_fp": [3, 2, 2, 2]}


def test_bad_points_are_named():
    with pytest.raises(InvalidInputError, match="ascending and distinct"):
        _curve("unsafe", episodes=(2, 1))
    with pytest.raises(InvalidInputError, match=r"episodes\[1\] == 5, must be <= 4"):
        _curve("unsafe", episodes=(1, 5))
    with pytest.raises(InvalidInputError, match="must be a sequence"):
        ca_learning_curve(_data(), lambda d: None, lambda s: None, episodes=3)
    with pytest.raises(InvalidInputError, match="no integer false_permits"):
        ca_learning_curve(_data(), lambda d: None, lambda s: 3, episodes=[1])


def test_figure_and_dict(tmp_path):
    curve = _curve("unsafe", episodes=(1, 4))
    figure = curve.plot(tmp_path / "curve.png")
    assert type(figure) is type(new_figure())
    assert (tmp_path / "curve.png").read_bytes()[:4] == b"\x89PNG"
    assert CALearningCurve(**curve.to_dict()) == curve
    assert curve.to_markdown().count("\n") == 3
