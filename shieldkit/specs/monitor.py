"""A monitor: a safety automaton bound to the labeller that feeds it.

:class:`Monitor` is the one place where a labeller's valuations become an automaton's
letters. It checks, once, that the labeller declares every proposition the automaton
reads (an undeclared one would otherwise be silently false), and drops the labeller's
other propositions. It tracks the automaton state of a run by the package's convention
(:mod:`shieldkit.specs.labels`): at the start the automaton reads the label of the initial
observation, and after every step the label of the state entered::

    q = monitor.start(observation, info)                      # at reset
    q = monitor.step(q, observation, action, next_observation, info)   # after a step

The same letters, for every outcome of a finite MDP, build the product
(:func:`~shieldkit.specs.product`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldkit.errors import InvalidInputError
from shieldkit.specs._valuations import letter_of, project
from shieldkit.specs.automaton import Automaton
from shieldkit.specs.labels import Labeller

if TYPE_CHECKING:
    from shieldkit.formal.mdp import FiniteMDP


class Monitor:
    """An automaton and a labeller, checked to fit together.

    Parameters
    ----------
    automaton : Automaton
    labeller : Labeller
        Must declare every proposition of ``automaton``.

    Raises
    ------
    InvalidInputError
        If the automaton reads a proposition the labeller does not declare.
    """

    def __init__(self, automaton: Automaton, labeller: Labeller) -> None:
        if not isinstance(automaton, Automaton):
            raise InvalidInputError(f"automaton == {automaton!r}, expected a "
                                    f"shieldkit.specs.Automaton")
        if not isinstance(labeller, Labeller):
            raise InvalidInputError(f"labeller == {labeller!r}, expected a "
                                    f"shieldkit.specs.Labeller (StateLabels, "
                                    f"TransitionLabels or StepLabels)")
        missing = [p for p in automaton.propositions if p not in labeller.propositions]
        if missing:
            raise InvalidInputError(
                f"the specification reads {missing}, which the labeller does not declare "
                f"(it declares {labeller.propositions!r}): label them, or they would be "
                f"false at every step")
        self.automaton, self.labeller = automaton, labeller
        # per step, in Python: each declared name's bit in the automaton's letter (0 for
        # the names it does not read), and the table as lists
        self._bits = {p: 1 << automaton.propositions.index(p) if p in automaton.propositions
                      else 0 for p in labeller.propositions}
        self._rows = automaton.table.tolist()

    def letter(self, valuation: Iterable[str]) -> int:
        """The automaton's letter of a valuation the labeller produced."""
        if isinstance(valuation, int | np.integer):
            source = letter_of(valuation, self.labeller.propositions)
            return int(self.letters(np.array([source]))[0])
        letter = 0
        try:
            for prop in valuation:
                letter |= self._bits[prop]
        except (KeyError, TypeError):
            letter_of(valuation, self.labeller.propositions)  # raises, naming the culprit
            raise
        return letter

    def letters(self, labeller_letters: np.ndarray) -> np.ndarray:
        """The labeller's letters (bitmasks over its propositions) as the automaton's,
        the shape of ``labeller_letters``."""
        return project(labeller_letters, self.labeller.propositions,
                       self.automaton.propositions)

    @property
    def initial(self) -> int:
        """The automaton state before the first label."""
        return self.automaton.initial

    def start(self, observation: Any, info: Any = None) -> int:
        """The automaton state at the start of an episode: after reading the label of the
        initial observation."""
        letter = self.letter(self.labeller.initial_label(observation, info))
        return self._rows[self.automaton.initial][letter]

    def step(self, state: int, observation: Any, action: Any, next_observation: Any,
             info: Any = None) -> int:
        """The automaton state after the step ``observation --action-->
        next_observation`` from automaton state ``state``: ``delta(state,
        label(next_observation))``."""
        letter = self.letter(self.labeller.label(observation, action, next_observation, info))
        if state.__class__ is not int or not 0 <= state < len(self._rows):
            return self.automaton.step(state, letter)  # checks the state, or converts it
        return self._rows[state][letter]

    def run(self, observations: Iterable[Any], actions: Iterable[Any] | None = None
            ) -> np.ndarray:
        """The automaton states of an episode ``o_0, o_1, ...`` (actions optional, for
        labellers that read them): after ``o_0``, after ``o_1``, ...; shape (n_obs,)."""
        observations = list(observations)
        if not observations:
            return np.zeros(0, dtype=np.int64)
        acts = [None] * (len(observations) - 1) if actions is None else list(actions)
        if len(acts) != len(observations) - 1:
            raise InvalidInputError(f"{len(acts)} actions for {len(observations)} "
                                    f"observations, expected one fewer")
        states = [self.start(observations[0])]
        for t, action in enumerate(acts):
            states.append(self.step(states[-1], observations[t], action, observations[t + 1]))
        return np.asarray(states, dtype=np.int64)

    def is_bad(self, state: int) -> bool:
        """Whether the automaton state is a violation."""
        return self.automaton.is_bad(state)

    def outcome_letters(self, mdp: FiniteMDP) -> np.ndarray:
        """The automaton letter of every stored outcome of ``mdp.transitions`` (the label
        of the state it enters; 0 for FAIL and DONE), shape (nnz,), int64."""
        letters = np.asarray(self.labeller.outcome_letters(mdp), dtype=np.int64)
        if letters.shape != (mdp.transitions.nnz,):
            raise InvalidInputError(f"{type(self.labeller).__name__}.outcome_letters gave "
                                    f"shape {letters.shape}, expected "
                                    f"({mdp.transitions.nnz},)")
        return self.letters(letters)

    def initial_letters(self, mdp: FiniteMDP) -> np.ndarray:
        """The automaton letter of every state as an initial state, shape (n_states,)."""
        letters = np.asarray(self.labeller.initial_letters(mdp), dtype=np.int64)
        if letters.shape != (mdp.n_states,):
            raise InvalidInputError(f"{type(self.labeller).__name__}.initial_letters gave "
                                    f"shape {letters.shape}, expected ({mdp.n_states},)")
        return self.letters(letters)

    def __repr__(self) -> str:
        return f"Monitor({self.automaton!r}, {type(self.labeller).__name__})"
