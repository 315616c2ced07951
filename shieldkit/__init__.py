"""shieldkit: shields for safe exploration in reinforcement learning.

A shield sits between an agent and its environment and blocks actions that an effect
predictor expects to lead into an unsafe state, replacing them through a fallback.
"""

from shieldkit import envs  # registers the Gymnasium ids
from shieldkit.compare import Comparison, compare
from shieldkit.errors import (
    BackendContractError,
    InvalidInputError,
    NotFittedError,
    PersistenceError,
    ShieldkitError,
)
from shieldkit.fallback import (
    BestPreferred,
    Fallback,
    FixedAction,
    LeastRisky,
    RandomPermitted,
    UserFallback,
    make_fallback,
)
from shieldkit.features import Columns, DiscreteIndex, FeatureMap, Identity
from shieldkit.predictors import (
    EffectPredictor,
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
    SafetyModel,
    SklearnPredictor,
    load_predictor,
)
from shieldkit.shield import Decision, Shield, ShieldStats, load_shield
from shieldkit.verify import VerificationReport, verify
from shieldkit.wrappers import ShieldWrapper, VectorShieldWrapper

__version__ = "0.1.0"

__all__ = [
    "BackendContractError",
    "BestPreferred",
    "Columns",
    "Comparison",
    "Decision",
    "DiscreteIndex",
    "EffectPredictor",
    "Fallback",
    "FeatureMap",
    "FixedAction",
    "Identity",
    "InvalidInputError",
    "LeastRisky",
    "LookupTablePredictor",
    "MLPPredictor",
    "NotFittedError",
    "OraclePredictor",
    "PersistenceError",
    "RandomPermitted",
    "SafetyModel",
    "Shield",
    "ShieldStats",
    "ShieldWrapper",
    "ShieldkitError",
    "SklearnPredictor",
    "UserFallback",
    "VectorShieldWrapper",
    "VerificationReport",
    "compare",
    "envs",
    "load_predictor",
    "load_shield",
    "make_fallback",
    "verify",
]
