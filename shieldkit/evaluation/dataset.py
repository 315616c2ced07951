"""Collect labelled transitions from any Gymnasium environment, with any policy.

The contextual-affordance workflow: run a policy in a *controlled* setup (a safer or
smaller variant of the task), record every transition with an ``unsafe`` label, fit an
effect predictor on (state features, action) -> label, and shield the *full* setup with
it. :func:`collect_transitions` does the recording for any environment with a discrete
action space and returns a :class:`TransitionData`, which also counts what the data cost:
the steps taken and the unsafe visits spent in the controlled setup.

Labels
------
The one-step label ``unsafe[t]`` says that step ``t`` entered the unsafe set (from
``info["cost"]``, ``info["unsafe"]`` or a predicate). The horizon-``H`` label
``labels[t]`` says that the unsafe set was reached within ``H`` steps of taking action
``t``, *along the recorded trajectory*: one of steps ``t, ..., t + H - 1`` of the same
episode was unsafe. ``H = 1`` is the one-step label. It describes the collection
policy's continuation, not every continuation.

At an episode's end:

- *terminated* (the environment ended it): nothing follows, so the label is exact;
- *truncated* (a time limit, ``max_steps``, or the ``steps`` budget cut it): the steps
  after the cut were never taken and count as safe. A False label whose window of ``H``
  steps reaches past a truncated end is therefore only "not unsafe within the recorded
  steps"; ``censored[t]`` marks those (a True label is always certain).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from shieldkit._validation import check_choice, check_int
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.policies import as_policy

#: How a step's unsafe label is read: ``"auto"`` (``info["unsafe"]`` if present, else
#: ``info["cost"] > 0``), ``"cost"`` or ``"unsafe"`` (that key, which must be present).
UNSAFE_SOURCES = ("auto", "cost", "unsafe")

#: ``unsafe(observation, action, next_observation, reward) -> bool`` (the predicate of
#: :class:`~shieldkit.wrappers.LabelUnsafe`).
UnsafePredicate = Callable[[Any, int, Any, float], bool]


def horizon_labels(unsafe: Any, episode: Any, horizon: int) -> np.ndarray:
    """Label ``t`` is True when one of steps ``t`` to ``t + horizon - 1`` of the same episode
    is unsafe (see the module's Labels section).

    Parameters
    ----------
    unsafe : array-like of bool, shape (n,)
        One-step labels, in recording order.
    episode : array-like of int, shape (n,)
        Episode index of each step (steps of one episode are contiguous).
    horizon : int >= 1

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    horizon = check_int(horizon, "horizon", min_value=1)
    unsafe = np.asarray(unsafe, dtype=bool)
    episode = np.asarray(episode)
    n = len(unsafe)
    labels = unsafe.copy()
    for k in range(1, min(horizon, n)):
        same = episode[k:] == episode[: n - k]
        labels[: n - k] |= unsafe[k:] & same
    return labels


def _censored(labels: np.ndarray, episode: np.ndarray, truncated: np.ndarray,
              horizon: int) -> np.ndarray:
    """False labels whose window reaches past a truncated episode end."""
    n = len(labels)
    censored = np.zeros(n, dtype=bool)
    if n == 0:
        return censored
    last = np.flatnonzero(np.r_[episode[1:] != episode[:-1], True])  # each episode's end
    ends = np.repeat(last, np.diff(np.r_[-1, last]))  # the end index of each step's episode
    remaining = ends - np.arange(n) + 1  # recorded steps from t to the end, t included
    censored = (remaining < horizon) & truncated[ends] & ~labels
    return censored


class EpisodeCounts:
    """What a record of transitions cost: the counts shared by :class:`TransitionData` and
    :class:`~shieldkit.evaluation.collect.Transitions` (both have ``actions``, ``unsafe``
    and ``episode`` arrays of shape (n,))."""

    actions: np.ndarray
    unsafe: np.ndarray
    episode: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def n_episodes(self) -> int:
        """Episodes recorded (the last one may be cut by a ``steps`` budget)."""
        return int(self.episode[-1]) + 1 if len(self.episode) else 0

    @property
    def unsafe_visits(self) -> int:
        """Unsafe steps taken while collecting: the price of the data."""
        return int(self.unsafe.sum())


@dataclass(frozen=True)
class TransitionData(EpisodeCounts):
    """Transitions recorded by :func:`collect_transitions`, in order.

    Attributes
    ----------
    observations : ndarray of shape (n,) + observation shape, or dict of str to such arrays
        Observation before each step (int64 of shape (n,) for a ``Discrete`` space; one
        array per key for a ``Dict`` space).
    actions : ndarray of shape (n,), int64
        The action each step executed: through a
        :class:`~shieldkit.wrappers.ShieldWrapper`, the shield's
        (``info["shield"]["executed"]``), not the policy's proposal.
    next_observations : like ``observations``
        Observation after each step.
    rewards : ndarray of shape (n,), float64
    unsafe : ndarray of shape (n,), bool
        One-step labels: the step entered the unsafe set.
    labels : ndarray of shape (n,), bool
        Horizon labels (``unsafe`` when ``horizon == 1``); see the module docstring.
    horizon : int
    censored : ndarray of shape (n,), bool
        False labels that a truncated episode end leaves uncertain.
    episode : ndarray of shape (n,), int64
        Episode index of each step, 0, 1, ... (contiguous).
    terminated, truncated : ndarray of shape (n,), bool
        Whether the step ended its episode by termination / by truncation (a time
        limit, ``max_steps`` or the ``steps`` budget).
    """

    observations: Any
    actions: np.ndarray
    next_observations: Any
    rewards: np.ndarray
    unsafe: np.ndarray
    labels: np.ndarray
    horizon: int
    censored: np.ndarray
    episode: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray

    @property
    def n_steps(self) -> int:
        """Steps recorded (environment steps spent collecting)."""
        return len(self.actions)

    def episode_starts(self) -> np.ndarray:
        """Index of each episode's first step, int64 of shape (n_episodes,)."""
        if len(self) == 0:
            return np.zeros(0, dtype=np.int64)
        changes = np.r_[True, self.episode[1:] != self.episode[:-1]]
        return np.flatnonzero(changes).astype(np.int64)

    def state_rows(self) -> np.ndarray:
        """Each observation flattened into one float64 row, shape (n, d) (a ``Dict``
        observation: its keys in order, concatenated)."""
        return _rows(self.observations, len(self))

    def n_distinct_pairs(self) -> int:
        """Distinct (observation, action) pairs recorded (observations compared
        exactly; on a continuous space nearly every step is its own pair)."""
        if len(self) == 0:
            return 0
        rows = np.column_stack([self.state_rows(), self.actions.astype(np.float64)])
        return len(np.unique(rows, axis=0))

    def counts(self) -> dict[str, int]:
        """What the data cost and hold: ``steps``, ``episodes``, ``unsafe_visits``,
        ``distinct_pairs``, ``unsafe_labels`` (True horizon labels), ``censored_labels``
        and ``horizon``."""
        return {"steps": self.n_steps, "episodes": self.n_episodes,
                "unsafe_visits": self.unsafe_visits, "distinct_pairs": self.n_distinct_pairs(),
                "unsafe_labels": int(self.labels.sum()),
                "censored_labels": int(self.censored.sum()), "horizon": self.horizon}

    def first_episodes(self, k: int) -> TransitionData:
        """The transitions of episodes ``0 .. k - 1``. Labels look within an episode
        only, so they are unchanged."""
        k = check_int(k, "k", min_value=1)
        if k > self.n_episodes:
            raise InvalidInputError(f"k == {k}, must be <= n_episodes == {self.n_episodes}")
        n = int(np.searchsorted(self.episode, k))
        return self._take(slice(0, n))

    def with_horizon(self, horizon: int) -> TransitionData:
        """The same transitions labelled with another horizon."""
        labels = horizon_labels(self.unsafe, self.episode, horizon)
        return replace(self, labels=labels, horizon=int(horizon),
                       censored=_censored(labels, self.episode, self.truncated, horizon))

    def features(self, feature_map: Any) -> np.ndarray:
        """``feature_map.transform(observations)``: the predictor's states, (n, d)."""
        return np.asarray(feature_map.transform(self.observations), dtype=np.float64)

    def _take(self, index: slice) -> TransitionData:
        def cut(value: Any) -> Any:
            if isinstance(value, dict):
                return {key: array[index] for key, array in value.items()}
            return value[index]

        return replace(self, observations=cut(self.observations), actions=self.actions[index],
                       next_observations=cut(self.next_observations),
                       rewards=self.rewards[index], unsafe=self.unsafe[index],
                       labels=self.labels[index], censored=self.censored[index],
                       episode=self.episode[index], terminated=self.terminated[index],
                       truncated=self.truncated[index])


def _rows(observations: Any, n: int) -> np.ndarray:
    if isinstance(observations, dict):
        parts = [np.asarray(a, dtype=np.float64).reshape(n, -1) for a in observations.values()]
        return np.concatenate(parts, axis=1) if parts else np.zeros((n, 0))
    return np.asarray(observations, dtype=np.float64).reshape(n, -1)


def _snapshot(observation: Any) -> Any:
    """A copy of an array observation (or of a dict's arrays): an environment may reuse
    and overwrite the array it returned."""
    if isinstance(observation, np.ndarray):
        return observation.copy()
    if isinstance(observation, dict):
        return {key: _snapshot(value) for key, value in observation.items()}
    return observation


def _stack(values: list[Any]) -> Any:
    if values and isinstance(values[0], dict):
        return {key: np.stack([np.asarray(v[key]) for v in values]) for key in values[0]}
    array = np.asarray(values)
    if array.dtype.kind in "iub":
        return array.astype(np.int64)
    return array


def _unsafe_reader(unsafe: Any) -> Callable[[Any, int, Any, float, dict[str, Any]], bool]:
    if callable(unsafe):
        return lambda obs, action, nxt, reward, info: bool(unsafe(obs, action, nxt, reward))
    source = check_choice(unsafe, "unsafe", UNSAFE_SOURCES)
    if source == "auto":
        def auto(obs: Any, action: int, nxt: Any, reward: float, info: dict[str, Any]) -> bool:
            if "unsafe" in info:
                return bool(info["unsafe"])
            return bool(info.get("cost", 0.0) > 0)
        return auto

    def keyed(obs: Any, action: int, nxt: Any, reward: float, info: dict[str, Any]) -> bool:
        if source not in info:
            raise InvalidInputError(
                f"unsafe == {source!r}, but the step's info has no {source!r} key (keys: "
                f"{sorted(info)}); wrap the environment in shieldkit.wrappers.LabelUnsafe "
                f"or pass a predicate (observation, action, next_observation, reward) -> bool")
        value = info[source]
        return bool(value > 0) if source == "cost" else bool(value)
    return keyed


def _executed(action: int, info: dict[str, Any]) -> int:
    """The action whose outcome the step reports: the shield's, when one gated it."""
    shield = info.get("shield")
    if isinstance(shield, dict) and "executed" in shield:
        return int(shield["executed"])
    return action


def collect_transitions(env: Any, policy: Any = "random", *, episodes: int | None = None,
                        steps: int | None = None, seed: int = 0, unsafe: Any = "auto",
                        horizon: int = 1, max_steps: int | None = None) -> TransitionData:
    """Run ``policy`` in ``env`` and record every transition with its unsafe label.

    Parameters
    ----------
    env : gymnasium.Env
        A ``Discrete(n)`` action space (starting at 0); any observation space whose
        observations are arrays, ints or dicts of those.
    policy : "random", EpsilonGreedy, callable or CollectionPolicy, default "random"
        See :mod:`shieldkit.evaluation.policies`. A callable maps an observation to an
        action in ``[0, n)``.
    episodes, steps : int
        How much to record: exactly one of them. ``steps`` ends the last episode early
        (that step counts as truncated).
    seed : int, default 0
        Seeds the first ``env.reset`` and the policy's generator.
    unsafe : {"auto", "cost", "unsafe"} or callable, default "auto"
        Where a step's one-step label comes from: ``info["cost"] > 0``,
        ``info["unsafe"]``, ``"auto"`` (the latter if present, else the former, else
        safe), or a predicate ``(observation, action, next_observation, reward) ->
        bool``.
    horizon : int, default 1
        Horizon of ``TransitionData.labels`` (module docstring).
    max_steps : int, optional
        Truncate each episode after this many steps (besides the environment's own
        time limit).

    Returns
    -------
    TransitionData

    Raises
    ------
    InvalidInputError
        Before any step: a non-discrete action space, not exactly one of ``episodes`` and
        ``steps``, a bad ``policy``, ``unsafe``, ``horizon`` or ``max_steps``. During the
        run: an action outside the action space, or ``unsafe="cost"`` or
        ``unsafe="unsafe"`` with that key missing from a step's info.

    Examples
    --------
    >>> from shieldkit.envs import CliffWalkingEnv
    >>> data = collect_transitions(CliffWalkingEnv(6, 4), "random", episodes=3, seed=0,
    ...                            max_steps=40, horizon=3)
    >>> data.counts()
    {'steps': 120, 'episodes': 3, 'unsafe_visits': 25, 'distinct_pairs': 31,
     'unsafe_labels': 39, 'censored_labels': 6, 'horizon': 3}
    """
    n_actions = _check_discrete(env)
    if (episodes is None) == (steps is None):
        raise InvalidInputError(f"episodes == {episodes!r} and steps == {steps!r}: pass "
                                f"exactly one of them")
    episode_limit = (check_int(episodes, "episodes", min_value=1) if episodes is not None
                     else None)
    step_limit = check_int(steps, "steps", min_value=1) if steps is not None else None
    horizon = check_int(horizon, "horizon", min_value=1)
    cap = check_int(max_steps, "max_steps", min_value=1) if max_steps is not None else None
    seed = check_int(seed, "seed")
    act = as_policy(policy).act
    read_unsafe = _unsafe_reader(unsafe)
    rng = np.random.default_rng(seed)
    everything = np.ones(n_actions, dtype=bool)
    obs_list: list[Any] = []
    next_list: list[Any] = []
    actions: list[int] = []
    rewards: list[float] = []
    flags: list[bool] = []
    episode_ids: list[int] = []
    ended: list[bool] = []
    cut: list[bool] = []
    episode = 0
    while (episode_limit is None or episode < episode_limit) and (
            step_limit is None or len(actions) < step_limit):
        obs, info = env.reset(seed=seed if episode == 0 else None)
        obs = _snapshot(obs)
        in_episode = 0
        while True:
            mask = _mask(info, everything)
            action = _check_action(act(obs, mask, rng), n_actions, policy)
            next_obs, reward, terminated, truncated, info = env.step(action)
            next_obs = _snapshot(next_obs)
            in_episode += 1
            obs_list.append(obs)
            next_list.append(next_obs)
            # Through a ShieldWrapper the outcome is that of the action the shield
            # executed: recording the proposal would label a blocked unsafe move safe.
            actions.append(_executed(action, info))
            rewards.append(float(reward))
            flags.append(read_unsafe(obs, action, next_obs, float(reward), info))
            episode_ids.append(episode)
            stop = bool(truncated) or (cap is not None and in_episode >= cap) or (
                step_limit is not None and len(actions) >= step_limit)
            ended.append(bool(terminated))
            cut.append(stop and not terminated)
            if terminated or stop:
                break
            obs = next_obs
        episode += 1
    return _data(obs_list, next_list, actions, rewards, flags, episode_ids, ended, cut,
                 horizon)


def _data(obs_list: list[Any], next_list: list[Any], actions: list[int],
          rewards: list[float], flags: list[bool], episode_ids: list[int],
          ended: list[bool], cut: list[bool], horizon: int) -> TransitionData:
    unsafe_arr = np.asarray(flags, dtype=bool)
    episode_arr = np.asarray(episode_ids, dtype=np.int64)
    truncated_arr = np.asarray(cut, dtype=bool)
    labels = horizon_labels(unsafe_arr, episode_arr, horizon)
    return TransitionData(
        observations=_stack(obs_list), actions=np.asarray(actions, dtype=np.int64),
        next_observations=_stack(next_list), rewards=np.asarray(rewards, dtype=np.float64),
        unsafe=unsafe_arr, labels=labels, horizon=horizon,
        censored=_censored(labels, episode_arr, truncated_arr, horizon),
        episode=episode_arr, terminated=np.asarray(ended, dtype=bool),
        truncated=truncated_arr)


def _check_discrete(env: Any) -> int:
    space = getattr(env, "action_space", None)
    n = getattr(space, "n", None)
    start = int(getattr(space, "start", 0))
    if space is None or n is None or np.ndim(n) != 0 or start != 0:
        raise InvalidInputError(f"env.action_space == {space!r}; collect_transitions needs "
                                f"a Discrete(n) action space starting at 0")
    return int(n)


def _mask(info: dict[str, Any], everything: np.ndarray) -> np.ndarray:
    mask = info.get("action_mask")
    return everything if mask is None else np.asarray(mask, dtype=bool)


def _check_action(action: Any, n_actions: int, policy: Any) -> int:
    if isinstance(action, bool) or not isinstance(action, int | np.integer) or not (
            0 <= action < n_actions):
        raise InvalidInputError(f"policy {policy!r} returned action == {action!r}, must be "
                                f"an int in [0, {n_actions})")
    return int(action)
