"""Rendering of Cliff Walking and the cart-pole: rgb_array frames (numpy only), the
cart-pole's pygame window (human mode, on SDL's dummy video driver), the Gymnasium
checks, copies, and that rendering never changes a step."""

from __future__ import annotations

import copy
import math
import pickle
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import shieldkit.envs  # noqa: F401 - registers the ids
from shieldkit.envs._draw import canvas, fill_circle, fill_polygon, fill_rect, segment
from shieldkit.envs.cartpole import CartPoleEnv, CartPoleParams
from shieldkit.envs.cartpole.render import AXLE, POLE, UNSAFE, CartPoleRenderer
from shieldkit.envs.cliff_walking import RIGHT, UP, CliffWalkingEnv
from shieldkit.errors import InvalidInputError

BOX_WARNING = "ignore:.*Box observation space m:UserWarning"  # infinite velocity bounds


@pytest.fixture
def dummy_video(monkeypatch):
    """pygame-ce on SDL's dummy driver: a window without a display."""
    pytest.importorskip("pygame", reason="optional: pip install 'shieldkit[render]'")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")


@pytest.fixture
def no_pygame(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # `import pygame` fails as if absent


# --------------------------------------------------------------------------- drawing
def test_shapes_paint_the_pixels_whose_centres_they_cover():
    frame = canvas(20, 30, (0, 0, 0))
    fill_rect(frame, 2, 3, 5, 10, (255, 0, 0))
    assert (frame[2:5, 3:10] == (255, 0, 0)).all() and frame[:2].sum() == 0
    assert frame[5].sum() == 0 and frame[:, :3].sum() == 0 and frame[:, 10:].sum() == 0
    frame = canvas(20, 20, (0, 0, 0))
    fill_polygon(frame, [(2, 2), (12, 2), (12, 8), (2, 8)], (0, 255, 0))  # either winding
    other = canvas(20, 20, (0, 0, 0))
    fill_polygon(other, [(2, 8), (12, 8), (12, 2), (2, 2)], (0, 255, 0))
    assert (frame == other).all() and (frame[2:8, 2:12, 1] == 255).all()
    assert frame[:, :, 1].sum() == 255 * 60
    disc = canvas(21, 21, (0, 0, 0))
    fill_circle(disc, 10.5, 10.5, 5, (1, 1, 1))
    assert disc[10, 10, 0] == 1 and disc[10, 16, 0] == 0 and disc[0, 0, 0] == 0
    assert abs(disc[:, :, 0].sum() - math.pi * 25) < 6  # pixel count ~ the disc's area
    line = canvas(10, 10, (0, 0, 0))
    segment(line, (0, 5), (10, 5), 2.0, (9, 9, 9))
    assert (line[4:6, :, 0] == 9).all() and line[:4].sum() == 0 and line[6:].sum() == 0
    fill_rect(line, -5, -5, -1, -1, (7, 7, 7))  # outside the frame: nothing, no error
    fill_polygon(line, [(-9, -9), (-5, -9), (-5, -5)], (7, 7, 7))
    assert (line != 7).all()


# --------------------------------------------------------------------------- Cliff Walking
def test_cliff_rgb_array_frame_shows_grid_and_agent(no_pygame):
    env = CliffWalkingEnv(12, 4, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    size = CliffWalkingEnv.cell_pixels
    assert frame.shape == (4 * size, 12 * size, 3) and frame.dtype == np.uint8

    def centre(row, col):
        return tuple(frame[int((row + 0.5) * size), int((col + 0.5) * size)])

    agent = centre(3, 0)
    cliff, goal, floor = centre(3, 5), centre(3, 11), centre(0, 0)
    assert len({agent, cliff, goal, floor}) == 4
    env.step(UP)
    moved = env.render()
    assert tuple(moved[int(2.5 * size), int(0.5 * size)]) == agent
    assert tuple(moved[int(3.5 * size), int(0.5 * size)]) != agent  # the start, now empty
    assert moved is not env.render()  # a new array per call
    assert CliffWalkingEnv(6, 4, render_mode="rgb_array").render().shape == (240, 360, 3)


def test_cliff_render_modes_and_errors():
    assert CliffWalkingEnv.metadata["render_modes"] == ["ansi", "rgb_array"]
    assert CliffWalkingEnv.metadata["render_fps"] > 0
    with pytest.raises(InvalidInputError, match="render_mode == 'human', must be None, 'ansi' "
                                                "or 'rgb_array'"):
        CliffWalkingEnv(render_mode="human")
    ansi = CliffWalkingEnv(6, 4, render_mode="ansi")
    ansi.reset(seed=0)
    assert ansi.render() == "oooooo\noooooo\noooooo\nxCCCCT\n"  # unchanged
    assert CliffWalkingEnv().render() is None


@pytest.mark.parametrize("env_id", ["shieldkit/CliffWalking-v0",
                                    "shieldkit/CliffWalkingControlled-v0"])
def test_cliff_check_env_renders_every_mode(env_id):
    """With a spec, check_env makes the env in every declared render mode and checks
    what render returns; warnings are errors."""
    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_cliff_copies_after_rendering():
    env = CliffWalkingEnv(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(UP)
    env.render()
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    want = env.render()
    step = env.step(RIGHT)[:4]
    for other in copies:
        assert (other.render() == want).all()
        assert other.step(RIGHT)[:4] == step


# --------------------------------------------------------------------------- cart-pole
def _pixel(frame, renderer, distance, theta, x=0.0):
    """The pixel ``distance`` px from the axle along the pole's direction."""
    cx = x * renderer.scale + renderer.width / 2
    return tuple(frame[int(renderer.axle_row - distance * math.cos(theta)),
                       int(cx + distance * math.sin(theta))])


@pytest.mark.parametrize("theta", [0.0, 0.3, -0.3, 2.5])
def test_cartpole_frame_draws_the_pole_at_its_angle(theta, no_pygame):
    env = CartPoleEnv(render_mode="rgb_array")
    env.reset(options={"state": [0.0, 0.0, theta, 0.0]})
    frame = env.render()
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    renderer = env._renderer
    color = UNSAFE if abs(theta) > env.params.unsafe_angle else POLE
    for distance in (20, 60, 110):
        assert _pixel(frame, renderer, distance, theta) == color
    assert _pixel(frame, renderer, 60, theta + 0.5) != color  # off the pole: not painted
    assert _pixel(frame, renderer, 0, theta) == AXLE


def test_cartpole_frame_follows_the_cart():
    renderer = CartPoleRenderer(CartPoleParams(), "full")
    for x in (-2.0, 1.2):
        frame = renderer.frame((x, 0.0, 0.0, 0.0))
        cx = int(x * renderer.scale + 300)
        row = int(renderer.rail_row + 10)  # in the cart, below the axle
        assert tuple(frame[row, cx]) == (0, 0, 0)
        assert tuple(frame[row, cx + 40]) == (255, 255, 255)
        assert _pixel(frame, renderer, 80, 0.0, x) == POLE
    # the controlled setup marks the crib too: more non-white pixels
    full = CartPoleRenderer(CartPoleParams(), "full").frame((0.0, 0.0, 0.0, 0.0))
    crib = CartPoleRenderer(CartPoleParams(), "controlled").frame((0.0, 0.0, 0.0, 0.0))
    assert (crib != 255).any(axis=2).sum() > (full != 255).any(axis=2).sum()


@pytest.mark.parametrize("setup", ["full", "controlled"])
def test_rendering_does_not_change_a_step(setup):
    """Frames are drawn from the state alone: the same numbers with and without them."""
    actions = np.random.default_rng(4).integers(0, 2, 150).tolist()

    def run(env, render):
        out = [env.reset(seed=11)[0].tobytes()]
        for a in actions:
            obs, reward, terminated, _, info = env.step(a)
            out.append((obs.tobytes(), reward, terminated, sorted(info.items())))
            if render:
                env.render()
        return out

    plain = run(CartPoleEnv(setup), render=False)
    assert run(CartPoleEnv(setup, render_mode="rgb_array"), render=True) == plain


def test_cartpole_render_modes_and_errors():
    assert CartPoleEnv.metadata["render_modes"] == ["human", "rgb_array"]
    assert CartPoleEnv.metadata["render_fps"] == 50  # 1 / dt, Gymnasium's
    with pytest.raises(InvalidInputError, match="render_mode == 'ansi', must be None, "
                                                "'human' or 'rgb_array'"):
        CartPoleEnv(render_mode="ansi")
    env = CartPoleEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without specifying any render mode"):
        assert env.render() is None


def test_human_mode_without_pygame_says_how_to_install(no_pygame):
    with pytest.raises(ImportError, match=r"pip install 'shieldkit\[render\]'"):
        CartPoleEnv(render_mode="human")
    env = CartPoleEnv(render_mode="rgb_array")  # needs no pygame
    env.reset(seed=0)
    assert env.render().shape == (400, 600, 3)


def test_human_mode_opens_a_window_and_copies_without_it(dummy_video):
    env = CartPoleEnv(render_mode="human")
    plain = CartPoleEnv()
    assert (env.reset(seed=2)[0] == plain.reset(seed=2)[0]).all()
    assert env._window.is_open  # reset shows the first frame
    assert env.render() is None
    for action in (1, 0, 1):  # every step shows a frame; the numbers are the same
        assert (env.step(action)[0] == plain.step(action)[0]).all()
    for other in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        assert other._window is None  # pygame objects are not copied
        assert (other.step(0)[0] == copy.deepcopy(plain).step(0)[0]).all()
        assert other._window.is_open  # the copy opened its own window
        other.close()
    env.close()
    assert not env._window.is_open
    env.close()  # twice is fine


@pytest.mark.filterwarnings(BOX_WARNING)
@pytest.mark.parametrize("env_id", ["shieldkit/CartPole-v0", "shieldkit/CartPoleControlled-v0"])
def test_cartpole_check_env_renders_every_mode(env_id, dummy_video):
    """check_env makes the registered env in "human" and "rgb_array" and checks both."""
    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped)
    env.reset(seed=0)
    assert env.render().shape == (400, 600, 3)
