"""Properties of the exact models behind the oracles, against Gymnasium itself.

(a) *Cliff Walking against Gymnasium's dynamics*: on every cell and action, and along
    drawn walks (falls and goals included), shieldkit's ``CliffWalkingEnv(12, 4,
    walls="stay")`` steps exactly as Gymnasium's ``CliffWalking-v1`` stepped from the same
    cell (next cell, reward, termination), its ``info["unsafe"]``, the
    ``CliffWalkingModel`` and the oracle shield on it say "unsafe" exactly when
    Gymnasium's reward is -100, and the default ``walls="blocked"`` environment and model
    agree wherever the move is available (an unavailable move is one Gymnasium leaves in
    place).
(b) *Several unsafe outcomes of one action add up*: for drawn toy-text tables (1-4
    outcomes per action, repeated next states, holes and -100 rewards) and drawn slippery
    ``FrozenLake-v1`` maps, ``TransitionTableModel.unsafe_probability`` and
    ``FiniteMDP.from_gymnasium(...).one_step_risk()`` equal the exact sum (``math.fsum``)
    of the unsafe outcomes' probabilities, ``unsafe_table`` is that sum ``> tolerance``,
    and the oracle shield permits exactly the others.

Planted defects at the end: a grid whose cliff includes the goal cell, a grid whose
right wall lets the agent through onto the next row, and a table model that assigns
(``=``) each unsafe outcome's probability instead of adding it (``+=``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from properties._defects import LastOutcomeWins
from properties._helpers import FAILS, no_shrink_settings, plant
from shieldkit import OraclePredictor, Shield
from shieldkit.envs import cliff_walking
from shieldkit.envs.transition_table import TransitionTableModel, frozen_lake_holes
from shieldkit.formal import FiniteMDP

CLIFF_REWARD = -100
START = 36  # Gymnasium's start cell


# --------------------------------------------------------------------------- (a) cliff
class CliffPair:
    """Gymnasium's ``CliffWalking-v1`` and shieldkit's environments and models of the
    same grid, stepped from the same cell and compared."""

    def __init__(self) -> None:
        self.theirs: Any = gym.make("CliffWalking-v1").unwrapped  # no wrappers: its step
        self.theirs.reset(seed=0)
        self.stay = cliff_walking.CliffWalkingEnv(12, 4, walls="stay")
        self.blocked = cliff_walking.CliffWalkingEnv(12, 4)
        self.models = {"stay": cliff_walking.CliffWalkingModel(12, 4, "stay"),
                       "blocked": cliff_walking.CliffWalkingModel(12, 4)}
        self.shields = {name: Shield(OraclePredictor(model),
                                     features=cliff_walking.GridFeatures(12, 4, "index"))
                        for name, model in self.models.items()}

    def step(self, cell: int, action: int) -> tuple[int, bool]:
        """Step every environment from ``cell``; return Gymnasium's next cell and
        termination."""
        self.theirs.s = cell
        nxt, reward, terminated, _, _ = self.theirs.step(action)
        fell = reward == CLIFF_REWARD
        where = f"cell {cell} action {action}"
        self.stay.reset()
        self.stay.cell = cell
        ours = self.stay.step(action)
        assert ours[:3] == (nxt, float(reward), terminated), (
            f"{where}: shieldkit steps to {ours[:3]}, Gymnasium to "
            f"{(nxt, float(reward), terminated)}")
        assert ours[4]["unsafe"] == fell, f"{where}: info['unsafe'] {ours[4]['unsafe']}"
        self.blocked.reset()
        self.blocked.cell = cell
        available = bool(self.blocked.action_mask()[action])
        for name in ("stay", "blocked") if available else ("stay",):
            unsafe = bool(self.models[name].unsafe_actions(np.array([float(cell)]))[action])
            permitted = bool(self.shields[name].action_mask(cell)[action])
            assert unsafe == fell and permitted == (not fell), (
                f"{where}: the {name} model says unsafe={unsafe} (oracle permits="
                f"{permitted}), Gymnasium's reward is {reward}")
        if available:
            assert self.blocked.step(action)[:3] == ours[:3], f"{where}: blocked walls"
        else:
            # off the grid: Gymnasium stays (and a cliff cell's stay falls to the start)
            assert nxt == cell or (fell and nxt == START), (
                f"{where}: unavailable with blocked walls, but Gymnasium moves to {nxt}")
        return nxt, terminated


def cliff_matches_gymnasium(**given_settings: Any) -> Callable[[], None]:
    """The property (a), for the grid class in ``shieldkit.envs.cliff_walking`` at the
    time of the call (a planted defect replaces it)."""
    from hypothesis import settings

    pair = CliffPair()

    @given(start=st.integers(0, 47), moves=st.lists(st.integers(0, 3), max_size=40))
    @settings(**given_settings)
    def walk(start: int, moves: list[int]) -> None:
        cell = start
        for action in moves:
            cell, terminated = pair.step(cell, action)
            if terminated:
                cell = START  # a new episode

    def check() -> None:
        for cell in range(48):
            for action in range(4):
                pair.step(cell, action)
        walk()

    return check


def test_cliff_walking_matches_gymnasium_on_every_cell_and_along_walks() -> None:
    cliff_matches_gymnasium()()


# --------------------------------------------------------------------------- (b) sums
Table = dict[int, dict[int, list[tuple[float, int, float, bool]]]]


@st.composite
def outcome_tables(draw: Any) -> tuple[Table, Callable[[int, int, int, float], bool]]:
    """A toy-text table (1-5 states, 1-3 actions, 1-4 outcomes each with integer
    weights, next states repeated) and a predicate: entering a hole, or reward -100."""
    n, k = draw(st.integers(1, 5)), draw(st.integers(1, 3))
    holes = frozenset(draw(st.sets(st.integers(0, n - 1))))
    table: Table = {}
    for s in range(n):
        table[s] = {}
        for a in range(k):
            m = draw(st.integers(1, 4))
            weights = [draw(st.integers(1, 4)) for _ in range(m)]
            table[s][a] = [(w / sum(weights), draw(st.integers(0, n - 1)),
                            draw(st.sampled_from([-1.0, 0.0, -100.0])), draw(st.booleans()))
                           for w in weights]

    def unsafe(state: int, action: int, next_state: int, reward: float) -> bool:
        return next_state in holes or reward <= CLIFF_REWARD

    return table, unsafe


@st.composite
def lake_maps(draw: Any) -> tuple[Table, Callable[[int, int, int, float], bool]]:
    """A slippery ``FrozenLake-v1`` on a drawn 3x3 to 5x5 map (start top left, goal
    bottom right, holes anywhere else) and :func:`frozen_lake_holes`."""
    size = draw(st.integers(3, 5))
    cells = ["S", *(draw(st.sampled_from("FFH")) for _ in range(size * size - 2)), "G"]
    desc = ["".join(cells[r * size:(r + 1) * size]) for r in range(size)]
    env = gym.make("FrozenLake-v1", desc=desc, is_slippery=True)
    base: Any = env.unwrapped
    return base.P, frozen_lake_holes(env)


def unsafe_outcomes_add_up(model_cls: type[TransitionTableModel] = TransitionTableModel,
                           **given_settings: Any) -> Callable[[], None]:
    """The property (b) for models ``model_cls(table, unsafe, tolerance=...)``."""
    from hypothesis import settings

    @given(case=outcome_tables() | lake_maps(), data=st.data())
    @settings(**given_settings)
    def check(case: tuple[Table, Callable[[int, int, int, float], bool]], data: Any) -> None:
        table, unsafe = case
        n, k = len(table), len(table[0])
        exact = np.array([[math.fsum(p for p, nxt, reward, _ in table[s][a]
                                     if unsafe(s, a, int(nxt), float(reward)))
                           for a in range(k)] for s in range(n)])
        several = [[sum(unsafe(s, a, int(nxt), float(r)) for _, nxt, r, _ in table[s][a])
                    for a in range(k)] for s in range(n)]
        sums = sorted(set(exact.reshape(-1).tolist()) - {1.0})
        tolerance = data.draw((st.sampled_from(sums) if sums else st.nothing())
                              | st.floats(0.0, 0.999), label="tolerance")
        model = model_cls(table, unsafe, tolerance=tolerance)
        mdp = FiniteMDP.from_gymnasium(SimpleNamespace(P=table), unsafe)
        shield = Shield(OraclePredictor(model))
        for name, got in (("unsafe_probability", model.unsafe_probability),
                          ("FiniteMDP.one_step_risk", mdp.one_step_risk())):
            wrong = np.argwhere(np.abs(got - exact) > 1e-12)
            if len(wrong):
                s, a = map(int, wrong[0])
                raise AssertionError(
                    f"{name}[{s}, {a}] == {got[s, a]!r}, the {several[s][a]} unsafe "
                    f"outcomes of {table[s][a]} sum to {exact[s, a]!r}")
        np.testing.assert_array_equal(model.unsafe_table,
                                      model.unsafe_probability > tolerance)
        for s in range(n):
            np.testing.assert_array_equal(shield.action_mask(s),
                                          model.unsafe_probability[s] <= tolerance,
                                          err_msg=f"oracle shield, state {s}")

    return check


test_several_unsafe_outcomes_of_one_action_add_up = unsafe_outcomes_add_up()


# --------------------------------------------------------------------------- planted
class GoalIsCliff(cliff_walking.CliffGrid):
    """Defect: the cliff's right end off by one, ``start < cell <= goal``."""

    def is_cliff(self, cell: int) -> bool:
        return self.start < cell <= self.goal


class RightWallLetsThrough(cliff_walking.CliffGrid):
    """Defect: the right wall tested with ``col <= width``: "right" from the last
    column (above the bottom row) steps onto the first cell of the next row."""

    def __post_init__(self) -> None:
        super().__post_init__()
        next_cell, terminal = self.next_cell.copy(), self.terminal.copy()
        for row in range(self.height - 1):
            cell = row * self.width + self.width - 1
            next_cell[cell, cliff_walking.RIGHT] = cell + 1
            terminal[cell, cliff_walking.RIGHT] = False
        for name, table in (("next_cell", next_cell), ("terminal", terminal)):
            table.setflags(write=False)
            object.__setattr__(self, name, table)




@pytest.mark.parametrize("defect", [GoalIsCliff, RightWallLetsThrough],
                         ids=lambda d: d.__name__)
def test_catches_a_cliff_model_off_by_one_at_an_edge(defect: type,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    plant(monkeypatch, cliff_walking.CliffGrid, defect)
    with pytest.raises(FAILS, match="cell"):
        cliff_matches_gymnasium(phases=no_shrink_settings().phases)()


def test_catches_assigning_instead_of_adding_unsafe_outcomes() -> None:
    with pytest.raises(FAILS, match="unsafe outcomes of"):
        unsafe_outcomes_add_up(LastOutcomeWins, phases=no_shrink_settings().phases)()
