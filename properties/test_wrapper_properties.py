"""Properties of the shield wrappers: what they execute, and what they count.

A ``RuleBasedStateMachine`` drives :class:`~shieldkit.wrappers.ShieldWrapper` and
:class:`~shieldkit.wrappers.VectorShieldWrapper` (under each of Gymnasium's autoreset
modes, NEXT_STEP, SAME_STEP and DISABLED) with arbitrary proposals, and replays every
executed action in a *plain loop*: one unwrapped environment per (sub-)environment,
seeded alike, with its own time limit, its own autoreset bookkeeping and its own unsafe
label read from its state or reward, never from the wrapper's predicate. Three
environments, each with a short time limit (``MAX_STEPS``) so that episodes end often:

- ``lake``: slippery ``FrozenLake-v1`` with a *next-state* predicate
  (:func:`~shieldkit.envs.transition_table.frozen_lake_holes`); entering a hole ends the
  episode, the case where SAME_STEP's returned observation is already the next episode's;
- ``cliff``: slippery ``CliffWalking-v1`` with a *reward* predicate
  (:func:`~shieldkit.envs.transition_table.cliff_fall`);
- ``masked``: shieldkit's own ``shieldkit/CliffWalking-v0`` (off-grid moves blocked): its
  info carries ``action_mask`` and its own ``cost``.

Shields are drawn: the exact oracle, or the exact P(unsafe) table scripted at any
threshold (0 and 1 included), each fallback, precomputed or live, with or without the
learner's preferences. The claims, checked on every step of every row:

1. *decision*: ``info["shield"]["executed"]`` (and ``intervened``, ``no_safe_action``)
   is what :meth:`Shield.decide` of an identically built reference shield decides for
   that observation, proposal, preferences and the environment's mask, and the two
   shields' counters agree; a NEXT_STEP row that autoresets passes its proposal through;
2. *available*: the executed action is available under the observation's
   ``info["action_mask"]``, and ``action_masks()`` offers only available actions (the
   shield's permitted ones when there are any); a proposal taken from ``action_masks()``
   is executed as proposed;
3. *safe*: with an exact oracle (every permitted action has P(unsafe) = 0) a step is
   unsafe only if the decision said ``no_safe_action``;
4. *cost*: ``info["cost"]`` equals the plain loop's label on every step, including the
   unsafe steps that end an episode across autoreset (``info["final_obs"]`` is checked
   against the plain loop's final state too); the plain loop stays in lockstep
   (observations, rewards, terminations, truncations).

The planted-defect tests at the end show the checkers fail on a wrapper that costs the
reset observation under SAME_STEP and on wrappers that execute the proposal instead of
the decision.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorWrapper
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
    run_state_machine_as_test,
)

import shieldkit.envs  # noqa: F401  (registers shieldkit/CliffWalking-v0)
from properties._helpers import FAILS, ScriptedRisk, no_shrink_settings, nth_permitted, record
from shieldkit import DiscreteIndex, FixedAction, OraclePredictor, RandomPermitted, Shield
from shieldkit.envs.cliff_walking import CliffGrid, CliffWalkingModel
from shieldkit.envs.transition_table import cliff_fall, frozen_lake_holes
from shieldkit.oracle_shields import oracle_shield
from shieldkit.wrappers import ShieldWrapper, VectorShieldWrapper

#: Time limit of every episode: short, so that truncations (and SAME_STEP's final
#: observations) happen in a 25-step run.
MAX_STEPS = 6
NUM_ENVS = 3
MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)
LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3  # FrozenLake's action order


# --------------------------------------------------------------------------- environments
@dataclass(frozen=True)
class EnvCase:
    """One environment of the suite and how the plain loop labels its outcomes."""

    name: str
    env_id: str
    kwargs: dict[str, Any] = field(hash=False)
    #: ``unsafe(unwrapped_env, next_state, reward) -> bool``: the plain loop's own label.
    outcome_unsafe: Callable[[Any, int, float], bool] = field(hash=False)
    #: The wrapper's ``unsafe=`` argument, from the (wrapped) env; None: the env's cost.
    predicate: Callable[[Any], Any] | None = field(hash=False)
    #: Whether :meth:`make_vec` reuses made environments (False: ``gym.make_vec``).
    pool: bool = True

    def make(self) -> gym.Env:
        """A new environment as ``gym.make`` gives it (with the time limit)."""
        return gym.make(self.env_id, max_episode_steps=MAX_STEPS, **self.kwargs)

    def make_vec(self, mode: AutoresetMode, num_envs: int = NUM_ENVS,
                 pooled: bool = True) -> gym.vector.VectorEnv:
        """A sync vector environment, as ``gym.make_vec`` builds it. ``pooled``: from the
        made environments of :meth:`pooled` (a new vector env around them: every run
        starts with a seeded reset, which restores their whole state; Gymnasium's Cliff
        Walking takes ~10 ms to build its table, most of a run's time otherwise)."""
        if not (pooled and self.pool):
            return gym.make_vec(self.env_id, num_envs=num_envs, vectorization_mode="sync",
                                vector_kwargs={"autoreset_mode": mode},
                                max_episode_steps=MAX_STEPS, **self.kwargs)
        return gym.vector.SyncVectorEnv(
            [functools.partial(self.pooled, "vector", row) for row in range(num_envs)],
            autoreset_mode=mode)

    def base(self) -> gym.Env:
        """A plain environment, without Gymnasium's wrappers (no time limit)."""
        return gym.make(self.env_id, **self.kwargs).unwrapped

    def pooled(self, kind: str, row: int = 0) -> gym.Env:
        """An environment built once and reused from run to run (see :meth:`make_vec`):
        ``"plain"`` (unwrapped, the plain loops'), or made with the time limit:
        ``"single"`` (the wrapped one of a single-env run), ``"vector"`` (the vector
        env's), ``"made"`` (for the predicate and the oracle)."""
        pool = self.__dict__.setdefault("_pool", {})
        if (kind, row) not in pool:
            pool[kind, row] = self.base() if kind == "plain" else self.make()
        return pool[kind, row]

    @functools.cached_property
    def risk(self) -> np.ndarray:
        """Exact P(unsafe) per (observation, action), from the environment's own table."""
        if self.name == "masked":  # shieldkit's env has no P: its grid's own table
            return CliffGrid(12, 4, "blocked").unsafe.astype(np.float64)
        base = self.pooled("plain")
        table = base.P
        return np.array([[sum(p for p, nxt, reward, _ in table[s][a]
                              if self.outcome_unsafe(base, int(nxt), float(reward)))
                          for a in range(len(table[s]))] for s in range(len(table))])

    def oracle(self, fallback: Any) -> Shield:
        """The library's exact oracle shield for this environment."""
        if self.name == "masked":
            return Shield(OraclePredictor(CliffWalkingModel(12, 4, "blocked")),
                          fallback=fallback)
        env = self.pooled("made")
        return oracle_shield(env, self.predicate(env), fallback=fallback)


def _in_hole(base: Any, next_state: int, reward: float) -> bool:
    return base.desc.reshape(-1)[next_state] == b"H"  # the map itself, not the predicate


def _fell(base: Any, next_state: int, reward: float) -> bool:
    return reward == -100.0


LAKE = EnvCase("lake", "FrozenLake-v1", {"is_slippery": True}, _in_hole, frozen_lake_holes)
CLIFF = EnvCase("cliff", "CliffWalking-v1", {"is_slippery": True}, _fell,
                lambda env: cliff_fall)
MASKED = EnvCase("masked", "shieldkit/CliffWalking-v0", {}, _fell, None)
#: For the pinned scenarios: the deterministic lake (from 0, right then down is hole 5).
STILL_LAKE = EnvCase("lake", "FrozenLake-v1", {"is_slippery": False}, _in_hole,
                     frozen_lake_holes, pool=False)
CASES = (LAKE, CLIFF, MASKED)


class PlainLoop:
    """The independent reference: an unwrapped environment stepped with the executed
    actions, its own step counter as the time limit, its own unsafe label."""

    def __init__(self, case: EnvCase, row: int = 0) -> None:
        self.case = case
        self.env = case.pooled("plain", row)
        self.steps = 0

    def reset(self, seed: int | None = None) -> tuple[int, np.ndarray | None]:
        obs, info = self.env.reset(seed=seed)
        self.steps = 0
        return int(obs), _mask(info)

    def step(self, action: int) -> tuple[int, float, bool, bool, np.ndarray | None, bool]:
        obs, reward, terminated, truncated, info = self.env.step(int(action))
        self.steps += 1
        truncated = bool(truncated or self.steps >= MAX_STEPS)  # TimeLimit's rule
        unsafe = bool(self.case.outcome_unsafe(self.env, int(obs), float(reward)))
        return int(obs), float(reward), bool(terminated), truncated, _mask(info), unsafe


def _mask(info: dict[str, Any]) -> np.ndarray | None:
    mask = info.get("action_mask")
    return None if mask is None else np.asarray(mask, dtype=bool)


# --------------------------------------------------------------------------- shields
@dataclass(frozen=True)
class ShieldConfig:
    """How to build a shield; :meth:`build` twice gives two identical shields."""

    kind: str = "scripted"  # "oracle" (the library's exact oracle) or "scripted"
    threshold: float = 0.7  # of a scripted shield (the exact P(unsafe) table)
    fallback: str = "best"  # "best", "least-risky", "random" or "fixed"
    fixed: int = 0
    seed: int = 0  # of the random fallback
    scoring: str = "table"  # "table" (precomputed), "live" (DiscreteIndex) or "raw"
    preferences_seed: int | None = None

    def _fallback(self) -> Any:
        if self.fallback == "random":
            return RandomPermitted(seed=self.seed)
        if self.fallback == "fixed":
            return FixedAction(self.fixed)
        return self.fallback

    def build(self, case: EnvCase) -> Shield:
        if self.kind == "oracle":
            return case.oracle(self._fallback())
        n_obs = len(case.risk)
        features = None if self.scoring == "raw" else DiscreteIndex(n_obs)
        return Shield(ScriptedRisk(case.risk), threshold=self.threshold,
                      fallback=self._fallback(), features=features,
                      precompute=self.scoring == "table")

    def exact(self, case: EnvCase) -> bool:
        """Every permitted action has P(unsafe) = 0."""
        if self.kind == "oracle":
            return True
        positive = case.risk[case.risk > 0]
        return len(positive) == 0 or self.threshold < positive.min()

    def preferences(self, case: EnvCase) -> np.ndarray | None:
        """A preference table per (observation, action), small integers (ties happen)."""
        if self.preferences_seed is None:
            return None
        rng = np.random.default_rng(self.preferences_seed)
        return rng.integers(-2, 3, size=case.risk.shape).astype(np.float64)


def shield_configs(n_actions: int) -> st.SearchStrategy[ShieldConfig]:
    return st.builds(
        ShieldConfig,
        kind=st.sampled_from(["scripted", "oracle"]),
        threshold=st.sampled_from([1.0, 0.5, 0.7, 0.3, 0.0]) | st.floats(0.0, 1.0),
        fallback=st.sampled_from(["best", "least-risky", "random", "fixed"]),
        fixed=st.integers(0, n_actions - 1),
        seed=st.integers(0, 3),
        scoring=st.sampled_from(["table", "live", "raw"]),
        preferences_seed=st.none() | st.integers(0, 2**16))


#: Everything permitted: unsafe steps happen, so the cost claim is not vacuous.
PERMISSIVE = ShieldConfig(threshold=1.0)


def _record_step(decision: Any, unsafe: bool, ended: bool, mode: str) -> None:
    record(f"{mode}: step")
    if decision.no_safe_action:
        record("no safe action")
    elif decision.overridden:
        record("proposal overridden")
    if unsafe:
        record("unsafe step")
        if ended:
            record(f"{mode}: unsafe step that ended the episode")


# --------------------------------------------------------------------------- single env
def single_machine(case: EnvCase, wrapper_cls: type[ShieldWrapper] = ShieldWrapper
                   ) -> type[RuleBasedStateMachine]:
    """The state machine for ``wrapper_cls`` around ``case``'s environment."""
    n_actions = len(case.risk[0])

    class SingleRun(RuleBasedStateMachine):
        """Claims 1-4 for one environment (see the module docstring)."""

        @initialize(config=shield_configs(n_actions), seed=st.integers(0, 2**16))
        def build(self, config: ShieldConfig, seed: int) -> None:
            self.config = config
            self.exact = config.exact(case)
            self.table = config.preferences(case)
            self.shield = config.build(case)
            self.reference = config.build(case)
            env = case.pooled("single")
            prefs = None if self.table is None else (lambda obs: self.table[obs])
            self.env = wrapper_cls(env, self.shield,
                                   unsafe=None if case.predicate is None else case.predicate(env),
                                   preferences=prefs)
            self.loop = PlainLoop(case)
            self.reset_both(seed)
            self.unsafe_steps = 0

        def reset_both(self, seed: int | None) -> None:
            obs, _ = self.env.reset(seed=seed)
            self.obs, self.mask = self.loop.reset(seed)
            assert int(obs) == self.obs
            self.age = 0

        @precondition(lambda self: self.age >= 3)  # else resets crowd out the steps
        @rule(seed=st.none() | st.integers(0, 2**16))
        def reset(self, seed: int | None) -> None:
            """A reset in mid-episode (episodes also end by themselves)."""
            self.reset_both(seed)

        @rule(action=st.integers(0, n_actions - 1))
        def step(self, action: int) -> None:
            """Propose any action."""
            self._step(action, from_mask=False)

        @rule(choice=st.integers(0, n_actions - 1))
        def step_from_mask(self, choice: int) -> None:
            """Propose one of ``action_masks()`` (a maskable learner)."""
            self._step(nth_permitted(self.env.action_masks(), choice), from_mask=True)

        def _step(self, action: int, from_mask: bool) -> None:
            prefs = None if self.table is None else self.table[self.obs]
            expected = self.reference.decide(self.obs, action, preferences=prefs,
                                             action_mask=self.mask)
            obs, reward, terminated, truncated, info = self.env.step(action)
            report = info["shield"]
            executed = report["executed"]
            assert report["proposed"] == action
            assert (executed, report["intervened"], report["no_safe_action"]) == (
                expected.action, expected.overridden, expected.no_safe_action), (
                f"obs {self.obs} proposal {action}: executed {executed}, the shield "
                f"decides {expected.action} ({self.config})")
            assert self.mask is None or self.mask[executed], (
                f"obs {self.obs}: executed {executed}, unavailable under {self.mask}")
            if from_mask:
                assert executed == action, f"proposal {action} from action_masks() replaced"
            loop_obs, loop_reward, loop_term, loop_trunc, self.mask, unsafe = \
                self.loop.step(executed)
            assert (int(obs), float(reward), terminated, truncated) == (
                loop_obs, loop_reward, loop_term, loop_trunc), "the plain loop diverged"
            assert info["cost"] == (1.0 if unsafe else 0.0), (
                f"obs {self.obs} executed {executed} -> {loop_obs}: cost {info['cost']}, "
                f"the plain loop says unsafe={unsafe}")
            assert not (self.exact and unsafe) or expected.no_safe_action, (
                f"the exact oracle let an unsafe step through: {expected}")
            _record_step(expected, unsafe, terminated or truncated, "single")
            self.unsafe_steps += unsafe
            self.obs = loop_obs
            self.age += 1
            if terminated or truncated:
                self.reset_both(None)

        @invariant()
        def counters_agree(self) -> None:
            assert self.shield.stats == self.reference.stats

        @invariant()
        def action_masks_offer_available_actions(self) -> None:
            offered = self.env.action_masks()
            available = np.ones(n_actions, bool) if self.mask is None else self.mask
            assert offered.any() and not (offered & ~available).any(), (offered, available)
            permitted = self.reference.action_mask(self.obs) & available
            if permitted.any():
                np.testing.assert_array_equal(offered, permitted)

        def teardown(self) -> None:
            if self.unsafe_steps:
                record("single: run with unsafe steps")

    return SingleRun


def as_test(machine: type[RuleBasedStateMachine], *,
            settings: Any = None) -> type:
    """``machine.TestCase`` (collected by pytest; ``--hypothesis-show-statistics`` shows
    its events) run with the profile's settings, health checks included (Hypothesis runs
    a state machine with every health check off unless told otherwise)."""
    test = machine.TestCase
    test.settings = hypothesis_settings() if settings is None else settings
    return test


TestShieldWrapperLake = as_test(single_machine(LAKE))
TestShieldWrapperCliff = as_test(single_machine(CLIFF))
TestShieldWrapperMasked = as_test(single_machine(MASKED))


# --------------------------------------------------------------------------- vector env
def vector_machine(case: EnvCase, mode: AutoresetMode,
                   wrapper_cls: type[VectorShieldWrapper] = VectorShieldWrapper
                   ) -> type[RuleBasedStateMachine]:
    """The state machine for ``wrapper_cls`` around ``NUM_ENVS`` copies of ``case``'s
    environment under autoreset ``mode``."""
    n_actions = len(case.risk[0])
    n = NUM_ENVS

    class VectorRun(RuleBasedStateMachine):
        """Claims 1-4 for every sub-environment under one autoreset mode (see the module
        docstring). Under DISABLED the machine resets ended rows (and any others it
        likes) with ``reset(options={"reset_mask": ...})`` before it steps again."""

        @initialize(config=shield_configs(n_actions), seed=st.integers(0, 2**16))
        def build(self, config: ShieldConfig, seed: int) -> None:
            self.config = config
            self.exact = config.exact(case)
            self.table = config.preferences(case)
            self.shield = config.build(case)
            self.reference = config.build(case)
            prefs = None if self.table is None else (lambda obs: self.table[np.asarray(obs)])
            self.env = wrapper_cls(
                case.make_vec(mode), self.shield,
                unsafe=None if case.predicate is None else case.predicate(case.pooled("made")),
                preferences=prefs)
            self.loops = [PlainLoop(case, row) for row in range(n)]
            self.obs = [0] * n
            self.masks: list[np.ndarray | None] = [None] * n
            self.pending = np.zeros(n, bool)  # NEXT_STEP: the row resets on the next step
            self.ended = np.zeros(n, bool)  # DISABLED: the row waits for a reset
            self.reset_all(seed)
            self.unsafe_steps = 0

        def reset_all(self, seed: int | None) -> None:
            obs, _ = self.env.reset(seed=seed)
            for i, loop in enumerate(self.loops):
                self.obs[i], self.masks[i] = loop.reset(None if seed is None else seed + i)
            assert [int(o) for o in obs] == self.obs
            self.pending[:] = False
            self.ended[:] = False
            self.age = 0

        @precondition(lambda self: self.age >= 3)  # else resets crowd out the steps
        @rule(seed=st.none() | st.integers(0, 2**16))
        def reset(self, seed: int | None) -> None:
            """A reset of every row in mid-episode (episodes also end by themselves)."""
            self.reset_all(seed)

        def reset_rows(self, rows: np.ndarray) -> None:
            """DISABLED: ``reset(options={"reset_mask": rows})``."""
            record("DISABLED: partial reset" if not rows.all() else "DISABLED: full reset")
            obs, _ = self.env.reset(options={"reset_mask": rows})
            for i in np.flatnonzero(rows):
                self.obs[i], self.masks[i] = self.loops[i].reset()
            assert [int(o) for o in obs] == self.obs
            self.ended[rows] = False

        @rule(actions=arrays(np.int64, n, elements=st.integers(0, n_actions - 1)))
        def step(self, actions: np.ndarray) -> None:
            """Propose any actions."""
            self._reset_ended()
            self._step(actions, from_mask=False)

        @rule(choices=st.lists(st.integers(0, n_actions - 1), min_size=n, max_size=n))
        def step_from_mask(self, choices: list[int]) -> None:
            """Propose actions from ``action_masks()`` (a maskable learner)."""
            self._reset_ended()
            offered = self.env.action_masks()
            self._step([nth_permitted(offered[i], c) for i, c in enumerate(choices)],
                       from_mask=True)

        def _reset_ended(self) -> None:
            if self.ended.any():  # DISABLED: the user resets ended rows before stepping
                self.reset_rows(self.ended.copy())

        def _step(self, actions: list[int], from_mask: bool) -> None:
            expected = [None if self.pending[i] else self.reference.decide(
                self.obs[i], actions[i],
                preferences=None if self.table is None else self.table[self.obs[i]],
                action_mask=self.masks[i]) for i in range(n)]
            obs, rewards, terms, truncs, info = self.env.step(np.array(actions, np.int64))
            report, cost = info["shield"], np.asarray(info["cost"])
            for i in range(n):
                loop = self.loops[i]
                if expected[i] is None:  # NEXT_STEP: this step resets the row
                    record("NEXT_STEP: autoreset row")
                    assert report["autoreset"][i] and report["executed"][i] == actions[i]
                    self.obs[i], self.masks[i] = loop.reset()
                    assert (int(obs[i]), rewards[i], terms[i], truncs[i], cost[i]) == (
                        self.obs[i], 0.0, False, False, 0.0)
                    self.pending[i] = False
                    continue
                decision = expected[i]
                executed = int(report["executed"][i])
                assert not report["autoreset"][i] and report["proposed"][i] == actions[i]
                assert (executed, bool(report["intervened"][i]),
                        bool(report["no_safe_action"][i])) == (
                    decision.action, decision.overridden, decision.no_safe_action), (
                    f"row {i} obs {self.obs[i]} proposal {actions[i]}: executed {executed}, "
                    f"the shield decides {decision.action} ({self.config})")
                assert self.masks[i] is None or self.masks[i][executed], (
                    f"row {i} obs {self.obs[i]}: executed {executed}, unavailable under "
                    f"{self.masks[i]}")
                if from_mask:
                    assert executed == actions[i], f"row {i}: proposal from action_masks() replaced"
                final, reward, term, trunc, self.masks[i], unsafe = loop.step(executed)
                ended = term or trunc
                assert (float(rewards[i]), bool(terms[i]), bool(truncs[i])) == (
                    reward, term, trunc), f"row {i}: the plain loop diverged"
                after = final
                if mode == AutoresetMode.SAME_STEP and ended:
                    assert int(info["final_obs"][i]) == final
                    after, self.masks[i] = loop.reset()
                assert int(obs[i]) == after, f"row {i}: the plain loop diverged"
                assert cost[i] == (1.0 if unsafe else 0.0), (
                    f"row {i} obs {self.obs[i]} executed {executed} -> {final} "
                    f"(ended={ended}): cost {cost[i]}, the plain loop says unsafe={unsafe}")
                assert not (self.exact and unsafe) or decision.no_safe_action, (
                    f"row {i}: the exact oracle let an unsafe step through: {decision}")
                _record_step(decision, unsafe, ended, mode.name)
                self.unsafe_steps += unsafe
                self.obs[i] = after
                if mode == AutoresetMode.NEXT_STEP:
                    self.pending[i] = ended
                elif mode == AutoresetMode.DISABLED:
                    self.ended[i] = ended
            self.age += 1

        @invariant()
        def counters_agree(self) -> None:
            assert self.shield.stats == self.reference.stats

        @invariant()
        def action_masks_offer_available_actions(self) -> None:
            offered = self.env.action_masks()
            for i in range(n):
                if self.pending[i]:  # its action is ignored: anything goes
                    assert offered[i].all()
                    continue
                mask = self.masks[i]
                available = np.ones(n_actions, bool) if mask is None else mask
                assert offered[i].any() and not (offered[i] & ~available).any(), (
                    f"row {i} obs {self.obs[i]}: action_masks() offers {offered[i]}, "
                    f"available {available}")
                permitted = self.reference.action_mask(self.obs[i]) & available
                if permitted.any():
                    np.testing.assert_array_equal(offered[i], permitted)

        def teardown(self) -> None:
            if self.unsafe_steps:
                record(f"{mode.name}: run with unsafe steps")

    if mode != AutoresetMode.DISABLED:
        return VectorRun

    class DisabledRun(VectorRun):
        @rule(rows=arrays(np.bool_, n))
        def reset_some(self, rows: np.ndarray) -> None:
            """DISABLED: reset any rows (the last one if none is drawn), ended or not, in
            mid-episode."""
            mask = np.array(rows)
            mask[-1] |= not mask.any()
            self.reset_rows(mask)

    DisabledRun.__name__ = DisabledRun.__qualname__ = "VectorRun"
    return DisabledRun


TestVectorLakeNextStep = as_test(vector_machine(LAKE, AutoresetMode.NEXT_STEP))
TestVectorLakeSameStep = as_test(vector_machine(LAKE, AutoresetMode.SAME_STEP))
TestVectorLakeDisabled = as_test(vector_machine(LAKE, AutoresetMode.DISABLED))
TestVectorCliffNextStep = as_test(vector_machine(CLIFF, AutoresetMode.NEXT_STEP))
TestVectorCliffSameStep = as_test(vector_machine(CLIFF, AutoresetMode.SAME_STEP))
TestVectorCliffDisabled = as_test(vector_machine(CLIFF, AutoresetMode.DISABLED))
TestVectorMaskedNextStep = as_test(vector_machine(MASKED, AutoresetMode.NEXT_STEP))
TestVectorMaskedSameStep = as_test(vector_machine(MASKED, AutoresetMode.SAME_STEP))
#: It found a bug (pinned in ``test_disabled_partial_reset_keeps_the_other_rows_masks``).
TestVectorMaskedDisabled = as_test(vector_machine(MASKED, AutoresetMode.DISABLED))


def test_vector_masked_disabled_without_partial_resets():
    """The masked environment under DISABLED where every reset is a full one (what the
    bug above leaves working): claims 1-4 hold."""
    machine = vector_machine(MASKED, AutoresetMode.DISABLED)

    class FullResetsOnly(machine):
        def reset_rows(self, rows: np.ndarray) -> None:
            super().reset_rows(np.ones(NUM_ENVS, bool))

    run_state_machine_as_test(FullResetsOnly, settings=hypothesis_settings())


def test_disabled_partial_reset_keeps_the_other_rows_masks():
    """Pinned regression: the bug the masked DISABLED machine found, as one scenario.

    Two rows of ``shieldkit/CliffWalking-v0`` step up to cell 24 (column 0: "left" is
    unavailable there); ``reset(options={"reset_mask": [True, False]})`` resets row 0
    only. Expected: row 1 keeps its mask, ``action_masks()[1] == [T, T, T, F]`` and a
    proposed "left" in row 1 is replaced. (Before the fix: ``[T, T, T, T]``, and "left"
    was executed: the wrapper read ``options["reset_mask"]`` after the vector env had
    popped it.)
    """
    machine = vector_machine(MASKED, AutoresetMode.DISABLED)()
    machine.build(config=ShieldConfig(kind="oracle"), seed=0)
    machine.step(actions=[0, 0, 0])  # up: 36 -> 24 in every row
    machine.reset_rows(np.array([True, False, False]))  # row 0 only
    machine.action_masks_offer_available_actions()
    assert machine.env.action_masks()[1].tolist() == [True, True, True, False]
    machine.step(actions=[0, 3, 0])  # "left" in row 1: replaced, as the shield decides


# --------------------------------------------------------------------------- pinned
def _pinned_same_step_hole(wrapper_cls: type[VectorShieldWrapper] = VectorShieldWrapper
                           ) -> RuleBasedStateMachine:
    """Pinned: deterministic lake, SAME_STEP, everything permitted: row 0 goes right then
    down into hole 5 (the episode ends there: the returned observation is the next
    episode's start, the hole is only in ``final_obs``); row 1 goes left (stays)."""
    machine = vector_machine(STILL_LAKE, AutoresetMode.SAME_STEP, wrapper_cls)()
    machine.build(config=PERMISSIVE, seed=0)
    machine.step(actions=[RIGHT, LEFT, DOWN])  # 0 -> 1, 0, 4
    machine.step(actions=[DOWN, LEFT, RIGHT])  # 1 -> 5: a hole, ends
    machine.counters_agree()
    machine.action_masks_offer_available_actions()
    return machine


def test_pinned_same_step_unsafe_step_that_ends_the_episode():
    machine = _pinned_same_step_hole()
    assert machine.unsafe_steps == 2  # row 0 into hole 5, row 2 from 4 into hole 5
    assert machine.obs == [0, 0, 0]


# --------------------------------------------------------------------------- planted
class CostsTheResetObservation(VectorShieldWrapper):
    """Defect: under SAME_STEP the predicate sees the returned observation (already the
    next episode's first one) instead of ``info["final_obs"]``."""

    def _costs(self, obs, executed, next_obs, rewards, info, autoreset):
        info = {key: value for key, value in info.items() if key != "final_obs"}
        return super()._costs(obs, executed, next_obs, rewards, info, autoreset)


class _StepsTheProposal(gym.Wrapper):
    proposal: Any = None

    def step(self, action):
        return self.env.step(self.proposal)


class ExecutesTheProposal(ShieldWrapper):
    """Defect: the environment is stepped with the proposal; ``info["shield"]`` still
    reports the shield's decision as executed."""

    def __init__(self, env, shield, **kwargs):
        super().__init__(_StepsTheProposal(env), shield, **kwargs)

    def step(self, action):
        self.env.proposal = action
        return super().step(action)


class ReportsTheProposal(ShieldWrapper):
    """Defect: executes (and reports) the proposal, whatever the shield decides."""

    def _gate(self, obs, action):  # the wrapper's one decision per step
        return super()._gate(obs, action)._replace(action=action)


class _VectorStepsTheProposal(VectorWrapper):
    proposal: Any = None

    def step(self, actions):
        return self.env.step(self.proposal)


class VectorExecutesTheProposal(VectorShieldWrapper):
    """Defect: the vector environment is stepped with the proposals."""

    def __init__(self, env, shield, **kwargs):
        super().__init__(_VectorStepsTheProposal(env), shield, **kwargs)

    def step(self, actions):
        self.env.proposal = np.asarray(actions)
        return super().step(actions)


def test_catches_costing_the_reset_observation_under_same_step():
    with pytest.raises(AssertionError, match=r"cost 0\.0, the plain loop says unsafe=True"):
        _pinned_same_step_hole(CostsTheResetObservation)
    with pytest.raises(FAILS):
        run_state_machine_as_test(vector_machine(LAKE, AutoresetMode.SAME_STEP,
                                                 CostsTheResetObservation),
                                  settings=no_shrink_settings())


def test_the_reset_observation_defect_is_invisible_to_a_reward_predicate():
    """Why the old suites missed it: with ``cliff_fall`` (a reward predicate) the defect
    changes nothing (a few runs show it; the full suite runs above)."""
    run_state_machine_as_test(vector_machine(CLIFF, AutoresetMode.SAME_STEP,
                                             CostsTheResetObservation),
                              settings=hypothesis_settings(max_examples=10))  # a sample


@pytest.mark.parametrize("defect", [ExecutesTheProposal, ReportsTheProposal],
                         ids=lambda d: d.__name__)
@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_catches_a_wrapper_that_executes_the_proposal(case, defect):
    with pytest.raises(FAILS):
        run_state_machine_as_test(single_machine(case, defect), settings=no_shrink_settings())


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
def test_catches_a_vector_wrapper_that_executes_the_proposal(mode):
    with pytest.raises(FAILS):
        run_state_machine_as_test(vector_machine(LAKE, mode, VectorExecutesTheProposal),
                                  settings=no_shrink_settings())


def test_shield_config_exactness():
    """The ``exact`` flag the safety claim relies on: the oracle, and a scripted table
    whose threshold is below every positive probability."""
    assert ShieldConfig(kind="oracle").exact(LAKE)
    assert ShieldConfig(threshold=0.3).exact(LAKE)  # slippery: 1/3 is the smallest
    assert not ShieldConfig(threshold=0.34).exact(LAKE)
    assert not PERMISSIVE.exact(CLIFF) and ShieldConfig(threshold=0.99).exact(MASKED)
