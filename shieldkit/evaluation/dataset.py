"""The transition record and its collector, for any Gymnasium environment and policy.

The contextual-affordance workflow: run a policy in a *controlled* setup (a safer or
smaller variant of the task), record every transition with an ``unsafe`` label, fit an
effect predictor on (state features, action) -> label, and shield the *full* setup with
it. :func:`collect_transitions` does the recording for any environment with a discrete
action space (through the one episode loop,
:func:`~shieldkit.evaluation.episodes.run_episodes`) and returns a
:class:`TransitionData`, shieldkit's one record of transitions, which also counts what
the data cost: the steps taken and the unsafe visits spent in the controlled setup. The
paper's collection (a SARSA agent exploring at epsilon 0.9,
:func:`~shieldkit.evaluation.collect.collect`) is this collector with a learning policy.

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

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from shieldkit._validation import check_choice, check_int
from shieldkit.errors import InvalidInputError
from shieldkit.evaluation.episodes import run_episodes
from shieldkit.evaluation.policies import as_agent
from shieldkit.info import COST, UNSAFE, executed_action, is_unsafe, reached_goal
from shieldkit.types import UnsafePredicate

#: How a step's unsafe label is read: ``"auto"`` (``info["unsafe"]`` if present, else
#: ``info["cost"] > 0``), ``"cost"`` or ``"unsafe"`` (that key, which must be present).
UNSAFE_SOURCES = ("auto", COST, UNSAFE)

__all__ = ["UNSAFE_SOURCES", "TransitionData", "UnsafePredicate", "collect_transitions",
           "horizon_labels"]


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


@dataclass(frozen=True)
class TransitionData:
    """Recorded transitions, in order: shieldkit's one record of them.

    :func:`collect_transitions` records one (and :func:`~shieldkit.evaluation.collect`,
    the paper's collection, too); :meth:`from_arrays` builds one from arrays recorded
    elsewhere.

    Attributes
    ----------
    observations : ndarray of shape (n,) + observation shape, or dict of str to such arrays
        Observation before each step (int64 of shape (n,) for a ``Discrete`` space; one
        array per key for a ``Dict`` space).
    actions : ndarray of shape (n,), int64
        The action each step executed: through a
        :class:`~shieldkit.wrappers.ShieldWrapper`, the shield's
        (``info["shield"]["executed"]``), not the policy's proposal.
    next_observations : like ``observations``, or None
        Observation after each step (None when not recorded).
    rewards : ndarray of shape (n,), float64
        NaN where not recorded.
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
    goal : ndarray of shape (n,), bool, or None
        Whether the step ended its episode at the goal
        (:func:`shieldkit.info.reached_goal`); None when not recorded.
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
    goal: np.ndarray | None = None

    @classmethod
    def from_arrays(cls, observations: Any, actions: Any, unsafe: Any, episode: Any, *,
                    next_observations: Any = None, rewards: Any = None,
                    terminated: Any = None, truncated: Any = None, goal: Any = None,
                    horizon: int = 1) -> TransitionData:
        """A record of transitions recorded elsewhere, labelled with ``horizon``.

        Parameters
        ----------
        observations : array-like of shape (n, ...), or dict of str to such arrays
        actions : array-like of int, shape (n,)
        unsafe : array-like of bool, shape (n,)
        episode : array-like of int, shape (n,)
            Episode index of each step (each episode's steps contiguous).
        next_observations : like ``observations``, optional
        rewards : array-like of float, shape (n,), optional
            Default NaN (not recorded).
        terminated, truncated : array-like of bool, shape (n,), optional
            Default all False: the labels then count as exact (nothing censored).
        goal : array-like of bool, shape (n,), optional
        horizon : int, default 1

        Raises
        ------
        InvalidInputError
            An array whose length is not ``len(actions)``, or a bad ``horizon``.
        """
        actions = np.asarray(actions, dtype=np.int64).reshape(-1)
        n = len(actions)

        def vector(value: Any, name: str, dtype: Any, default: Any) -> np.ndarray:
            array = (np.full(n, default, dtype=dtype) if value is None
                     else np.asarray(value, dtype=dtype).reshape(-1))
            if len(array) != n:
                raise InvalidInputError(f"{name} has {len(array)} entries, must have "
                                        f"len(actions) == {n}")
            return array

        unsafe_arr = vector(unsafe, "unsafe", bool, False)
        episode_arr = vector(episode, "episode", np.int64, 0)
        truncated_arr = vector(truncated, "truncated", bool, False)
        for name, value in (("observations", observations),
                            ("next_observations", next_observations)):
            if value is not None and _length(value) != n:
                raise InvalidInputError(f"{name} has {_length(value)} entries, must have "
                                        f"len(actions) == {n}")
        horizon = check_int(horizon, "horizon", min_value=1)
        labels = horizon_labels(unsafe_arr, episode_arr, horizon)
        return cls(observations=observations, actions=actions,
                   next_observations=next_observations,
                   rewards=vector(rewards, "rewards", np.float64, np.nan),
                   unsafe=unsafe_arr, labels=labels, horizon=horizon,
                   censored=_censored(labels, episode_arr, truncated_arr, horizon),
                   episode=episode_arr,
                   terminated=vector(terminated, "terminated", bool, False),
                   truncated=truncated_arr,
                   goal=None if goal is None else vector(goal, "goal", bool, False))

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

    def n_distinct_pairs(self, state_index: Callable[[Any], int] | None = None) -> int:
        """Distinct (observation, action) pairs recorded: observations compared exactly
        (on a continuous space nearly every step is its own pair), or, with
        ``state_index`` (for example ``Boxes.cell``), their cells."""
        if len(self) == 0:
            return 0
        if state_index is not None:
            states = np.array([state_index(o) for o in self._each_observation()],
                              dtype=np.float64).reshape(len(self), -1)
        else:
            states = self.state_rows()
        rows = np.column_stack([states, self.actions.astype(np.float64)])
        return len(np.unique(rows, axis=0))

    def horizon_labels(self, horizon: int) -> np.ndarray:
        """The labels of another horizon (:func:`horizon_labels`), bool of shape (n,):
        ``self.with_horizon(horizon).labels``."""
        return horizon_labels(self.unsafe, self.episode, horizon)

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

    def _each_observation(self) -> Iterator[Any]:
        observations = self.observations
        if isinstance(observations, dict):
            return ({key: array[i] for key, array in observations.items()}
                    for i in range(len(self)))
        return iter(observations)

    def _take(self, index: slice) -> TransitionData:
        def cut(value: Any) -> Any:
            if value is None:
                return None
            if isinstance(value, dict):
                return {key: array[index] for key, array in value.items()}
            return value[index]

        return replace(self, observations=cut(self.observations), actions=self.actions[index],
                       next_observations=cut(self.next_observations),
                       rewards=self.rewards[index], unsafe=self.unsafe[index],
                       labels=self.labels[index], censored=self.censored[index],
                       episode=self.episode[index], terminated=self.terminated[index],
                       truncated=self.truncated[index], goal=cut(self.goal))


def _length(observations: Any) -> int:
    if isinstance(observations, dict):
        lengths = {len(array) for array in observations.values()}
        return lengths.pop() if len(lengths) == 1 else -1
    return len(observations)


def _rows(observations: Any, n: int) -> np.ndarray:
    if isinstance(observations, dict):
        parts = [np.asarray(a, dtype=np.float64).reshape(n, -1) for a in observations.values()]
        return np.concatenate(parts, axis=1) if parts else np.zeros((n, 0))
    return np.asarray(observations, dtype=np.float64).reshape(n, -1)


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
        return lambda obs, action, nxt, reward, info: is_unsafe(info)

    def keyed(obs: Any, action: int, nxt: Any, reward: float, info: dict[str, Any]) -> bool:
        if source not in info:
            raise InvalidInputError(
                f"unsafe == {source!r}, but the step's info has no {source!r} key (keys: "
                f"{sorted(info)}); wrap the environment in shieldkit.wrappers.LabelUnsafe "
                f"or pass a predicate (observation, action, next_observation, reward) -> bool")
        value = info[source]
        return bool(value > 0) if source == COST else bool(value)
    return keyed


class _Recorder:
    """The episode loop's ``on_step`` for :func:`collect_transitions`: one list per
    recorded array (the loop hands it copies of the observations)."""

    def __init__(self, read_unsafe: Callable[..., bool]):
        self.read_unsafe = read_unsafe
        self.observations: list[Any] = []
        self.next_observations: list[Any] = []
        self.actions: list[int] = []
        self.rewards: list[float] = []
        self.unsafe: list[bool] = []
        self.episode: list[int] = []
        self.terminated: list[bool] = []
        self.goal: list[bool] = []

    def __call__(self, obs: Any, action: int, reward: float, next_obs: Any,
                 info: dict[str, Any], episode: int, terminated: bool) -> None:
        # Through a ShieldWrapper the outcome is that of the action the shield
        # executed: recording the proposal would label a blocked unsafe move safe.
        executed = executed_action(info, action)
        self.observations.append(obs)
        self.next_observations.append(next_obs)
        self.actions.append(executed)
        self.rewards.append(float(reward))
        self.unsafe.append(self.read_unsafe(obs, executed, next_obs, float(reward), info))
        self.episode.append(episode)
        self.terminated.append(bool(terminated))
        self.goal.append(reached_goal(info, terminated))

    def data(self, horizon: int) -> TransitionData:
        episode = np.asarray(self.episode, dtype=np.int64)
        terminated = np.asarray(self.terminated, dtype=bool)
        # The loop ends an episode at its termination or at its cut (the environment's
        # truncation, max_steps or the steps budget): a last step that did not
        # terminate was cut.
        last = np.r_[episode[1:] != episode[:-1], True] if len(episode) else episode
        return TransitionData.from_arrays(
            _stack(self.observations), self.actions, self.unsafe, episode,
            next_observations=_stack(self.next_observations), rewards=self.rewards,
            terminated=terminated, truncated=last.astype(bool) & ~terminated,
            goal=self.goal, horizon=horizon)


def collect_transitions(env: Any, policy: Any = "random", *, episodes: int | None = None,
                        steps: int | None = None, seed: int = 0, unsafe: Any = "auto",
                        horizon: int = 1, max_steps: int | None = None) -> TransitionData:
    """Run ``policy`` in ``env`` and record every transition with its unsafe label.

    Parameters
    ----------
    env : gymnasium.Env
        A ``Discrete(n)`` action space (starting at 0); any observation space whose
        observations are arrays, ints or dicts of those.
    policy : "random", EpsilonGreedy, AgentPolicy, callable or CollectionPolicy
        Default "random". See :mod:`shieldkit.evaluation.policies`. A callable maps an
        observation to an action in ``[0, n)``; a policy with ``update`` learns from
        every recorded step (:class:`~shieldkit.evaluation.policies.AgentPolicy`).
    episodes, steps : int
        How much to record: exactly one of them. ``steps`` ends the last episode early
        (that step counts as truncated).
    seed : int, default 0
        Seeds the first ``env.reset`` and the policy's generator.
    unsafe : {"auto", "cost", "unsafe"} or callable, default "auto"
        Where a step's one-step label comes from: ``info["cost"] > 0``,
        ``info["unsafe"]``, ``"auto"`` (the latter if present, else the former, else
        safe: :func:`shieldkit.info.is_unsafe`), or a predicate ``(observation, action,
        next_observation, reward) -> bool`` (``action``: the executed one).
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
    episodes = check_int(episodes, "episodes", min_value=1) if episodes is not None else None
    steps = check_int(steps, "steps", min_value=1) if steps is not None else None
    horizon = check_int(horizon, "horizon", min_value=1)
    cap = check_int(max_steps, "max_steps", min_value=1) if max_steps is not None else None
    seed = check_int(seed, "seed")
    agent = as_agent(policy, np.random.default_rng(seed), n_actions)
    record = _Recorder(_unsafe_reader(unsafe))
    run_episodes(env, agent, episodes=episodes, steps=steps, seed=seed, state_index=_same,
                 max_steps=cap, on_step=record)
    return record.data(horizon)


def _same(observation: Any) -> Any:
    return observation


def _check_discrete(env: Any) -> int:
    space = getattr(env, "action_space", None)
    n = getattr(space, "n", None)
    start = int(getattr(space, "start", 0))
    if space is None or n is None or np.ndim(n) != 0 or start != 0:
        raise InvalidInputError(f"env.action_space == {space!r}; collect_transitions needs "
                                f"a Discrete(n) action space starting at 0")
    return int(n)
