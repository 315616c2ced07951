"""Formal analysis against Storm on the same models, in the same run.

The issue's goal: for a random sparse MDP of 100,000 states, 4 actions and 3 successors per
action, the H = 50 value iteration within 2x of Storm's model-checking time. Baseline:
Storm's ``model_checking`` of ``Pmin=? [F<=50 "unsafe"]`` on the already-built model, the
values read out (``get_value_vector``); the property is parsed beforehand. Rows:
:func:`~shieldkit.formal.analyse` and ``reach_probability`` from the FiniteMDP (graph
search, restriction and iteration included: nothing is cached between calls).

The models (seeded; 3 distinct uniform successors per action, Dirichlet(1, 1, 1)
probabilities, 5% unsafe states):

- ``brief``: as stated. It is degenerate: about 95% of the states are in the winning
  region (risk 0 for ever), so both sides are mostly graph search;
- ``falls``: every action also falls with probability U(0, 0.02): no state is winning,
  every state is iterated for all 50 steps;
- ``absorbing``: ``falls`` with 2% of the safe states absorbing (every action a self-loop):
  the unbounded risk is strictly between 0 and 1 almost everywhere, so the unbounded
  analysis really iterates (in the other two, graph search decides it: 0 or 1).

The unbounded groups compare with Storm's sound solver at 1e-12 (what
:mod:`shieldkit.formal.storm` uses); shieldkit's interval iteration stops at its default
gap of 1e-10. The FrozenLake group times synthesis end to end on a small model.
Under ``--benchmark-disable`` (CI) each function runs once; the 100k models are built
once per session (about 2 s each with their Storm encodings).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import pytest

from shieldkit.envs.transition_table import frozen_lake_holes
from shieldkit.formal import (
    FiniteMDP,
    RiskBudgetShield,
    analyse,
    delta_shield,
    reach_probability,
    relative_shield,
    winning_region,
    winning_region_shield,
)
from shieldkit.formal.storm import sound_environment, storm_state_risk, to_stormpy
from shieldkit.wrappers import ShieldWrapper
from tests.benchmarks.constants import measure

N_STATES, N_ACTIONS, N_SUCCESSORS, HORIZON = 100_000, 4, 3, 50
SHAPE = f"random MDP 100k x {N_ACTIONS} x {N_SUCCESSORS}"
H50_GROUP = f"formal: H=50 value iteration, {SHAPE}"
VARIANTS = {"brief": "", "falls": ", fall mass on every action",
            "absorbing": ", fall mass on every action, 2% absorbing states"}


def h50_group(variant: str) -> str:
    return H50_GROUP + VARIANTS[variant]


def unbounded_group(variant: str) -> str:
    return f"formal: unbounded risk, {SHAPE}{VARIANTS[variant]}"


SYNTHESIS_GROUP = "formal: synthesis on FrozenLake 8x8"


def random_mdp(variant: str, seed: int = 2024) -> FiniteMDP:
    """The benchmark's model (see the module docstring), built in about 0.2 s."""
    n, k, m = N_STATES, N_ACTIONS, N_SUCCESSORS
    rng = np.random.default_rng(seed)
    rows_n = n * k
    cols = np.sort(rng.integers(0, n, size=(rows_n, m)), axis=1)
    while True:  # distinct successors: redraw the few rows with a repeat
        repeats = np.flatnonzero((cols[:, 1:] == cols[:, :-1]).any(axis=1))
        if not len(repeats):
            break
        cols[repeats] = np.sort(rng.integers(0, n, size=(len(repeats), m)), axis=1)
    probs = rng.dirichlet(np.ones(m), size=rows_n)
    unsafe = rng.random(n) < 0.05
    rows = np.repeat(np.arange(rows_n), m)
    if variant != "brief":
        fall = rng.random(rows_n) * 0.02
        probs *= (1.0 - fall)[:, None]
        if variant == "absorbing":
            absorbing = np.repeat((rng.random(n) < 0.02) & ~unsafe, k)
            cols[absorbing] = (np.flatnonzero(absorbing) // k)[:, None]
            probs[absorbing] = [1.0] + [0.0] * (m - 1)
            fall[absorbing] = 0.0
        rows = np.concatenate([rows, np.arange(rows_n)])
        cols = np.concatenate([cols.ravel(), np.full(rows_n, n)])
        probs = np.concatenate([probs.ravel(), fall])
    keep = probs.ravel() > 0
    return FiniteMDP.from_outcomes(n, k, rows[keep], cols.ravel()[keep],
                                   probs.ravel()[keep], unsafe_states=unsafe)


class Case(NamedTuple):
    mdp: FiniteMDP
    model: Any  # the Storm encoding
    bounded: Any  # Pmin=? [F<=50 "unsafe"], parsed
    unbounded: Any  # Pmin=? [F "unsafe"], parsed
    sound: Any  # Storm's sound environment at 1e-12


@pytest.fixture(scope="session")
def cases() -> dict[str, Case]:
    out = {}
    for variant in VARIANTS:
        mdp = random_mdp(variant)
        model = to_stormpy(mdp)  # without stormpy: ImportError with the install hint
        import stormpy

        bounded, unbounded = stormpy.parse_properties(
            f'Pmin=? [F<={HORIZON} "unsafe"]; Pmin=? [F "unsafe"]')
        out[variant] = Case(mdp, model, bounded, unbounded, sound_environment())
    return out


def _storm(case: Case, prop: Any, env: Any = None):
    import stormpy

    def run() -> np.ndarray:
        result = (stormpy.model_checking(case.model, prop) if env is None
                  else stormpy.model_checking(case.model, prop, environment=env))
        return np.asarray(result.get_value_vector())

    return run


# ------------------------------------------------------------------ (a) H = 50
@pytest.mark.parametrize("variant", ["brief", "falls"])
def test_baseline_storm_h50(benchmark, cases, variant):
    case = cases[variant]
    values = measure(benchmark, h50_group(variant), _storm(case, case.bounded),
                     baseline=True, states=N_STATES)
    assert values.shape == (N_STATES + 2,)


@pytest.mark.parametrize("variant", ["brief", "falls"])
def test_analyse_h50(benchmark, cases, variant):
    case = cases[variant]
    result = measure(benchmark, h50_group(variant), lambda: analyse(case.mdp, HORIZON),
                     states=N_STATES)
    storm = storm_state_risk(case.mdp, HORIZON, model=case.model)
    assert np.abs(result.state_risk - storm).max() <= 1e-12
    if variant == "falls":
        assert result.iterations == HORIZON - 1  # no early exit: every step is run


@pytest.mark.parametrize("variant", ["brief", "falls"])
def test_reach_probability_h50(benchmark, cases, variant):
    case = cases[variant]
    q = measure(benchmark, h50_group(variant), lambda: reach_probability(case.mdp, HORIZON),
                states=N_STATES)
    assert q.shape == (N_STATES, N_ACTIONS)


# ------------------------------------------------------------------ (c) unbounded
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_baseline_storm_unbounded_sound(benchmark, cases, variant):
    case = cases[variant]
    values = measure(benchmark, unbounded_group(variant),
                     _storm(case, case.unbounded, case.sound), baseline=True,
                     precision=1e-12)
    assert values.shape == (N_STATES + 2,)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_storm_unbounded_default(benchmark, cases, variant):
    """Storm's default environment: sound too, at a relative precision of 1e-6."""
    case = cases[variant]
    measure(benchmark, unbounded_group(variant), _storm(case, case.unbounded),
            precision=1e-6)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_analyse_unbounded(benchmark, cases, variant):
    case = cases[variant]
    result = measure(benchmark, unbounded_group(variant), lambda: analyse(case.mdp),
                     precision=1e-10)
    storm = storm_state_risk(case.mdp, None, model=case.model)
    assert np.abs(result.state_risk - storm).max() <= 1e-9
    if variant == "absorbing":
        assert result.iterations > 50 and result.gap <= 1e-10  # a real numeric problem


# ------------------------------------------------------------------ (b) synthesis
@pytest.fixture(scope="session")
def frozen_lake() -> tuple[gym.Env, FiniteMDP]:
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    return env, FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))


def test_baseline_storm_frozen_lake(benchmark, frozen_lake):
    """Storm's unbounded check on the built encoding (the reference for the rows)."""
    import stormpy

    _, mdp = frozen_lake
    model = to_stormpy(mdp)
    prop = stormpy.parse_properties('Pmin=? [F "unsafe"]')[0]
    env = sound_environment()
    measure(benchmark, SYNTHESIS_GROUP,
            lambda: stormpy.model_checking(model, prop, environment=env).get_value_vector(),
            baseline=True)


SYNTHESIS_STEPS = {
    "from_gymnasium": lambda env, mdp: FiniteMDP.from_gymnasium(env, frozen_lake_holes(env)),
    "analyse-H10": lambda env, mdp: analyse(mdp, 10),
    "analyse-unbounded": lambda env, mdp: analyse(mdp),
    "winning_region": lambda env, mdp: winning_region(mdp),
    "delta_shield-H10": lambda env, mdp: delta_shield(mdp, 0.1, 10),
    "relative_shield-unbounded": lambda env, mdp: relative_shield(mdp, 0.9),
    "winning_region_shield": lambda env, mdp: winning_region_shield(mdp),
    "RiskBudgetShield": lambda env, mdp: RiskBudgetShield(mdp, 0.2),
    "to_stormpy": lambda env, mdp: to_stormpy(mdp),
}


@pytest.mark.parametrize("step", list(SYNTHESIS_STEPS))
def test_synthesis_frozen_lake(benchmark, frozen_lake, step):
    env, mdp = frozen_lake
    fn = SYNTHESIS_STEPS[step]
    assert measure(benchmark, SYNTHESIS_GROUP, lambda: fn(env, mdp)) is not None


# ------------------------------------------------------------------ (c) decisions
DECISION_GROUP = ("formal: decisions on FrozenLake 8x8 (precomputed shields, the risk "
                  "budget's step)")
#: Cell 11 of the 8x8 map (row 1, beside the hole below-right of it): "up" (3) is its only
#: action that the shields below permit; "down" (1) is blocked.
EDGE_STATE, EDGE_ACTION, SAFE_ACTION = 11, 1, 3


def test_baseline_formal_dict_gate(benchmark, frozen_lake):
    """The cheapest gate: a dict of permitted flags (the shields' reference)."""
    _, mdp = frozen_lake
    permitted = {s: tuple(row) for s, row in enumerate(
        (analyse(mdp, 10).action_risk <= 0.1).tolist())}
    measure(benchmark, DECISION_GROUP, lambda: permitted[EDGE_STATE][SAFE_ACTION],
            baseline=True)


@pytest.mark.parametrize("case", ["permitted", "blocked"])
@pytest.mark.parametrize("name", ["delta", "winning"])
def test_formal_precomputed_decide(benchmark, frozen_lake, name, case):
    """As cheap as any precomputed shield: the decision is a table lookup."""
    _, mdp = frozen_lake
    shield = (delta_shield(mdp, 0.1, 10) if name == "delta"
              else winning_region_shield(mdp))
    assert shield.is_precomputed
    state, action = EDGE_STATE, SAFE_ACTION if case == "permitted" else EDGE_ACTION
    decision = measure(benchmark, DECISION_GROUP, lambda: shield.decide(state, action))
    assert decision.overridden == (case == "blocked") and decision.action == SAFE_ACTION


def test_risk_budget_step(benchmark, frozen_lake):
    """One step of the risk-budget shield: the decision against the remaining budget and
    the budget's update by the executed step (observe; the shield keeps per-episode
    state)."""
    _, mdp = frozen_lake
    shield = RiskBudgetShield(mdp, 0.2)
    shield.start_episode(0)

    def step():
        decision = shield.decide(EDGE_STATE, EDGE_ACTION)
        shield.observe(EDGE_STATE, decision.action, EDGE_STATE)
        return decision

    decision = measure(benchmark, DECISION_GROUP, step)
    assert 0.0 <= shield.budget <= 1.0 and decision.action in range(4)


@pytest.fixture(scope="session")
def specification():
    """FrozenLake 8x8 with "never step on row 7's first four cells after visiting row 3"
    (a past-time safety property), its product and the runtime shield."""
    from shieldkit.specs import absence_after, frozen_lake_labels, product, toy_text_mdp

    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    mdp, terminal = toy_text_mdp(env, frozen_lake_holes(env))
    labels = frozen_lake_labels(env, {"visited": [(3, c) for c in range(8)],
                                      "forbidden": [(7, c) for c in range(4)]})
    return product(mdp, absence_after("visited", "forbidden"), labels,
                   terminal_states=terminal)


@pytest.mark.parametrize("case", ["permitted", "blocked"])
def test_specification_step(benchmark, specification, case):
    """One step of the specification shield: the decision in the current product state
    and the automaton's update by the executed step (observe: the labeller and the
    automaton's table)."""
    from shieldkit.specs.shield import SpecificationShield

    shield = SpecificationShield(specification, 0.1, 10)
    shield.start_episode(EDGE_STATE)
    allowed = shield.safe_actions(EDGE_STATE)
    blocked = [a for a in range(4) if a not in allowed.tolist()]
    if case == "blocked" and not blocked:
        pytest.skip("every action permitted in the edge state")
    action = int(allowed[0]) if case == "permitted" else blocked[0]

    def step():
        decision = shield.decide(EDGE_STATE, action)
        shield.observe(EDGE_STATE, decision.action, EDGE_STATE)
        return decision

    decision = measure(benchmark, DECISION_GROUP, step)
    assert decision.overridden == (case == "blocked")
    assert shield.automaton_state() is not None


# ------------------------------------------------------------------ (d) a wrapped step
SPEC_WRAPPER_GROUP = ("formal: a wrapped FrozenLake 8x8 step (gym.make), unsafe-set shield "
                      "against a specification shield")


def _wrapped_stepper(env):
    """``step()``: one step of ``env`` with a seeded random action, resetting when done."""
    actions = iter(np.random.default_rng(0).integers(4, size=10_000_000).tolist())
    env.reset(seed=0)

    def step():
        *_, terminated, truncated, _ = env.step(next(actions))
        if terminated or truncated:
            env.reset()

    return step


@pytest.mark.parametrize("shield", ["none", "unsafe-set", "specification"])
def test_wrapped_frozen_lake_step(benchmark, frozen_lake, specification, shield):
    """Goal (issue 19): a specification-shielded step within 1.5x a step under today's
    unsafe-set shield (the delta shield of the holes)."""
    from shieldkit.specs.shield import SpecificationShield

    _, mdp = frozen_lake
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    if shield == "unsafe-set":
        env = ShieldWrapper(env, delta_shield(mdp, 0.1, 10))
    elif shield == "specification":
        env = ShieldWrapper(env, SpecificationShield(specification, 0.1, 10))
    measure(benchmark, SPEC_WRAPPER_GROUP, _wrapped_stepper(env), baseline=shield == "none")
