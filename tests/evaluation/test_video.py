"""record_episode: frames of a shielded episode, overridden steps marked, a GIF written."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from shieldkit import OraclePredictor, Shield
from shieldkit.envs.cartpole import CartPoleEnv, CartPoleModel
from shieldkit.envs.cliff_walking import RIGHT, UP, CliffWalkingEnv
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.video import BLOCKED, mark_frame, record_episode, write_gif
from shieldkit.features import Identity
from shieldkit.wrappers import ShieldWrapper


def shielded_cliff(width=6):
    env = CliffWalkingEnv(width, 4, render_mode="rgb_array")
    return ShieldWrapper(env, Shield(OraclePredictor(env.model()),
                                     features=env.features("index")))


def always(action):
    return lambda observation, info: action


def is_bordered(frame):
    return (tuple(frame[0, 0]) == BLOCKED and tuple(frame[frame.shape[0] // 2, 0]) == BLOCKED)


def test_overridden_steps_are_marked_and_written(tmp_path):
    """"right" from the start falls: the shield turns it into "up" (the only other
    available move); then "right" is safe along row 2 up to the last column."""
    path = tmp_path / "episode.gif"
    rec = record_episode(shielded_cliff(), always(RIGHT), path=path, seed=0, max_steps=6,
                         fps=10)
    assert rec.path == path and rec.truncated and not rec.terminated
    assert rec.proposed.tolist() == [RIGHT] * 6
    assert rec.executed.tolist() == [UP] + [RIGHT] * 5
    assert rec.overridden.tolist() == [True] + [False] * 5 and rec.n_overridden == 1
    assert not rec.unsafe.any() and rec.rewards.tolist() == [-1.0] * 6
    assert len(rec.frames) == 7
    # frame 0 shows the state of the blocked decision: red border; the others have none
    assert [is_bordered(f) for f in rec.frames] == [True] + [False] * 6
    # the caption bar: red text on the blocked frame only
    red = [(f[-20:] == BLOCKED).all(axis=2).sum() for f in rec.frames]
    assert red[0] > 50 and max(red[1:]) == 0

    assert path.read_bytes()[:6] == b"GIF89a"
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically, nothing left over
    with Image.open(path) as gif:
        assert gif.n_frames == 7 and gif.size == rec.frames[0].shape[1::-1]
        assert gif.info["duration"] == 100 and gif.info["loop"] == 0
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
    assert (first == rec.frames[0]).mean() > 0.99  # a palette of a few colours


def test_episode_ends_with_the_environment():
    """Straight right along row 2, then down into the goal: terminated, no override."""
    plan = iter([UP] + [RIGHT] * 5 + [2])
    rec = record_episode(shielded_cliff(), lambda o, i: next(plan), seed=0, max_steps=50)
    assert rec.terminated and not rec.truncated and len(rec.proposed) == 7
    assert rec.n_overridden == 0 and rec.path is None


def test_unshielded_env_records_without_marks_and_scales():
    env = CliffWalkingEnv(6, 4, render_mode="rgb_array")
    rec = record_episode(env, always(RIGHT), seed=0, max_steps=3, scale=0.5)
    assert rec.unsafe.tolist() == [True, True, True]  # nothing stops the fall
    assert rec.n_overridden == 0 and not any(is_bordered(f) for f in rec.frames)
    assert rec.frames[0].shape[:2][1] == 180  # 360 / 2, plus the caption bar below


def test_cartpole_episode_with_action_names():
    rng = np.random.default_rng(0)
    env = ShieldWrapper(CartPoleEnv(render_mode="rgb_array"),
                        Shield(OraclePredictor(CartPoleModel()), features=Identity(4)))
    rec = record_episode(env, lambda o, i: int(rng.integers(2)), seed=1, max_steps=5,
                         scale=0.25, action_names=("L", "R"))
    assert len(rec.frames) == 6 and rec.frames[0].shape[1] == 150


def test_mark_frame_and_write_gif_check_input(tmp_path):
    frame = np.zeros((10, 40, 3), dtype=np.uint8)
    marked = mark_frame(frame, "blocked: right -> up", blocked=True, border=2)
    assert marked.shape == (32, 40, 3) and tuple(marked[0, 0]) == BLOCKED
    assert tuple(marked[2, 2]) == (0, 0, 0)  # inside the border: the picture
    with pytest.raises(InvalidInputError, match="must be \\(height, width, 3\\) uint8"):
        mark_frame(np.zeros((10, 40)), "x")
    with pytest.raises(InvalidInputError, match="frames is empty"):
        write_gif([], tmp_path / "x.gif", fps=4)
    with pytest.raises(InvalidInputError, match="must all be one"):
        write_gif([frame, frame[:5]], tmp_path / "x.gif", fps=4)
    with pytest.raises(InvalidInputError, match="fps == 0"):
        write_gif([frame], tmp_path / "x.gif", fps=0)
    assert not (tmp_path / "x.gif").exists()


def test_record_episode_checks_its_arguments():
    with pytest.raises(InvalidInputError, match="render_mode == None, must be 'rgb_array'"):
        record_episode(CliffWalkingEnv(), always(UP))
    with pytest.raises(InvalidInputError, match=r"Expected env to be a `gymnasium\.Env`"):
        record_episode("CliffWalking", always(UP))
    env = CliffWalkingEnv(render_mode="rgb_array")
    with pytest.raises(InvalidInputError, match="max_steps == 0, must be >= 1"):
        record_episode(env, always(UP), max_steps=0)
    with pytest.raises(InvalidInputError, match="policy == 3, must be a callable"):
        record_episode(env, 3)
    with pytest.raises(InvalidInputError, match="scale == -1"):
        record_episode(env, always(UP), scale=-1)
    with pytest.raises(InvalidInputError, match="render\\(\\) returned str"):
        record_episode(_AnsiAsRgb(), always(UP))


class _AnsiAsRgb(CliffWalkingEnv):
    """Claims rgb_array, renders text: a broken environment."""

    def __init__(self):
        super().__init__(render_mode="rgb_array")

    def render(self):
        return "x"
