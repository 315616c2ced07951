"""Gymnasium wrappers that put a shield between an agent and any discrete-action
environment: :class:`ShieldWrapper` for one environment, :class:`VectorShieldWrapper` for
a vector environment (one batched predictor call per step, correct across autoreset)."""

from shieldkit.wrappers._common import PreferenceSource, UnsafePredicate
from shieldkit.wrappers.labels import LabelUnsafe
from shieldkit.wrappers.single import ShieldWrapper, step_cost
from shieldkit.wrappers.vector import VectorShieldWrapper

__all__ = ["LabelUnsafe", "PreferenceSource", "ShieldWrapper", "UnsafePredicate",
           "VectorShieldWrapper", "step_cost"]
