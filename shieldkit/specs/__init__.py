"""Temporal safety specifications: automata, past-time formulas, labels, products.

A specification is a deterministic safety automaton (:class:`Automaton`) over atomic
propositions, built directly, from a past-time LTL formula (:func:`compile_formula`), or
from a pattern (:func:`absence`, :func:`precedence`, :func:`bounded_response`, ...). A
labeller (:class:`StateLabels`, :class:`TransitionLabels`, :class:`StepLabels`) says which
propositions hold at a step: the label of the state *entered*. :func:`product` of a
:class:`~shieldkit.formal.FiniteMDP` with a specification is again a FiniteMDP
(:class:`ProductMDP`) whose failure is the violation, so every analysis and shield of
:mod:`shieldkit.formal` applies to it unchanged; :class:`Monitor` tracks the automaton
state of a run; :class:`ProductObservation` makes the product state the observation of a
toy-text environment (and :class:`BaseStateFeatures` lets a shield of the MDP alone
decide on it).
"""

from shieldkit.specs.automaton import Automaton
from shieldkit.specs.formula import Formula, FormulaSyntaxError, parse
from shieldkit.specs.labels import (
    Labeller,
    StateLabels,
    StepLabels,
    TransitionLabels,
    cliff_walking_labels,
    frozen_lake_labels,
    grid_labels,
)
from shieldkit.specs.monitor import Monitor
from shieldkit.specs.past import PastCompiler, compile_formula
from shieldkit.specs.patterns import (
    absence,
    absence_after,
    bounded_consecutive,
    bounded_existence,
    bounded_response,
    precedence,
    universality,
)
from shieldkit.specs.product import ProductMDP, product, toy_text_mdp
from shieldkit.specs.wrappers import BaseStateFeatures, ProductObservation

__all__ = ["Automaton", "BaseStateFeatures", "Formula", "FormulaSyntaxError", "Labeller",
           "Monitor", "PastCompiler", "ProductMDP", "ProductObservation", "StateLabels",
           "StepLabels", "TransitionLabels",
           "absence", "absence_after", "bounded_consecutive", "bounded_existence",
           "bounded_response", "cliff_walking_labels", "compile_formula",
           "frozen_lake_labels", "grid_labels", "parse", "precedence", "product",
           "toy_text_mdp", "universality"]
