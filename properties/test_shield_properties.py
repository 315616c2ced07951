"""Properties of the shield's gating rule, fallbacks, failure handling, persistence and
determinism. Each checker function below states its claim and is reused by the
planted-defect tests in ``test_properties_bite.py``."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st

from properties._helpers import RAISE, ScriptedRisk, cartpole_states, risk_vectors
from shieldkit import (
    BestPreferred,
    DiscreteIndex,
    FixedAction,
    LeastRisky,
    MLPPredictor,
    RandomPermitted,
    Shield,
    load_shield,
)
from shieldkit.envs.cliff_walking import GridFeatures

K = 4  # actions of the scripted predictors
thresholds = st.floats(0.0, 1.0)


def scripted_shield(risks: Any, threshold: float, *, precompute: bool,
                    shield_cls: type[Shield] = Shield, **kwargs: Any) -> Shield:
    """A shield over one state (index 0) whose predictor answers ``risks``."""
    predictor = ScriptedRisk(np.asarray(risks, dtype=np.float64).reshape(1, -1))
    features = DiscreteIndex(1) if precompute else None
    return shield_cls(predictor, threshold=threshold, features=features,
                      precompute=precompute, **kwargs)


def _state(shield: Shield) -> Any:
    return 0 if shield.features is not None else np.zeros(1)


# --------------------------------------------------------------------------- threshold
def threshold_monotonicity(shield_cls: type[Shield] = Shield, precompute: bool = True) -> None:
    """Raising the threshold never removes a permitted action: for any valid risk row
    and thresholds t1 <= t2, permitted(t1) is a subset of permitted(t2); and an action is
    permitted exactly when 0 <= risk <= threshold (so threshold 0 permits only risk-0
    actions and threshold 1 permits every valid risk)."""
    @given(risk_vectors(K), thresholds, thresholds)
    def check(risk: np.ndarray, t1: float, t2: float) -> None:
        low, high = min(t1, t2), max(t1, t2)
        masks = {}
        for t in (low, high):
            shield = scripted_shield(risk, t, precompute=precompute, shield_cls=shield_cls)
            masks[t] = shield.action_mask(_state(shield))
            np.testing.assert_array_equal(masks[t], risk <= t)
        assert not np.any(masks[low] & ~masks[high]), (
            f"risk {risk.tolist()}: permitted at {low} {masks[low]} but not at {high} "
            f"{masks[high]}")

    check()


@pytest.mark.parametrize("precompute", [True, False])
def test_threshold_monotonicity(precompute):
    """Scripted risk rows, precomputed table and live scoring."""
    threshold_monotonicity(precompute=precompute)


def test_threshold_monotonicity_of_the_trained_cliff_shield(cliff_mlp):
    """The CA MLP on every 12x4 cell: the permitted sets grow with the threshold."""
    features = GridFeatures(12, 4, "local")

    @given(thresholds, thresholds)
    def check(t1: float, t2: float) -> None:
        low, high = sorted((t1, t2))
        a = Shield(cliff_mlp, threshold=low, features=features)
        b = Shield(cliff_mlp, threshold=high, features=features)
        for cell in range(48):
            assert not np.any(a.action_mask(cell) & ~b.action_mask(cell)), cell

    check()


# --------------------------------------------------------------------------- fallbacks
@st.composite
def gated_rows(draw: Any, n: int = K) -> tuple[np.ndarray, float, np.ndarray]:
    """(risk, threshold, preferences) with at least one permitted action."""
    risk = draw(risk_vectors(n))
    threshold = draw(st.floats(float(risk.min()), 1.0))
    preferences = np.array(draw(st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n)))
    return risk, threshold, preferences


def builtin_fallback_factories():
    return {"best": BestPreferred, "random": lambda: RandomPermitted(seed=1),
            "least-risky": LeastRisky}


def fallbacks_choose_permitted(make_fallback: Any) -> None:
    """A fallback asked with at least one permitted action returns a permitted action
    in range, with or without preferences (claim on the fallback alone, before the
    shield's re-check)."""
    fallback = make_fallback()

    @given(gated_rows(), st.integers(0, K - 1), st.booleans())
    def check(row, proposed: int, with_preferences: bool) -> None:
        risk, threshold, preferences = row
        permitted = risk <= threshold
        action = fallback.choose(None, proposed, risk, permitted,
                                 preferences if with_preferences else None)
        assert isinstance(action, (int, np.integer)) and 0 <= action < K, action
        assert permitted[action], (
            f"{fallback!r} chose blocked action {action}; permitted {permitted.tolist()}")

    check()


@pytest.mark.parametrize("name", sorted(builtin_fallback_factories()))
def test_builtin_fallbacks_choose_permitted(name):
    """best, random and least-risky, by themselves."""
    fallbacks_choose_permitted(builtin_fallback_factories()[name])


def shield_replacement_is_permitted(shield_cls: type[Shield] = Shield) -> None:
    """Whatever the fallback answers -- a built-in one, ``fixed:k`` for any k (even a
    blocked one), or a user callable returning any value (out of range, negative, a
    blocked action, a float, None, or raising) -- a decision with at least one permitted
    action executes a permitted action in range. A user's answer that is a permitted
    action is executed as given; any other answer is rejected (counted) and replaced."""
    answers = (st.integers(-3, K + 3) | st.none() | st.floats(0, K) | st.just("raise")
               | st.booleans())

    # Pinned: a fallback whose answer is a blocked action, on both paths (a handful of
    # derandomised examples may never draw one).
    blocked_last = (np.array([0.0, 0.0, 0.0, 1.0]), 0.0, np.array([0.0, 0.0, 0.0, 9.0]))

    @given(gated_rows(), st.integers(0, K - 1), st.booleans(), answers,
           st.sampled_from(["best", "random", "least-risky", "fixed", "user"]),
           st.integers(0, K - 1))
    @example(blocked_last, 3, False, 3, "user", 0)
    @example(blocked_last, 3, True, 3, "user", 0)
    @example(blocked_last, 3, False, None, "fixed", 3)
    @example(blocked_last, 3, True, None, "fixed", 3)
    def check(row, proposed, precompute, answer, kind, fixed) -> None:
        risk, threshold, preferences = row
        permitted = risk <= threshold

        def user(state, proposed_, risk_, permitted_):
            if answer == "raise":
                raise RuntimeError("user fallback failed")
            return answer

        fallback = {"fixed": FixedAction(fixed), "user": user}.get(kind, kind)
        shield = scripted_shield(risk, threshold, precompute=precompute,
                                 shield_cls=shield_cls, fallback=fallback)
        decision = shield.decide(_state(shield), proposed, preferences=preferences)
        assert not decision.no_safe_action
        assert isinstance(decision.action, int) and 0 <= decision.action < K
        assert permitted[decision.action], (
            f"executed blocked action {decision.action}; permitted {permitted.tolist()}, "
            f"fallback {kind} answered {answer if kind == 'user' else fixed}")
        if permitted[proposed]:
            assert decision.action == proposed and not decision.overridden
        elif kind == "user":
            valid = (isinstance(answer, int) and not isinstance(answer, bool)
                     and 0 <= answer < K and permitted[answer])
            assert (decision.action == answer) if valid else (
                shield.stats.fallback_rejections == 1)

    check()


def test_shield_replacement_is_permitted():
    shield_replacement_is_permitted()


# --------------------------------------------------------------------------- fail closed
risk_entries = (st.floats(0.0, 1.0) | st.just(np.nan)
                | st.sampled_from([-0.1, 1.5, np.inf, -np.inf]))


def fail_closed(shield_cls: type[Shield] = Shield) -> None:
    """A predictor that raises, or returns NaN or a value outside [0, 1], never gets an
    action permitted: such an action is blocked at every threshold (1 included), the
    failure is counted in ``stats.predictor_failures``, and when nothing valid remains the
    decision says ``no_safe_action``. Both the precomputed and the live path."""
    @given(st.lists(risk_entries, min_size=K, max_size=K), st.booleans(), thresholds,
           st.booleans(), st.integers(0, K - 1))
    def check(entries, raises, threshold, precompute, proposed) -> None:
        risk = np.array([RAISE if raises and i == 0 else r for i, r in enumerate(entries)])
        shield = scripted_shield(risk, threshold, precompute=precompute, shield_cls=shield_cls)
        state = _state(shield)
        mask = shield.action_mask(state)
        invalid = np.full(K, True) if raises else ~((risk >= 0) & (risk <= 1))
        assert not np.any(mask & invalid), (
            f"risk {risk.tolist()} (raises={raises}): invalid actions permitted, mask "
            f"{mask.tolist()}")
        if invalid.any():
            assert shield.stats.predictor_failures > 0
        decision = shield.decide(state, proposed)
        if invalid.all():
            assert decision.no_safe_action
        assert decision.no_safe_action or not invalid[decision.action]

    check()


def test_fail_closed():
    fail_closed()


# --------------------------------------------------------------------------- persistence
def same_decisions(a: Shield, b: Shield, state: Any) -> None:
    np.testing.assert_array_equal(a.action_mask(state), b.action_mask(state))
    np.testing.assert_array_equal(a.risk(state), b.risk(state))
    preferences = np.arange(a.n_actions, dtype=np.float64)[::-1]
    for action in range(a.n_actions):
        assert a.decide(state, action, preferences=preferences).action == \
            b.decide(state, action, preferences=preferences).action, (state, action)


def persistence_roundtrip(shield: Shield, states: Any) -> None:
    """A saved and loaded shield makes the same decision as the original in every state:
    equal masks and risks (bit for bit) and the same executed action for every proposal.
    ``states``: a finite list (checked exhaustively) or a Hypothesis strategy."""
    with tempfile.TemporaryDirectory() as tmp:
        loaded = load_shield(shield.save(Path(tmp) / "shield.npz"))
    if isinstance(states, st.SearchStrategy):
        given(states)(lambda state: same_decisions(shield, loaded, state))()
    else:
        for state in states:
            same_decisions(shield, loaded, state)


def test_persistence_cliff_mlp(cliff_mlp):
    """CA MLP with the local feature map, every 12x4 cell."""
    persistence_roundtrip(Shield(cliff_mlp, features=GridFeatures(12, 4, "local")),
                          range(48))


def test_persistence_cliff_table(cliff_table):
    """Lookup table over cell indices, every 6x4 cell."""
    persistence_roundtrip(Shield(cliff_table, features=GridFeatures(6, 4, "index")),
                          range(24))


@pytest.mark.parametrize("backend", ["mlp", "table"])
def test_persistence_cartpole(cartpole_mlp, cartpole_table, backend):
    """Cart-pole MLP and BOXES table, drawn continuous states."""
    predictor = cartpole_mlp if backend == "mlp" else cartpole_table
    persistence_roundtrip(Shield(predictor, fallback="least-risky"), cartpole_states())


# --------------------------------------------------------------------------- determinism
def deterministic_fit(make_predictor: Any, data: tuple, *, settings: Any = None) -> None:
    """The same seed gives the same fitted predictor (identical weights) and so the same
    decisions in every state; checked for drawn seeds."""
    cells, actions, unsafe = data
    features6, features12 = GridFeatures(6, 4, "local"), GridFeatures(12, 4, "local")
    states = features6.transform(cells)

    @(settings or hypothesis_settings(max_examples=5))
    @given(st.integers(0, 2**31 - 1))
    def check(seed: int) -> None:
        a = make_predictor(seed).fit(states, actions, unsafe)
        b = make_predictor(seed).fit(states, actions, unsafe)
        for name, value in a.weights_.items():
            np.testing.assert_array_equal(value, b.weights_[name], err_msg=name)
        sa, sb = Shield(a, features=features12), Shield(b, features=features12)
        for cell in range(48):
            np.testing.assert_array_equal(sa.action_mask(cell), sb.action_mask(cell))

    check()


def small_mlp(seed: int) -> MLPPredictor:
    return MLPPredictor(hidden=8, epochs=20, seed=seed, n_actions=4)


def test_deterministic_fit(cliff6_data):
    """Small MLP (8 hidden, 20 epochs) on the 6x4 data, a few seeds (each example fits
    two networks: 5 examples, 20 under the thorough profile)."""
    thorough = hypothesis_settings().max_examples > 100
    deterministic_fit(small_mlp, cliff6_data,
                      settings=hypothesis_settings(max_examples=20 if thorough else 5))


def deterministic_random_fallback(make_fallback: Any = RandomPermitted) -> None:
    """Two random fallbacks built with the same seed make the same choices on the same
    sequence of (mask) queries, and reseeding replays them."""
    masks = st.lists(st.lists(st.booleans(), min_size=K, max_size=K).filter(any),
                     min_size=1, max_size=30)

    @given(st.integers(0, 2**32 - 1), masks)
    def check(seed: int, sequence: list[list[bool]]) -> None:
        risk = np.zeros(K)
        a, b = make_fallback(seed), make_fallback(seed)
        first = [a.choose(None, 0, risk, np.array(m), None) for m in sequence]
        assert first == [b.choose(None, 0, risk, np.array(m), None) for m in sequence]
        if hasattr(a, "reseed"):
            a.reseed(seed)
            assert first == [a.choose(None, 0, risk, np.array(m), None) for m in sequence]

    check()


def test_deterministic_random_fallback():
    deterministic_random_fallback()


def test_deterministic_random_fallback_through_the_shield():
    """Same seed, same shield decisions: a random-fallback shield replays its overrides."""
    risk = np.array([1.0, 0.1, 0.2, 0.3])
    runs = []
    for _ in range(2):
        shield = scripted_shield(risk, 0.7, precompute=True, fallback=RandomPermitted(7))
        runs.append([shield.decide(0, 0).action for _ in range(50)])
    assert runs[0] == runs[1] and len(set(runs[0])) > 1
