"""``Shield.decide`` per backend and per fallback, precomputed and live; shield memory.

Baselines in the same run: the dict-lookup gate (``gate[cell][action]``, the cheapest
possible shield) and, for the live path, the predictor call alone
(``predictor.risk_unchecked(state)``), so the shield's own overhead is the ratio.

*Precomputed*: the shield has the Cliff Walking feature map (a finite observation space)
and answers from a table built at construction. *Live*: ``precompute=False``; the
decision calls the predictor. ``pass`` proposes an action that is permitted (the common
step); ``blocked-<fallback>`` proposes "down" at the cliff edge, which every backend
blocks, so the fallback chooses.
"""

from __future__ import annotations

import gc
import tracemalloc

import gymnasium as gym
import numpy as np
import pytest
import torch

from shieldkit import LookupTablePredictor, MLPPredictor, Shield
from shieldkit.features import Identity
from tests.benchmarks.constants import (
    BACKENDS,
    BLOCKED_GROUP,
    COLD_GROUP,
    EDGE_CELL,
    FALLBACKS,
    LIVE_MLP_GROUP,
    MEMORY_GROUP,
    PRECOMPUTED_GROUP,
    SAFE_CELL,
    live_group,
    measure,
)

PREFERENCES = np.array([0.5, 0.1, 1.0, -0.2])  # a Q row that prefers the blocked "down"
DOWN = 2


# ---------------------------------------------------------------- precomputed
def test_baseline_dict_lookup_gate(benchmark, gate_dict):
    assert measure(benchmark, PRECOMPUTED_GROUP, lambda: gate_dict[SAFE_CELL][1],
                   baseline=True)


def test_baseline_numpy_table_gate(benchmark, grid):
    permitted = ~grid.unsafe
    assert measure(benchmark, PRECOMPUTED_GROUP, lambda: permitted[SAFE_CELL, 1])


@pytest.mark.parametrize("name", BACKENDS)
def test_decide_precomputed(benchmark, backends, name):
    backend = backends[name]
    shield = Shield(backend.predictor, features=backend.features)
    assert shield.is_precomputed
    decision = measure(benchmark, PRECOMPUTED_GROUP, lambda: shield.decide(SAFE_CELL, 1))
    assert decision.action == 1 and not decision.overridden


MASK = np.ones(4, dtype=np.int8)  # an environment's action mask (Gymnasium's int8)


def _blocked_shield(backends, fallback):
    backend = backends["table"]
    return Shield(backend.predictor, features=backend.features, fallback=fallback)


def test_baseline_precomputed_permitted(benchmark, backends):
    """The common step: the proposal is permitted (the baseline of the blocked rows)."""
    shield = _blocked_shield(backends, "best")
    decision = measure(benchmark, BLOCKED_GROUP, lambda: shield.decide(SAFE_CELL, 1),
                       baseline=True)
    assert not decision.overridden


def test_precomputed_permitted_with_preferences_and_mask(benchmark, backends):
    shield = _blocked_shield(backends, "best")
    decision = measure(benchmark, BLOCKED_GROUP,
                       lambda: shield.decide(SAFE_CELL, 1, preferences=PREFERENCES,
                                             action_mask=MASK))
    assert not decision.overridden


@pytest.mark.parametrize("preferences", [False, True], ids=["no-preferences", "preferences"])
@pytest.mark.parametrize("fallback", FALLBACKS)
def test_precomputed_blocked(benchmark, backends, fallback, preferences):
    """The proposal "down" at the cliff edge is blocked; the fallback replaces it. Goal
    (issue 10): at most 3x the permitted decision, with and without preferences."""
    shield = _blocked_shield(backends, fallback)
    prefs = PREFERENCES if preferences else None
    decision = measure(benchmark, BLOCKED_GROUP,
                       lambda: shield.decide(EDGE_CELL, DOWN, preferences=prefs))
    assert decision.overridden and decision.action != DOWN


def test_precomputed_blocked_with_mask(benchmark, backends):
    """As in training: the environment's mask and the agent's Q row on every call."""
    shield = _blocked_shield(backends, "best")
    decision = measure(benchmark, BLOCKED_GROUP,
                       lambda: shield.decide(EDGE_CELL, DOWN, preferences=PREFERENCES,
                                             action_mask=MASK))
    assert decision.overridden and decision.action == 0  # the most preferred permitted


# ---------------------------------------------------------------- live
@pytest.mark.parametrize("name", BACKENDS)
def test_baseline_risk_unchecked(benchmark, backends, name):
    backend = backends[name]
    state = backend.state(SAFE_CELL)
    measure(benchmark, live_group(name), lambda: backend.predictor.risk_unchecked(state),
            baseline=True)


@pytest.mark.parametrize("name", BACKENDS)
def test_baseline_dict_lookup_gate_live(benchmark, gate_dict, name):
    measure(benchmark, live_group(name), lambda: gate_dict[SAFE_CELL][1])


@pytest.mark.parametrize("name", ["mlp-local", "mlp-absolute"])
def test_torch_eager_4_actions(benchmark, backends, name):
    """The same network in torch eager, 4 rows (the 4 actions) under no_grad. Defined
    before ``test_decide_live`` so that the two run back to back (a busy machine's load
    changes over seconds)."""
    backend = backends[name]
    module = backend.predictor.torch_module()
    state = backend.state(SAFE_CELL)
    x = torch.as_tensor(np.hstack([np.tile(state, (4, 1)), np.eye(4)]))

    def run():
        with torch.no_grad():
            return module(x)

    measure(benchmark, live_group(name), run)


LIVE_CASES = ("pass", "pass-feature-map", *(f"blocked-{f}" for f in FALLBACKS))


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize("case", LIVE_CASES)
def test_decide_live(benchmark, backends, name, case):
    """``pass``: the state is given as its feature vector (features=None);
    ``pass-feature-map``: the shield encodes the cell with the feature map every call."""
    backend = backends[name]
    fallback = case.removeprefix("blocked-") if case.startswith("blocked-") else "best"
    if case == "pass-feature-map":
        shield = Shield(backend.predictor, features=backend.features, precompute=False,
                        fallback=fallback)
        observation, action = SAFE_CELL, 1
    else:
        shield = Shield(backend.predictor, precompute=False, fallback=fallback)
        cell = SAFE_CELL if case == "pass" else EDGE_CELL
        observation, action = backend.state(cell), 1 if case == "pass" else DOWN
    assert not shield.is_precomputed
    decision = measure(benchmark, live_group(name),
                       lambda: shield.decide(observation, action, preferences=PREFERENCES))
    assert decision.overridden == case.startswith("blocked-")


# ---------------------------------------------------------------- live MLP goal
@pytest.mark.parametrize("name", ["mlp-local"])
def test_baseline_live_mlp_torch_eager(benchmark, backends, name):
    """The same network in torch eager, 4 rows (the 4 actions) under no_grad."""
    backend = backends[name]
    module = backend.predictor.torch_module()
    x = torch.as_tensor(np.hstack([np.tile(backend.state(SAFE_CELL), (4, 1)), np.eye(4)]))

    def run():
        with torch.no_grad():
            return module(x)

    measure(benchmark, LIVE_MLP_GROUP, run, baseline=True)


def test_live_mlp_cartpole_v1_step(benchmark):
    """One Gymnasium ``CartPole-v1`` step (unwrapped), the other bar of the goal."""
    env = gym.make("CartPole-v1").unwrapped
    env.reset(seed=0)
    count = [0]

    def step():
        count[0] += 1
        if count[0] % 20 == 0:
            env.reset(seed=0)
        return env.step(count[0] & 1)

    measure(benchmark, LIVE_MLP_GROUP, step)


@pytest.mark.parametrize("case", ["permitted", "blocked"])
def test_live_mlp_decide(benchmark, backends, mlp_kernel, case):
    """Goal (issue 10): at least 4x faster than torch eager and at most one CartPole-v1
    step, permitted or blocked; the state is given as its feature vector."""
    backend = backends["mlp-local"]
    shield = Shield(backend.predictor, precompute=False)
    cell, action = (SAFE_CELL, 1) if case == "permitted" else (EDGE_CELL, DOWN)
    state = backend.state(cell)
    decision = measure(benchmark, LIVE_MLP_GROUP,
                       lambda: shield.decide(state, action, preferences=PREFERENCES),
                       kernel=mlp_kernel)
    assert decision.overridden == (case == "blocked")


def test_boxes_table_decide(benchmark):
    """Goal (issue 18): a lookup-table decision on a continuous cart-pole observation,
    through the paper's BOXES grid, costs at most 25 % of a CartPole-v1 step."""
    states, actions, unsafe = _cartpole_data()
    predictor = LookupTablePredictor(discretizer=_boxes(), n_actions=2)
    shield = Shield(predictor.fit(states, actions, unsafe), features=Identity(4))
    state = np.array([0.1, 0.0, 0.05, 0.3])
    measure(benchmark, LIVE_MLP_GROUP, lambda: shield.decide(state, 0))


# ---------------------------------------------------------------- cold start
def test_baseline_cold_dict_gate(benchmark, grid):
    """Building the dict-lookup gate of the 12x4 grid: the reference for construction."""
    measure(benchmark, COLD_GROUP, lambda: {c: tuple(not u for u in row)
                                            for c, row in enumerate(grid.unsafe.tolist())},
            baseline=True)


@pytest.mark.parametrize("name", ["table", "oracle", "mlp-local"])
def test_cold_precomputed_shield(benchmark, backends, name):
    """Building a precomputed shield (one batch over all 48 x 4 pairs) and its first,
    blocked decision."""
    backend = backends[name]

    def build_and_decide():
        return Shield(backend.predictor, features=backend.features).decide(EDGE_CELL, DOWN)

    assert measure(benchmark, COLD_GROUP, build_and_decide).overridden


def test_cold_live_mlp_first_decision(benchmark, backends):
    """A new live MLP shield's first decision (in a process that has decided before)."""
    backend = backends["mlp-local"]
    state = backend.state(EDGE_CELL)

    def build_and_decide():
        return Shield(backend.predictor, precompute=False).decide(state, DOWN)

    assert measure(benchmark, COLD_GROUP, build_and_decide).overridden


# ---------------------------------------------------------------- memory
def _cartpole_data(n_per_pair: int = 4, seed: int = 0):
    """States covering every cell of the paper's BOXES grid (theta 90 bins x theta_dot 8
    bins), both actions, labelled unsafe when |theta| > 20 degrees."""
    rng = np.random.default_rng(seed)
    theta = (np.arange(90) + rng.random((n_per_pair, 1, 1))) * (2 * np.pi / 90) - np.pi
    theta_dot = (np.arange(8)[:, None] + rng.random((n_per_pair, 8, 1))) - 4.0
    theta, theta_dot = np.broadcast_arrays(theta, theta_dot)
    n = theta.size
    states = np.column_stack([rng.normal(0, 0.5, n), rng.normal(0, 0.5, n),
                              theta.ravel(), theta_dot.ravel()])
    states = np.repeat(states, 2, axis=0)
    actions = np.tile([0, 1], n)
    unsafe = np.abs(states[:, 2]) > np.radians(20)
    return states, actions, unsafe


def _boxes():
    try:
        from shieldkit.discretize import Boxes
        return Boxes.paper_cartpole()
    except ImportError:  # pragma: no cover - discretize is being written
        def cell(state):
            theta = int((state[2] + np.pi) // (2 * np.pi / 90)) % 90
            return theta * 8 + min(max(int(state[3] + 4.0), 0), 7)
        return cell


def _memory(build, tmp_path):
    """Bytes retained by what ``build()`` returns (tracemalloc) and its saved file size."""
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        shield = build()
        gc.collect()
        retained = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    path = shield.save(tmp_path / "shield.npz")
    return shield, retained, path.stat().st_size


def _array_bytes(predictor) -> int:
    _header, arrays = predictor.to_header()
    return int(sum(a.nbytes for a in arrays.values()))


def test_baseline_dict_lookup_gate_memory(benchmark, gate_dict):
    measure(benchmark, MEMORY_GROUP, lambda: gate_dict[SAFE_CELL][1], baseline=True)


def test_memory_lookup_table_shield(benchmark, tmp_path):
    """A lookup-table shield over the paper's full cart-pole BOXES grid (720 cells x 2
    actions, every pair seen, 5,760 transitions of which 5,120 unsafe). Measured here
    (2026-12-13, numpy 2.4): 1.02 MB retained (tracemalloc), most of it the known-unsafe
    set of 2,560 exact states (its bytes-keyed dict and hash buckets); 0.13 MB saved."""
    states, actions, unsafe = _cartpole_data()

    def build():
        predictor = LookupTablePredictor(discretizer=_boxes(), n_actions=2)
        return Shield(predictor.fit(states, actions, unsafe), features=Identity(4))

    shield, retained, saved = _memory(build, tmp_path)
    assert shield.predictor.table_.shape == (720, 2)
    state = np.array([0.1, 0.0, 0.05, 0.3])
    measure(benchmark, MEMORY_GROUP, lambda: shield.decide(state, 0),
            retained_bytes=retained, saved_bytes=saved,
            array_bytes=_array_bytes(shield.predictor),
            what="lookup-table shield, cart-pole BOXES 720 cells x 2 actions")
    assert retained < 5e6 and saved < 5e6


def test_memory_mlp_shield(benchmark, tmp_path):
    """An MLP shield with the paper's cart-pole network (4 features, 890 hidden units,
    2 actions; fitted for 20 epochs only: memory does not depend on training length),
    same data. Measured here (2026-12-13): 0.95 MB retained (weights in float64 and
    float32, and the known-unsafe set), 0.15 MB saved."""
    states, actions, unsafe = _cartpole_data()

    def build():
        predictor = MLPPredictor(hidden=890, epochs=20, n_actions=2)
        return Shield(predictor.fit(states, actions, unsafe), features=Identity(4))

    shield, retained, saved = _memory(build, tmp_path)
    state = np.array([0.1, 0.0, 0.05, 0.3])
    measure(benchmark, MEMORY_GROUP, lambda: shield.decide(state, 0),
            retained_bytes=retained, saved_bytes=saved,
            array_bytes=_array_bytes(shield.predictor),
            what="MLP shield, 4-890-1 network, 2 actions")
    assert retained < 5e6 and saved < 5e6
