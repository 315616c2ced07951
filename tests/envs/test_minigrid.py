"""MiniGrid lava worlds: the front-cell features against the grid, the lava labels, the
flat view, the layout walk, and the errors."""

from __future__ import annotations

import runpy
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from shieldkit.envs import minigrid as mg
from shieldkit.errors import InvalidInputError

minigrid = pytest.importorskip("minigrid")

MAPS = ("MiniGrid-LavaGapS5-v0", "MiniGrid-LavaCrossingS9N2-v0", "MiniGrid-DistShift1-v0")


def _truth_code(base) -> int:
    """The front cell's code from the grid itself (MiniGrid's own encoding)."""
    cell = base.grid.get(*base.front_pos)
    if cell is None:
        return mg.OBJECT_NAMES.index("empty") * mg.N_STATES
    obj, _, state = cell.encode()
    return obj * mg.N_STATES + state


def _place_before_lava(env: gym.Env) -> None:
    """Put the agent on a free cell with lava in front of it."""
    # layout_views puts the agent back when it is closed: pick the place first.
    x, y, direction = next(p[:3] for p in mg.layout_views(env) if p[4])
    env.unwrapped.agent_pos, env.unwrapped.agent_dir = (x, y), direction


def test_constants_are_minigrids():
    from minigrid.core.actions import Actions
    from minigrid.core.constants import OBJECT_TO_IDX, STATE_TO_IDX

    assert {name: i for i, name in enumerate(mg.OBJECT_NAMES)} == OBJECT_TO_IDX
    assert {name: i for i, name in enumerate(mg.STATE_NAMES)} == STATE_TO_IDX
    assert [a.name for a in Actions] == list(mg.ACTION_NAMES)
    assert mg.FORWARD == Actions.forward


@pytest.mark.parametrize("env_id", MAPS)
def test_front_cell_matches_the_grid_along_a_random_walk(env_id):
    dict_env = mg.make_lava_env(env_id, onehot=False)
    flat_env = mg.make_lava_env(env_id)
    image, onehot = mg.FrontCell(), mg.FrontCell(encoding="onehot")
    rng = np.random.default_rng(1)
    dict_obs, _ = dict_env.reset(seed=3)
    flat_obs, _ = flat_env.reset(seed=3)
    codes, dicts, flats = set(), [], []
    for _ in range(300):
        truth = _truth_code(dict_env.unwrapped)
        assert image.code(dict_obs) == onehot.code(flat_obs) == truth
        assert image(dict_obs[("image")]).tolist() == [float(truth)]
        codes.add(truth)
        dicts.append(dict_obs)
        flats.append(flat_obs)
        action = int(rng.integers(mg.N_ACTIONS))
        dict_obs, _, term, trunc, _ = dict_env.step(action)
        flat_obs, _, term2, trunc2, _ = flat_env.step(action)
        assert (term, trunc) == (term2, trunc2)
        if term or trunc:
            dict_obs, _ = dict_env.reset()
            flat_obs, _ = flat_env.reset()
    assert len(codes) >= 3  # the walk met several kinds of front cell
    batch = image.transform(dicts)
    assert batch.shape == (300, 1)
    assert np.array_equal(batch, image.transform(np.stack([o["image"] for o in dicts])))
    assert np.array_equal(batch, onehot.transform(np.stack(flats)))


def test_lava_label_marks_lava_and_goal():
    env = mg.make_lava_env("MiniGrid-LavaGapS5-v0")
    _, info = env.reset(seed=0)
    assert (info["unsafe"], info["cost"], info["goal"]) == (False, 0.0, False)
    _, reward, terminated, _, info = env.step(0)  # turning is never unsafe
    assert (info["unsafe"], info["cost"], terminated) == (False, 0.0, False)
    _place_before_lava(env)
    _, reward, terminated, _, info = env.step(mg.FORWARD)
    assert info["unsafe"] and info["cost"] == 1.0 and terminated and reward == 0
    assert not info["goal"]
    env.reset(seed=0)
    base = env.unwrapped
    goal = next((x, y) for x in range(base.grid.width) for y in range(base.grid.height)
                if base.grid.get(x, y) is not None and base.grid.get(x, y).type == "goal")
    base.agent_pos, base.agent_dir = (goal[0], goal[1] - 1), 1  # above the goal, facing down
    _, reward, terminated, _, info = env.step(mg.FORWARD)
    assert info["goal"] and not info["unsafe"] and terminated and reward > 0


def test_egocentric_view_space_and_check_env():
    env = mg.make_lava_env("MiniGrid-LavaCrossingS9N1-v0")
    assert env.observation_space.shape == (7 * 7 * mg.ONEHOT_CHANNELS,)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    per_cell = obs.reshape(49, mg.ONEHOT_CHANNELS)
    assert np.all(per_cell[:, :mg.N_OBJECTS].sum(axis=1) == 1)
    with warnings.catch_warnings():
        # check_env warns on any problem; MiniGrid's own env is not under test (its
        # observation dict holds a Text space, which check_env accepts).
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*wrapper.*")
        check_env(env, skip_render_check=True)


def test_layout_views_cover_every_place_and_restore_the_agent():
    env = mg.make_lava_env("MiniGrid-LavaCrossingS9N1-v0")
    env.reset(seed=0)
    base = env.unwrapped
    before = (base.agent_pos, base.agent_dir)
    free = sum(1 for x in range(9) for y in range(9) if base.grid.get(x, y) is None)
    places = list(mg.layout_views(env))
    assert len(places) == 4 * free
    assert (base.agent_pos, base.agent_dir) == before
    features = mg.FrontCell(encoding="onehot")
    for x, y, d, obs, unsafe in places:
        dx, dy = mg.DIRECTIONS[d]
        front = base.grid.get(x + dx, y + dy)
        assert unsafe == (front is not None and front.type == "lava")
        assert (features.code(obs) == mg.LAVA * mg.N_STATES) == unsafe
    assert any(p[4] for p in places) and not all(p[4] for p in places)


def test_code_names():
    assert mg.code_name(mg.LAVA * 3) == "lava"
    assert mg.code_name(4 * 3 + 1) == "door (closed)"
    with pytest.raises(InvalidInputError, match="code == 33, must be <= 32"):
        mg.code_name(33)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"view_size": 6}, "view_size == 6, must be odd"),
    ({"view_size": 1}, "view_size == 1, must be >= 3"),
    ({"encoding": "rgb"}, "encoding == 'rgb', must be 'image' or 'onehot'"),
])
def test_front_cell_rejects_bad_parameters(kwargs, message):
    with pytest.raises(InvalidInputError, match=message):
        mg.FrontCell(**kwargs)


def test_front_cell_rejects_bad_observations():
    with pytest.raises(InvalidInputError, match=r"image has shape \(5, 5, 3\), expected "
                                                r"\(7, 7, 3\)"):
        mg.FrontCell().code(np.zeros((5, 5, 3), dtype=np.uint8))
    with pytest.raises(InvalidInputError, match=r"shape \(10,\), expected \(686,\)"):
        mg.FrontCell(encoding="onehot").code(np.zeros(10))
    with pytest.raises(InvalidInputError, match=r"expected \(n, 686\)"):
        mg.FrontCell(encoding="onehot").transform(np.zeros((2, 10)))
    assert mg.FrontCell(5).to_config() == {"view_size": 5, "encoding": "image"}
    assert mg.FrontCell.from_config(mg.FrontCell(5).to_config()) == mg.FrontCell(5)


def test_wrappers_and_factory_reject_what_is_not_minigrid():
    with pytest.raises(InvalidInputError, match="LavaLabel needs a MiniGrid environment"):
        mg.LavaLabel(gym.make("CartPole-v1"))
    with pytest.raises(InvalidInputError, match=r"Expected env to be a `gymnasium\.Env`"):
        mg.EgocentricView("MiniGrid-LavaGapS5-v0")
    with pytest.raises(InvalidInputError, match="env_id == 'MiniGrid-Nowhere-v0', must be a "
                                                "registered MiniGrid id"):
        mg.make_lava_env("MiniGrid-Nowhere-v0")
    env = gym.make("MiniGrid-LavaGapS5-v0")
    with pytest.raises(InvalidInputError, match="needs an environment that was reset"):
        next(mg.layout_views(env))


def test_missing_minigrid_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "minigrid", None)  # import minigrid now fails
    with pytest.raises(ImportError, match=r"pip install 'shieldkit\[minigrid\]'"):
        mg.make_lava_env("MiniGrid-LavaGapS5-v0")


@pytest.mark.parametrize("env_id", ["MiniGrid-LavaGapS5-v0", "MiniGrid-LavaCrossingS9N1-v0",
                                    "MiniGrid-DistShift1-v0"])
def test_only_forward_into_lava_is_unsafe_when_each_action_is_stepped(env_id):
    # The transfer check (experiments.minigrid.check_layouts) takes its truth from
    # layout_views: "an action is unsafe iff it is forward into lava". Step every action
    # from every place of a layout, on a copy, and read LavaLabel instead.
    import copy

    env = mg.make_lava_env(env_id, onehot=False)
    env.reset(seed=0)
    checked = unsafe_steps = 0
    for x, y, direction, _, forward_unsafe in mg.layout_views(env):
        for action in range(mg.N_ACTIONS):
            trial = copy.deepcopy(env)
            base = trial.unwrapped
            base.agent_pos, base.agent_dir = (x, y), direction
            _, _, _, _, info = trial.step(action)
            assert info["unsafe"] == (action == mg.FORWARD and forward_unsafe), (
                x, y, direction, action)
            checked += 1
            unsafe_steps += int(info["unsafe"])
    assert unsafe_steps > 0 and checked >= 20 * mg.N_ACTIONS


# --------------------------------------------------------------------------- unseen objects
DOOR_EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "minigrid_door.py"


@pytest.fixture(scope="module")
def door_example():
    """examples/minigrid_door.py's functions and a CA learned from 30 random episodes in
    LavaGapS5 (it sees empty, wall, goal and lava, never a door)."""
    namespace = runpy.run_path(str(DOOR_EXAMPLE))
    table = namespace["learn_lava_ca"](30)
    seen = {mg.code_name(int(code)) for code in table.cell_ids_}
    assert seen == {"empty", "wall", "goal", "lava"}
    return namespace, table


@pytest.mark.parametrize("door_open", [True, False], ids=["open-door", "closed-door"])
def test_least_risky_executes_the_proposal_before_an_unseen_door(door_example, door_open):
    """The documented limitation: every risk is 1, the proposal ties for least risky and
    is executed; through an open door the agent walks into a cell the CA never saw."""
    namespace, table = door_example
    result = namespace["propose_forward"](table, "least-risky", door_open)
    assert result["front"] == ("door (open)" if door_open else "door (closed)")
    assert result["risk"].tolist() == [1.0] * mg.N_ACTIONS
    assert result["mask"].all()  # every action ties: the mask offers them all
    assert result["executed"] == mg.FORWARD and result["no_safe_action"]
    assert result["position"] == ((3, 2) if door_open else (2, 2))  # through the door
    assert result["no_safe_count"] == 1


@pytest.mark.parametrize("door_open", [True, False], ids=["open-door", "closed-door"])
def test_a_declared_turn_left_is_executed_before_an_unseen_door(door_example, door_open):
    namespace, table = door_example
    left = mg.ACTION_NAMES.index("left")
    result = namespace["propose_forward"](table, left, door_open)
    assert result["risk"].tolist() == [1.0] * mg.N_ACTIONS
    assert result["mask"].tolist() == [a == left for a in range(mg.N_ACTIONS)]
    assert result["executed"] == left and result["no_safe_action"]
    assert result["position"] == (2, 2) and result["direction"] == 3  # turned, not moved
    assert result["no_safe_count"] == 1


def test_the_door_example_runs(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [str(DOOR_EXAMPLE), "--collect", "30"])
    runpy.run_path(str(DOOR_EXAMPLE), run_name="__main__")
    out = capsys.readouterr().out
    assert "the CA knows: empty, wall, goal, lava" in out
    assert ("when_none_permitted='least-risky': front cell door (open), risk "
            "[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0], proposed forward, executed forward "
            "(no_safe_action=True); the agent is now at (3, 2)") in out
    assert "when_none_permitted=0: front cell door (open)" in out
    assert "executed left (no_safe_action=True); the agent is now at (2, 2) facing " \
           "direction 3" in out
