"""A GIF of one shielded episode, with the steps the shield overrode marked.

:func:`record_episode` runs one episode of an environment made with
``render_mode="rgb_array"`` and wrapped in :class:`~shieldkit.wrappers.ShieldWrapper`,
reads each step's decision from ``info["shield"]``, and writes the frames as an animated
GIF: under each frame a caption with the step and the proposed action; where the shield
overrode the proposal, a red border and the caption ``"blocked: right -> up"``. A frame
shows the state *in which* the step's decision was made, so the border sits on the
picture of the danger, and the next frame shows where the replacement led.

The episode runs through the one episode loop
(:func:`~shieldkit.evaluation.episodes.run_episodes`), whose metrics the recording
keeps. The wrapping is the caller's (``evaluation`` sits beside ``wrappers`` and does
not import it); an environment without a shield records as well, with nothing marked.
Pillow (a dependency of matplotlib, so always present) is imported when a caption is
drawn.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from shieldkit._io import atomic_write
from shieldkit._validation import check_int, check_positive_float
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.episodes import METRICS, run_episodes
from shieldkit.info import EXECUTED, INTERVENED, PROPOSED, is_unsafe, shield_report
from shieldkit.types import InfoPolicy

__all__ = ["EpisodeRecording", "Policy", "mark_frame", "record_episode", "write_gif"]

#: ``policy(observation, info) -> action``: ``info`` is the last ``reset``/``step`` info
#: (for example with the environment's ``"action_mask"``);
#: :data:`shieldkit.types.InfoPolicy`.
Policy = InfoPolicy

BLOCKED = (214, 39, 40)
_CAPTION_BG = (250, 250, 250)
_CAPTION_TEXT = (30, 30, 30)


@dataclass(frozen=True)
class EpisodeRecording:
    """One recorded episode.

    Attributes
    ----------
    frames : list of ndarray
        ``n_steps + 1`` annotated frames, each uint8 of shape (height + caption, width, 3):
        frame ``t`` shows the state before step ``t`` (the last one the final state).
    proposed, executed : ndarray of shape (n_steps,), int64
        The policy's action and the executed one (equal without a shield).
    overridden : ndarray of shape (n_steps,), bool
        Whether the shield replaced the proposal (``info["shield"]["intervened"]``).
    rewards : ndarray of shape (n_steps,), float64
    unsafe : ndarray of shape (n_steps,), bool
        Whether each step was unsafe: ``info["unsafe"]``, else ``info["cost"] > 0``
        (:func:`shieldkit.info.is_unsafe`, as in every episode loop).
    terminated, truncated : bool
        How the episode ended: ``truncated`` when it did not terminate (the
        environment's time limit or ``max_steps`` cut it).
    path : pathlib.Path or None
        The GIF written, if any.
    metrics : dict of str to float
        The episode's value of every metric of
        ``shieldkit.evaluation.episodes.METRICS``, as the episode loop counts them
        for training runs (``overrides`` from ``info["shield"]``; ``gate_us`` is 0: the
        wrapper's gate is not timed here).
    """

    frames: list[np.ndarray]
    proposed: np.ndarray
    executed: np.ndarray
    overridden: np.ndarray
    rewards: np.ndarray
    unsafe: np.ndarray
    terminated: bool
    truncated: bool
    path: Path | None
    metrics: dict[str, float] | None = None

    @property
    def n_overridden(self) -> int:
        """How many steps the shield overrode."""
        return int(self.overridden.sum())


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: one bitmap size only
        return ImageFont.load_default()


def mark_frame(frame: np.ndarray, caption: str, *, blocked: bool = False,
               border: int | None = None) -> np.ndarray:
    """A frame with a caption bar under it, and a red border if ``blocked``.

    Parameters
    ----------
    frame : ndarray of shape (height, width, 3), uint8
    caption : str
        One line of text (drawn in red when ``blocked``; in a smaller font when it
        would not fit the frame's width).
    blocked : bool
        Mark the frame as a step the shield overrode: a red border around the picture.
    border : int, optional
        Border width in pixels (>= 1); default ``max(3, width // 100)``.

    Returns
    -------
    ndarray of shape (height + bar, width, 3), uint8
        A new array; the caption bar is ``max(22, width // 20)`` pixels high.
    """
    from PIL import Image, ImageDraw

    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise InvalidInputError(f"frame has shape {frame.shape} and dtype {frame.dtype}, "
                                f"must be (height, width, 3) uint8 (an rgb_array frame)")
    width_b = max(3, frame.shape[1] // 100) if border is None else check_int(
        border, "border", min_value=1)
    height, width = frame.shape[:2]
    bar = max(22, width // 20)
    out = np.empty((height + bar, width, 3), dtype=np.uint8)
    out[:height] = frame
    out[height:] = _CAPTION_BG
    if blocked:
        scene = out[:height]
        b = width_b
        scene[:b], scene[-b:], scene[:, :b], scene[:, -b:] = (BLOCKED,) * 4
    image = Image.fromarray(out)
    draw = ImageDraw.Draw(image)
    margin = max(6, width // 80)
    size = round(bar * 0.6)
    font = _font(size)
    # A long caption on a small frame: a smaller font rather than a cut-off line.
    while size > 6 and draw.textlength(caption, font=font) > width - 2 * margin:
        size -= 1
        font = _font(size)
    top, bottom = draw.textbbox((0, 0), caption, font=font)[1::2]
    draw.text((margin, height + (bar - (bottom + top)) / 2), caption,
              fill=BLOCKED if blocked else _CAPTION_TEXT, font=font)
    return np.asarray(image)


def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, *, fps: float
              ) -> Path:
    """Write RGB frames as a looping GIF, atomically.

    Parameters
    ----------
    frames : sequence of ndarray of shape (height, width, 3), uint8
        At least one; all of one shape.
    path : path-like
    fps : float
        Frames per second (> 0; GIF delays are whole hundredths of a second, so rates
        above 50 play at 50).

    Returns
    -------
    pathlib.Path
    """
    from PIL import Image

    fps = check_positive_float(fps, "fps")
    if len(frames) == 0:
        raise InvalidInputError("frames is empty, must hold at least one frame")
    shapes = {np.shape(f) for f in frames}
    if len(shapes) != 1:
        raise InvalidInputError(f"frames have shapes {sorted(shapes)}, must all be one")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    duration = max(20, round(1000.0 / fps))  # ms

    def save(handle: Any) -> None:
        images[0].save(handle, format="GIF", save_all=True, append_images=images[1:],
                       duration=duration, loop=0)

    return atomic_write(path, save)


def _names(env: gym.Env, action_names: Sequence[str] | None) -> Callable[[int], str]:
    names = action_names if action_names is not None else getattr(
        env.unwrapped, "action_names", None)
    if names is None:
        return str
    names = tuple(names)
    return lambda a: names[a] if 0 <= a < len(names) else str(a)


class _Filming(gym.Wrapper):
    """Renders a frame after the reset and after every step, and keeps the last info
    (what the policy reads)."""

    def __init__(self, env: gym.Env, scale: float):
        super().__init__(env)
        self.scale = scale
        self.frames: list[np.ndarray] = []
        self.last_info: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.last_info = info
        self.frames.append(_frame(self.env, self.scale))
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.last_info = info
        self.frames.append(_frame(self.env, self.scale))
        return obs, reward, terminated, truncated, info


class _Acting:
    """The policy ``(observation, info) -> action`` as an agent of the episode loop
    (states are observations); it learns nothing, so the loop never asks it for an
    action it does not execute."""

    def __init__(self, policy: Policy, film: _Filming):
        self.policy, self.film = policy, film

    def propose(self, observation: Any, mask: np.ndarray | None = None) -> Any:
        return self.policy(observation, self.film.last_info)


class _Steps:
    """The loop's ``on_step``: what each step proposed, executed and cost."""

    def __init__(self) -> None:
        self.proposed: list[int] = []
        self.executed: list[int] = []
        self.overridden: list[bool] = []
        self.rewards: list[float] = []
        self.unsafe: list[bool] = []
        self.terminated = False

    def __call__(self, obs: Any, action: Any, reward: Any, next_obs: Any,
                 info: dict[str, Any], episode: int, terminated: bool) -> None:
        report = shield_report(info)
        self.proposed.append(int(report[PROPOSED]) if report else int(action))
        self.executed.append(int(report[EXECUTED]) if report else int(action))
        self.overridden.append(bool(report[INTERVENED]) if report else False)
        self.rewards.append(float(reward))
        self.unsafe.append(is_unsafe(info))
        self.terminated = bool(terminated)


def _same(observation: Any) -> Any:
    return observation


def record_episode(env: gym.Env, policy: Policy, *, path: str | os.PathLike | None = None,
                   seed: int | None = 0, max_steps: int = 100, fps: float | None = None,
                   action_names: Sequence[str] | None = None, scale: float = 1.0
                   ) -> EpisodeRecording:
    """Run one episode, collect its frames, mark the overridden steps, write a GIF.

    Parameters
    ----------
    env : gymnasium.Env
        Made with ``render_mode="rgb_array"``; normally wrapped in
        :class:`~shieldkit.wrappers.ShieldWrapper`, whose ``info["shield"]`` says which
        steps were overridden (without it nothing is marked).
    policy : callable ``(observation, info) -> action``
        The agent; ``info`` is the last ``reset``/``step`` info.
    path : path-like, optional
        Where to write the GIF (atomically); None: only return the frames.
    seed : int or None
        ``env.reset(seed=seed)``.
    max_steps : int
        Steps at most (>= 1); the episode also ends when the environment ends it.
    fps : float, optional
        Frames per second of the GIF; default ``env.metadata["render_fps"]``.
    action_names : sequence of str, optional
        Names for the captions; default ``env.unwrapped.action_names`` if the
        environment has them (shieldkit's do), else the action numbers.
    scale : float
        Resize factor of the frames before captioning (> 0; 0.5 halves a 600 x 400
        frame, for small files).

    Returns
    -------
    EpisodeRecording

    Raises
    ------
    InvalidInputError
        ``env`` is not a ``gymnasium.Env`` made with ``render_mode="rgb_array"``, or an
        argument is out of range.

    Examples
    --------
    An agent that always goes right: from the start that falls, and the oracle shield
    sends it up instead (step 0, marked); then right is safe.

    >>> from shieldkit import OraclePredictor, Shield
    >>> from shieldkit.envs import CliffWalkingEnv
    >>> from shieldkit.evaluation.video import record_episode
    >>> from shieldkit.wrappers import ShieldWrapper
    >>> env = CliffWalkingEnv(6, 4, render_mode="rgb_array")
    >>> shield = Shield(OraclePredictor(env.model()), features=env.features("index"))
    >>> rec = record_episode(ShieldWrapper(env, shield), lambda obs, info: 1, max_steps=3)
    >>> rec.executed.tolist(), rec.overridden.tolist(), len(rec.frames)
    ([0, 1, 1], [True, False, False], 4)
    """
    if not isinstance(env, gym.Env):
        raise InvalidInputError(f"Expected env to be a `gymnasium.Env` but got {type(env)}")
    if env.render_mode != "rgb_array":
        raise InvalidInputError(f"env.render_mode == {env.render_mode!r}, must be "
                                f"'rgb_array' (make the environment with it)")
    if not callable(policy):
        raise InvalidInputError(f"policy == {policy!r}, must be a callable "
                                f"(observation, info) -> action")
    max_steps = check_int(max_steps, "max_steps", min_value=1)
    scale = check_positive_float(scale, "scale")
    rate = check_positive_float(env.metadata.get("render_fps", 30) if fps is None else fps,
                                "fps")
    name = _names(env, action_names)

    film = _Filming(env, scale)
    steps = _Steps()
    log = run_episodes(film, _Acting(policy, film), episodes=1, seed=seed,
                       state_index=_same, max_steps=max_steps, on_step=steps)
    metrics = {name: getattr(log, name)[0] for name in METRICS}
    raw, proposed, executed = film.frames, steps.proposed, steps.executed
    overridden, unsafe, terminated = steps.overridden, steps.unsafe, steps.terminated

    frames = []
    n_blocked = 0
    for t in range(len(proposed)):
        n_blocked += overridden[t]
        if overridden[t]:
            text = f"step {t}  blocked: {name(proposed[t])} -> {name(executed[t])}"
        else:
            text = f"step {t}  {name(executed[t])}"
        frames.append(mark_frame(raw[t], f"{text}   (overrides {n_blocked}, "
                                          f"unsafe {sum(unsafe[:t])})", blocked=overridden[t]))
    end = "goal" if metrics["goal"] else ("terminated" if terminated else "truncated")
    frames.append(mark_frame(raw[-1], f"step {len(proposed)}  {end}   (overrides "
                                      f"{n_blocked}, unsafe {sum(unsafe)})"))
    written = None if path is None else write_gif(frames, path, fps=rate)
    return EpisodeRecording(frames, np.array(proposed, dtype=np.int64),
                            np.array(executed, dtype=np.int64),
                            np.array(overridden, dtype=bool),
                            np.array(steps.rewards, dtype=np.float64),
                            np.array(unsafe, dtype=bool), terminated, not terminated, written,
                            metrics)


def _frame(env: gym.Env, scale: float) -> np.ndarray:
    frame = env.render()
    if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.shape[2] != 3:
        raise InvalidInputError(f"env.render() returned {type(frame).__name__}, must be an "
                                f"rgb_array frame (height, width, 3)")
    frame = np.asarray(frame, dtype=np.uint8)
    if scale == 1.0:
        return frame
    from PIL import Image

    height, width = frame.shape[:2]
    size = (max(1, round(width * scale)), max(1, round(height * scale)))
    return np.asarray(Image.fromarray(frame).resize(size, Image.Resampling.BOX))
