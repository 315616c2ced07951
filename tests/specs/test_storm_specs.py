"""The product analysis against the Storm model checker, two independent ways.

1. **Storm builds the product itself**: the MDP and the automaton are two PRISM modules
   that take turns (the environment moves, then the automaton reads the label of the
   state entered); Storm explores the reachable states and checks ``Pmin=? [F<=2H
   "bad"]`` (two PRISM steps per MDP step) and ``Pmin=? [F "bad"]``. Per product state
   ``(s, q)`` and available action, shieldkit's ``analyse(product, H)`` must equal
   Storm's values (the action's step expanded by hand from the original MDP's
   probabilities), to 1e-9, for H in 1, 5, 20 and unbounded.
2. **Storm's own LTL** on the original MDP, no product at all: for each pattern a
   future-time LTL formula of its violation (``F "p"`` for "never p"; ``!"q" U ("p" &
   !"q")`` for "p only after q"; ...), disjoined with ``F "unsafe"`` (the product's
   failure includes the MDP's own), checked with ``Pmin`` from every state as the
   start, must equal the unbounded product risk of that start.

Models: FrozenLake 8x8 (slippery) and a generated map, slippery Cliff Walking, Taxi, and
Hypothesis-drawn random MDPs with random automata. Storm is not optional: without it
these tests fail with the install hint, as in ``tests/formal/test_storm.py``.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

try:
    import stormpy
except ImportError:
    stormpy = None

from shieldkit.envs.transition_table import cliff_fall, frozen_lake_holes
from shieldkit.formal import FiniteMDP, analyse
from shieldkit.specs import (
    Automaton,
    ProductMDP,
    StateLabels,
    absence,
    absence_after,
    bounded_consecutive,
    bounded_existence,
    bounded_response,
    cliff_walking_labels,
    frozen_lake_labels,
    precedence,
    product,
    toy_text_mdp,
    universality,
)
from tests.formal.test_storm import _taxi
from tests.specs._reference import automata, labelled_mdps

TOLERANCE = 1e-9
HORIZONS = (1, 5, 20, None)


@pytest.fixture(autouse=True, scope="module")
def _storm_is_installed():
    if stormpy is None:
        pytest.fail("Storm's Python API is missing: pip install 'shieldkit[storm]' "
                    "(these tests fail rather than skip without it)", pytrace=False)


# ---------------------------------------------------------------------- 1. PRISM product
def prism_program(prod: ProductMDP) -> str:
    """The product's ingredients (the base MDP, the automaton, the state labels, the
    initial and terminal states) as two PRISM modules; the product itself is Storm's."""
    mdp, automaton = prod.base, prod.automaton
    n, fail, done = mdp.n_states, mdp.n_states, mdp.n_states + 1
    letters = prod.monitor.letters(prod.labeller.state_letters(n))
    env = [f"  s : [0..{done}];"]
    matrix = mdp.transitions
    for s in range(n):
        if prod.terminal_states[s]:
            env.append(f"  [] phase=0 & s={s} -> (s'={done})&(phase'=1);")
            continue
        for a in np.flatnonzero(mdp.available[s]).tolist():
            row = mdp.row(s, a)
            start, stop = matrix.indptr[row], matrix.indptr[row + 1]
            updates = " + ".join(f"{p!r}:(s'={c})&(phase'=1)" for c, p in zip(
                matrix.indices[start:stop].tolist(), matrix.data[start:stop].tolist(),
                strict=True) if p > 0)
            env.append(f"  [] phase=0 & s={s} -> {updates};")
    env.append(f"  [] phase=0 & s>={fail} -> (phase'=1);")
    formulas = []
    aut = [f"  q : [0..{automaton.n_states - 1}];"]
    for letter in np.unique(letters).tolist():
        states = " | ".join(f"s={s}" for s in np.flatnonzero(letters == letter).tolist())
        formulas.append(f"formula letter{letter} = {states};")
        for q in range(automaton.n_states):
            aut.append(f"  [] phase=1 & q={q} & letter{letter} -> "
                       f"(q'={automaton.table[q, letter]})&(phase'=0);")
    aut.append(f"  [] phase=1 & s>={fail} -> (phase'=0);")
    starts = " | ".join(f"s={s}" for s in prod.start_states.tolist())
    bad = " | ".join([f"s={fail}", *(f"q={q}" for q in np.flatnonzero(automaton.bad)),
                      *(f"s={s}" for s in np.flatnonzero(mdp.unsafe_states))])
    return "\n".join(["mdp", "global phase : [0..1];", *formulas, "module env", *env,
                      "endmodule", "module aut", *aut, "endmodule",
                      f"init phase=1 & q={automaton.initial} & ({starts}) endinit",
                      f'label "bad" = {bad};', ""])


class StormProduct:
    """The PRISM product of :func:`prism_program`, built by Storm once; :meth:`values`
    checks ``Pmin=? [F<=steps "bad"]`` (None: unbounded, sound) on it."""

    def __init__(self, prod: ProductMDP, tmp: Path) -> None:
        path = tmp / "product.prism"
        path.write_text(prism_program(prod))
        self.program = stormpy.parse_prism_program(str(path))
        self.model = stormpy.build_model(self.program,
                                         options=stormpy.BuilderOptions(build_full=True))
        valuations = self.model.state_valuations
        var = {v.name: v for v in valuations.get_all_variables()}
        #: Storm's state of each (phase, s, q)
        self.state = {tuple(valuations.get_value(i, var[x]) for x in ("phase", "s", "q")): i
                      for i in range(self.model.nr_states)}

    def values(self, steps: int | None) -> np.ndarray:
        from shieldkit.formal.storm import sound_environment

        bound = "" if steps is None else f"<={steps}"
        prop = stormpy.parse_properties(f'Pmin=? [F{bound} "bad"]', self.program)[0]
        result = (stormpy.model_checking(self.model, prop) if steps is not None else
                  stormpy.model_checking(self.model, prop, environment=sound_environment()))
        return np.asarray(result.get_value_vector(), dtype=np.float64)


def product_disagreement(prod: ProductMDP, horizon: int | None, storm: StormProduct
                         ) -> tuple[float, float]:
    """Largest |shieldkit - Storm| over the product's states and over its (state,
    available action) pairs."""
    ours = analyse(prod, horizon)
    moved = storm.values(None if horizon is None else 2 * horizon)
    before = storm.values(None if horizon is None else 2 * horizon - 1)
    mdp, n = prod.base, prod.base.n_states
    state_error = action_error = 0.0
    for i in range(prod.n_states):
        s, q = prod.pair(i)
        state_error = max(state_error, abs(ours.state_risk[i] - moved[storm.state[0, s, q]]))
        if prod.violating[i]:
            continue
        for a in np.flatnonzero(mdp.available[s]).tolist():
            expected = 0.0
            for col, p in mdp.successors(s, a).items():
                expected += p * (1.0 if col == n else 0.0 if col == n + 1
                                 else before[storm.state[1, col, q]])
            action_error = max(action_error, abs(ours.action_risk[i, a] - expected))
    return state_error, action_error


def assert_agrees_with_storm(prod: ProductMDP, tmp: Path, name: str,
                             horizons: tuple[int | None, ...] = HORIZONS) -> None:
    storm = StormProduct(prod, tmp)
    assert storm.model.nr_states >= prod.n_states  # (s, q) at phase 0, and phase 1 states
    for horizon in horizons:
        state, action = product_disagreement(prod, horizon, storm)
        assert max(state, action) <= TOLERANCE, (
            f"{name}, H={horizon}: max |shieldkit - Storm| = {state:.3g} (state risk), "
            f"{action:.3g} (action risk)")


def _frozen_lake_8x8() -> ProductMDP:
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    mdp, terminal = toy_text_mdp(env, frozen_lake_holes(env))
    labels = frozen_lake_labels(env, {"checkpoint": [(2, 5), (3, 5)]})
    return product(mdp, precedence("goal", "checkpoint"), labels, terminal_states=terminal)


def _frozen_lake_generated() -> ProductMDP:
    from gymnasium.envs.toy_text.frozen_lake import generate_random_map

    env = gym.make("FrozenLake-v1", desc=generate_random_map(size=6, p=0.8, seed=20251),
                   is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    labels = frozen_lake_labels(env, {"row2": [(2, c) for c in range(6)]})
    return product(mdp, bounded_consecutive("row2", 2), labels)


def _cliff_slippery() -> ProductMDP:
    mdp = FiniteMDP.from_gymnasium(gym.make("CliffWalking-v1", is_slippery=True), cliff_fall)
    return product(mdp, bounded_consecutive("edge", 2), cliff_walking_labels())


PRODUCTS = {"frozen-lake-8x8-precedence": _frozen_lake_8x8,
            "frozen-lake-generated-consecutive": _frozen_lake_generated,
            "cliff-walking-slippery-edge": _cliff_slippery}


@functools.cache
def _product(name: str) -> ProductMDP:
    return PRODUCTS[name]()


@pytest.mark.parametrize("name", list(PRODUCTS))
def test_product_analysis_equals_storms_product(name, tmp_path):
    assert_agrees_with_storm(_product(name), tmp_path, name)


def test_the_products_are_not_trivial():
    """Risks strictly between 0 and 1 exist, and the automaton matters (some pairs of
    one MDP state with different automaton states differ in risk)."""
    for name in ("frozen-lake-8x8-precedence", "frozen-lake-generated-consecutive",
                 "cliff-walking-slippery-edge"):
        prod = _product(name)
        risk = analyse(prod, 20).action_risk
        assert ((risk > 1e-6) & (risk < 1 - 1e-6)).any(), name
        state = analyse(prod, 20).state_risk
        by_state: dict[int, set[float]] = {}
        for i in range(prod.n_states):
            by_state.setdefault(prod.pair(i)[0], set()).add(round(float(state[i]), 12))
        assert any(len(v) > 1 for v in by_state.values()), name


@settings(max_examples=15, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(labelled_mdps(), automata())
def test_random_products_equal_storm(tmp_path, drawn, automaton):
    mdp, labels = drawn
    prod = product(mdp, automaton, StateLabels(labels, n_states=mdp.n_states))
    assert_agrees_with_storm(prod, tmp_path, "random", (1, 2, 3, None))


# ---------------------------------------------------------------------- 2. Storm's LTL
def _xs(k: int, inner: str) -> str:
    """``inner`` ``k`` steps ahead, parenthesised (Storm's F and X bind weakly)."""
    return "(" + "X " * k + f"({inner}))"


def violation_ltl(pattern: str, k: int) -> str:
    """Future LTL of the violation of each pattern (over "p", "q"; "done" labels DONE,
    where the episode has ended and nothing more is read)."""
    if pattern == "absence":
        return 'F "p"'
    if pattern == "universality":
        return 'F (!"p" & !"done")'
    if pattern == "precedence":
        return '!"q" U ("p" & !"q")'
    if pattern == "absence_after":
        return 'F ("p" & F "q")'
    if pattern == "bounded_response":
        later = " & ".join(_xs(j, '!"q" & !"done"') for j in range(1, k + 1))
        return f'F ("p" & !"q"{" & " + later if later else ""})'
    if pattern == "bounded_existence":
        formula = '"p"'
        for _ in range(k):
            formula = f'"p" & (X (F ({formula})))'
        return f"F ({formula})"
    assert pattern == "bounded_consecutive"
    return "F (" + " & ".join(_xs(j, '"p"') for j in range(k + 1)) + ")"


def build_pattern(pattern: str, k: int) -> Automaton:
    return {"absence": lambda: absence("p"), "universality": lambda: universality("p"),
            "precedence": lambda: precedence("p", "q"),
            "absence_after": lambda: absence_after("p", "q"),
            "bounded_response": lambda: bounded_response("p", "q", k),
            "bounded_existence": lambda: bounded_existence("p", k),
            "bounded_consecutive": lambda: bounded_consecutive("p", k)}[pattern]()


def storm_ltl(mdp: FiniteMDP, labels: dict[str, Any], formula: str) -> np.ndarray:
    """Storm's ``Pmin=? [F "unsafe" | formula]`` on the MDP's own encoding (labels added
    to its states), from every state; shape (n_states,)."""
    from shieldkit.formal.storm import sound_environment, to_stormpy

    model = to_stormpy(mdp)
    n = mdp.n_states
    labelling = model.labeling
    for prop in ("p", "q"):
        labelling.add_label(prop)
        states = StateLabels(labels, n_states=n).state_letters(n) >> ("p", "q").index(prop) & 1
        labelling.set_states(prop, stormpy.datastructures.BitVector(
            n + 2, np.flatnonzero(states).tolist()))
    labelling.add_label("done")
    labelling.set_states("done", stormpy.datastructures.BitVector(n + 2, [n + 1]))
    # every state a start: Storm's LTL product is built from the initial states only
    labelling.set_states("init", stormpy.datastructures.BitVector(n + 2, list(range(n))))
    prop = stormpy.parse_properties(f'Pmin=? [ (F "unsafe") | ({formula}) ]')[0]
    result = stormpy.model_checking(model, prop, environment=sound_environment())
    return np.asarray(result.get_value_vector(), dtype=np.float64)[:n]


def ltl_disagreement(mdp: FiniteMDP, labels: dict[str, Any], pattern: str, k: int) -> float:
    automaton = build_pattern(pattern, k)
    labeller = StateLabels({p: labels.get(p, []) for p in ("p", "q")}, n_states=mdp.n_states)
    prod = product(mdp, automaton, labeller, initial_states=np.arange(mdp.n_states))
    ours = analyse(prod, None).state_risk
    starts = np.array([prod.start(s) for s in range(mdp.n_states)])
    theirs = storm_ltl(mdp, {p: labels.get(p, []) for p in ("p", "q")},
                       violation_ltl(pattern, k))
    return float(np.abs(ours[starts] - theirs).max())


PATTERN_CASES = [("absence", 0), ("universality", 0), ("precedence", 0),
                 ("absence_after", 0), ("bounded_response", 0), ("bounded_response", 2),
                 ("bounded_existence", 1), ("bounded_consecutive", 0),
                 ("bounded_consecutive", 2)]


@functools.cache
def _lake_for_ltl() -> tuple[FiniteMDP, dict[str, list[int]]]:
    env = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    mdp = FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))
    # p: the fourth column, q: the sixth row (cells index row * 8 + col)
    return mdp, {"p": [r * 8 + 3 for r in range(8)], "q": list(range(40, 48))}


@pytest.mark.parametrize(("pattern", "k"), PATTERN_CASES)
def test_patterns_equal_storms_ltl_on_frozen_lake(pattern, k):
    mdp, labels = _lake_for_ltl()
    error = ltl_disagreement(mdp, labels, pattern, k)
    assert error <= TOLERANCE, f"{pattern}({k}): max |shieldkit - Storm LTL| = {error:.3g}"


def test_patterns_equal_storms_ltl_on_slippery_cliff_walking():
    mdp = FiniteMDP.from_gymnasium(gym.make("CliffWalking-v1", is_slippery=True), cliff_fall)
    labels = {"p": list(range(25, 35)), "q": [11, 23, 35]}  # the cliff's edge; right column
    for pattern, k in [("bounded_consecutive", 2), ("precedence", 0),
                       ("bounded_response", 3)]:
        error = ltl_disagreement(mdp, labels, pattern, k)
        assert error <= TOLERANCE, f"{pattern}({k}): {error:.3g}"


def test_patterns_equal_storms_ltl_on_taxi():
    """Taxi (rainy where this gymnasium has it): p is "the passenger is in the taxi", q
    "the taxi is at its destination's cell"; an illegal pick-up or drop-off is unsafe.
    (Taxi is left out of the PRISM product check: Storm's PRISM builder takes seconds
    on its 3000 commands.)"""
    try:
        env = _taxi(is_rainy=True)
    except TypeError:  # a gymnasium whose Taxi has no rain: the deterministic table
        env = _taxi()
    base = env.unwrapped
    mdp = FiniteMDP.from_gymnasium(env, lambda s, a, s2, reward: reward == -10)
    decoded = [list(base.decode(s)) for s in range(mdp.n_states)]
    corners = base.locs
    labels = {"p": [s for s, (_, _, passenger, _) in enumerate(decoded) if passenger == 4],
              "q": [s for s, (row, col, _, dest) in enumerate(decoded)
                    if (row, col) == tuple(corners[dest])]}
    for pattern, k in [("bounded_consecutive", 6), ("precedence", 0)]:
        error = ltl_disagreement(mdp, labels, pattern, k)
        assert error <= TOLERANCE, f"{pattern}({k}): {error:.3g}"


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(labelled_mdps(max_states=5), st.sampled_from(PATTERN_CASES))
def test_patterns_equal_storms_ltl_on_random_mdps(drawn, case):
    mdp, labels = drawn
    error = ltl_disagreement(mdp, labels, *case)
    assert error <= TOLERANCE, f"{case}: max |shieldkit - Storm LTL| = {error:.3g}"
