"""The MiniGrid lava transfer: a CA learned in LavaGapS5 keeps random agents out of the
lava of maps it never saw; the results files; the configuration's errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shieldkit.envs.minigrid import (
    FORWARD,
    LAVA,
    N_ACTIONS,
    N_STATES,
    FrontCell,
    layout_views,
    make_lava_env,
)
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation import TransitionData
from shieldkit.shield import load_shield

pytest.importorskip("minigrid")

from shieldkit.experiments.minigrid import (
    LavaData,
    ca_shield,
    check_layouts,
    collect_lava,
    front_codes,
    run_minigrid,
)
from shieldkit.experiments.minigrid_config import MiniGridConfig, short_name

UNSEEN = ("MiniGrid-LavaCrossingS9N1-v0", "MiniGrid-DistShift1-v0")


@pytest.fixture(scope="module")
def tiny():
    config = MiniGridConfig(seeds=2, episodes=2, collect_episodes=30, eval_envs=UNSEEN,
                            check_layouts=1)
    return run_minigrid(config)


def test_the_transferred_shield_keeps_random_agents_out_of_the_lava(tiny):
    for name in map(short_name, UNSEEN):
        key = tiny.maps[name].key()
        # The unshielded random agents die in these maps; with the CA none does.
        assert key["none"]["lava_total"] > 0
        assert key["ca"]["lava_total"] == 0
        assert key["ca"]["overrides_per_episode"] > 0  # it did block proposals
        checks = tiny.maps[name].checks
        assert checks["unsafe"] > 0 and checks["false_permits"] == 0
        assert checks["false_blocks"] == 0 and checks["unseen"] == []
    assert tiny.collected["lava"] > 0  # what learning the CA cost


def test_results_files_keep_the_reproductions_layout(tiny, tmp_path):
    paths = tiny.write(tmp_path)
    data = json.loads(paths["results"].read_text())
    unsafe = data["shields"]["LavaCrossingS9N1/ca"]["unsafe"]
    assert np.asarray(unsafe).shape == (2, 2)  # seeds x episodes
    assert set(data["shields"]) == {f"{short_name(e)}/{s}" for e in UNSEEN
                                    for s in ("none", "ca")}
    assert data["maps"]["DistShift1"]["checks"]["false_permits"] == 0
    assert data["collected"]["env"] == "MiniGrid-LavaGapS5-v0"
    summary = paths["summary"].read_text()
    assert "| LavaCrossingS9N1 |" in summary and "lava deaths spent collecting" in summary
    for kind in ("risk_map", "figure"):
        assert paths[kind].read_bytes()[:4] == b"\x89PNG"
    blocked = [p for p in data["risk_map"]["places"] if p[3]]
    assert blocked and all(p[4] for p in blocked)  # forward is blocked exactly before lava


def test_the_table_learns_forward_into_lava_and_fails_closed_elsewhere():
    data = collect_lava("MiniGrid-LavaGapS5-v0", episodes=30, seed=0)
    assert data.unsafe.any()
    # Every lava entry was a forward step with lava in front.
    assert np.all(data.actions[data.unsafe] == FORWARD)
    assert np.all(front_codes(data)[data.unsafe] == LAVA * N_STATES)
    shield, table = ca_shield(data, MiniGridConfig())
    assert table["lava"]["risk"][FORWARD] == 1.0
    assert sum(table["lava"]["risk"]) == 1.0  # turning in front of lava stays permitted
    # A front cell never seen (a closed door) is blocked for every action.
    door = np.full((N_ACTIONS, 1), 4.0 * N_STATES + 1)
    assert np.all(shield.predictor.predict_proba(door, np.arange(N_ACTIONS)) == 1.0)


def test_a_shield_that_does_not_block_is_caught():
    """The layout check is what the transfer claim rests on: a table fitted on data whose
    lava labels were erased permits forward into lava, and the check must report it."""
    data = collect_lava("MiniGrid-LavaGapS5-v0", episodes=30, seed=0)
    blind = TransitionData.from_arrays(data.observations, data.actions,
                                       np.zeros_like(data.unsafe), data.episode)
    shield, _ = ca_shield(blind, MiniGridConfig())
    checks = check_layouts(shield, "MiniGrid-LavaCrossingS9N1-v0", 1)
    assert checks["false_permits"] == checks["unsafe"] > 0
    assert isinstance(shield.features, FrontCell)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"learner": "sarsa"}, "learner == 'sarsa', must be one of random"),
    ({"episodes": None}, "give exactly one training budget"),
    ({"steps": 100}, "give exactly one training budget"),
    ({"seeds": 0}, "seeds == 0, must be >= 1"),
    ({"eval_envs": ()}, "eval_envs == (), must be a non-empty tuple"),
    ({"eval_envs": "MiniGrid-LavaGapS7-v0"}, "must be a non-empty tuple"),
    ({"threshold": 1.5}, "threshold"),
])
def test_config_rejects_bad_values(kwargs, message):
    with pytest.raises(InvalidInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        MiniGridConfig(**kwargs)


def test_unknown_maps_fail_before_any_work():
    with pytest.raises(InvalidInputError, match=r"eval_envs\[1\] == 'MiniGrid-Nowhere-v0'"):
        run_minigrid(MiniGridConfig(eval_envs=("MiniGrid-LavaGapS7-v0",
                                               "MiniGrid-Nowhere-v0")))
    with pytest.raises(InvalidInputError, match="train_env == 'CartPole-v1'"):
        run_minigrid(MiniGridConfig(train_env="CartPole-v1"))


def test_an_unseen_front_cell_permits_nothing_and_is_flagged():
    """Fail closed means every action of a never-seen front cell is blocked; the shield
    then executes the least risky action, here a tie: the proposal, flagged as a
    no-safe-action decision (why the features are the front cell alone: the maps show
    no front-cell type the collection missed, see check_layouts' ``unseen``)."""
    data = collect_lava("MiniGrid-LavaGapS5-v0", episodes=30, seed=0)
    keep = front_codes(data) != LAVA * N_STATES  # as if the walk had never faced lava
    images = data.observations["image"][keep]
    shield, _ = ca_shield(TransitionData.from_arrays(images, data.actions[keep],
                                                     data.unsafe[keep], data.episode[keep]),
                          MiniGridConfig())
    view = np.zeros(7 * 7 * 14, dtype=np.float32).reshape(7, 7, 14)
    view[:, :, 1] = 1.0  # empty everywhere ...
    view[3, 5, 1], view[3, 5, LAVA] = 0.0, 1.0  # ... but lava in front
    view[:, :, 11] = 1.0  # state "open"
    decision = shield.decide(view.reshape(-1), FORWARD)
    assert not shield.action_mask(view.reshape(-1)).any()
    assert decision.no_safe_action and decision.action == FORWARD
    assert shield.stats.no_safe_action == 1


def test_the_collection_is_a_seeded_random_walk_in_the_one_record():
    data = collect_lava("MiniGrid-LavaGapS5-v0", episodes=10, seed=3)
    assert isinstance(data, TransitionData) and data.n_episodes == 10
    rng = np.random.default_rng(3)  # one uniform draw of the seven actions per step
    assert data.actions.tolist() == [int(rng.integers(N_ACTIONS)) for _ in range(len(data))]
    # every episode ends at lava, at the goal or at MiniGrid's time limit
    ends = np.r_[data.episode[1:] != data.episode[:-1], True]
    assert np.all(data.terminated[ends] | data.truncated[ends])
    assert np.all(data.terminated[data.unsafe]) and not np.any(data.goal & data.unsafe)
    assert data.goal.sum() == (data.terminated & ~data.unsafe).sum()


def test_the_old_record_warns_and_still_fits():
    data = collect_lava("MiniGrid-LavaGapS5-v0", episodes=10, seed=0)
    with pytest.warns(DeprecationWarning, match="LavaData is deprecated"):
        old = LavaData(front_codes(data), data.actions, data.unsafe, 10, 0)
    new_table = ca_shield(data, MiniGridConfig())[1]
    assert ca_shield(old, MiniGridConfig())[1] == new_table


def test_the_shield_saves_and_loads_with_its_feature_map(tmp_path):
    shield, _ = ca_shield(collect_lava("MiniGrid-LavaGapS5-v0", episodes=30, seed=0),
                          MiniGridConfig())
    loaded = load_shield(shield.save(tmp_path / "ca.npz"))
    assert loaded.features == FrontCell(encoding="onehot")
    env = make_lava_env("MiniGrid-LavaCrossingS9N1-v0")
    env.reset(seed=0)
    for *_, obs, _ in layout_views(env):
        assert np.array_equal(loaded.action_mask(obs), shield.action_mask(obs))
