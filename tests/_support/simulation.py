"""The models, seeded episode runners and planted budget defect of the formal shields'
simulation checks, shared by ``tests/formal/test_simulation.py`` (which asserts on
them) and ``tests/formal/report.py`` (which reports the same figures).

The models are FrozenLake 8x8 (slippery) and slippery Cliff Walking, read from
Gymnasium's own tables; episodes draw uniformly random proposals and are truncated at
:data:`MAX_STEPS` steps.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from scipy.stats import beta

from shieldkit import Shield
from shieldkit.envs.transition_table import cliff_fall, frozen_lake_holes
from shieldkit.formal import FiniteMDP, RiskBudgetShield, winning_region
from tests._support.mdps import brute_force_risk, dense

CONFIDENCE = 0.999
MAX_STEPS = 50


def lake_env(**kwargs) -> gym.Env:
    return gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True, **kwargs)


def _lake() -> FiniteMDP:
    env = lake_env()
    return FiniteMDP.from_gymnasium(env, frozen_lake_holes(env))


LAKE = _lake()
CLIFF = FiniteMDP.from_gymnasium(gym.make("CliffWalking-v1", is_slippery=True), cliff_fall)
MODELS = {"lake": LAKE, "cliff": CLIFF}


def lower_bound(failures: int, trials: int, confidence: float = CONFIDENCE) -> float:
    """One-sided Clopper-Pearson lower confidence bound of a binomial proportion."""
    return 0.0 if failures == 0 else float(beta.ppf(1 - confidence, failures,
                                                    trials - failures + 1))


class Table:
    """The model as Python lists: one outcome drawn by a uniform number."""

    def __init__(self, mdp: FiniteMDP):
        matrix = mdp.transitions
        self.n, self.k = mdp.n_states, mdp.n_actions
        self.rows = []
        for r in range(matrix.shape[0]):
            start, stop = matrix.indptr[r], matrix.indptr[r + 1]
            cum = np.cumsum(matrix.data[start:stop])
            self.rows.append((matrix.indices[start:stop].tolist(), (cum / cum[-1]).tolist()
                              if len(cum) else []))

    def step(self, state: int, action: int, u: float) -> int:
        cols, cum = self.rows[state * self.k + action]
        for col, c in zip(cols, cum, strict=True):
            if u < c:
                return col
        return cols[-1]


TABLES = {name: Table(mdp) for name, mdp in MODELS.items()}


def budget_failures(name: str, shield: Shield, episodes: int, seed: int) -> int:
    """Episodes (of at most MAX_STEPS steps) of uniformly random proposals through
    ``shield`` on the model's table, from the initial state; how many failed."""
    table, mdp = TABLES[name], MODELS[name]
    rng = np.random.default_rng(seed)
    start = int(np.flatnonzero(mdp.initial)[0])
    failures = 0
    for _ in range(episodes):
        proposals = rng.integers(table.k, size=MAX_STEPS).tolist()
        draws = rng.random(MAX_STEPS).tolist()
        s = start
        shield.start_episode(s)
        for t in range(MAX_STEPS):
            action = shield.decide(s, proposals[t]).action
            col = table.step(s, action, draws[t])
            if col >= table.n:  # FAIL or DONE: the episode ends, the next one starts
                failures += col == table.n
                break
            shield.observe(s, action, col)
            s = col
    return failures


class TwiceTheBudget(RiskBudgetShield):
    """Defect: starts every episode with twice the budget (claiming delta)."""

    def initial_memory(self, observation):
        return min(1.0, 2.0 * super().initial_memory(observation))


#: (model, delta, episodes): episodes chosen for power against the 2x defect.
BUDGET_CASES = [("lake", 0.01, 20_000), ("lake", 0.05, 2000), ("lake", 0.2, 500),
                ("cliff", 0.05, 300), ("cliff", 0.2, 500), ("cliff", 0.4, 500)]


def optimal_policies(mdp: FiniteMDP, horizon: int) -> list[np.ndarray]:
    """``policies[j]`` (j = 1 .. H - 1): the safest action with j steps left, from the
    brute force (argmin over the available actions of q_j)."""
    policies = [np.zeros(mdp.n_states, dtype=np.int64)]
    for steps in range(1, horizon):
        q = np.where(mdp.available, brute_force_risk(mdp, steps), np.inf)
        policies.append(q.argmin(axis=1))
    return policies


def rollouts(mdp: FiniteMDP, states: np.ndarray, actions: np.ndarray, horizon: int,
             rng: np.random.Generator) -> np.ndarray:
    """For each (state, action): the action, then the safest continuation; whether FAIL
    is reached within ``horizon`` steps (vectorised over the rollouts)."""
    n, k = mdp.n_states, mdp.n_actions
    cum = np.cumsum(dense(mdp).reshape(n * k, n + 2), axis=1)
    cum /= np.maximum(cum[:, -1:], 1e-300)
    policies = optimal_policies(mdp, horizon)
    s, a = states.copy(), actions.copy()
    failed = np.zeros(len(s), bool)
    alive = np.ones(len(s), bool)
    for step in range(horizon):
        if step:
            a = policies[horizon - step][s]
        u = rng.random(len(s))
        col = np.minimum((cum[s * k + a] <= u[:, None]).sum(axis=1), n + 1)
        failed |= alive & (col == n)
        alive &= col < n
        s = np.where(alive, col, 0)
    return failed


def delta_decisions(name: str, shield: Shield, episodes: int, seed: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(state, executed action) of every decision a random proposer's episodes met in
    which the shield permitted something (the guarantee's scope)."""
    table, mdp = TABLES[name], MODELS[name]
    rng = np.random.default_rng(seed)
    start = int(np.flatnonzero(mdp.initial)[0])
    states, actions = [], []
    for _ in range(episodes):
        s = start
        for _ in range(MAX_STEPS):
            decision = shield.decide(s, int(rng.integers(table.k)))
            if not decision.no_safe_action:
                states.append(s)
                actions.append(decision.action)
            col = table.step(s, decision.action, float(rng.random()))
            if col >= table.n:
                break
            s = col
    return np.array(states), np.array(actions)


#: (model, delta, horizon). On the lake a horizon one step short permits actions whose
#: H-step risk exceeds delta (H = 2, delta 0.12: up to 2/9; H = 4, delta 0.2: up to 0.26).
DELTA_CASES = [("lake", 0.12, 2), ("lake", 0.2, 4), ("cliff", 0.2, 3)]


def winning_failures(name: str, shield: Shield, episodes: int, seed: int
                     ) -> tuple[int, int]:
    """Episodes from uniformly drawn winning states (of the true model), random
    proposals: how many reached the unsafe set, and how many steps left the region."""
    table, mdp = TABLES[name], MODELS[name]
    region = winning_region(mdp)
    starts = np.flatnonzero(region)
    rng = np.random.default_rng(seed)
    failures = outside = 0
    for _ in range(episodes):
        s = int(rng.choice(starts))
        for _ in range(MAX_STEPS * 2):
            decision = shield.decide(s, int(rng.integers(table.k)))
            col = table.step(s, decision.action, float(rng.random()))
            if col == table.n:
                failures += 1
                break
            if col > table.n:
                break
            outside += not region[col]
            s = col
    return failures, outside
