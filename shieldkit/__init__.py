"""shieldkit: shields for safe exploration in reinforcement learning.

A shield sits between an agent and its environment and blocks actions that an effect
predictor expects to lead into an unsafe state, replacing them through a fallback.
"""

# The old module paths shieldkit.compare and shieldkit.verify forward moved names; they
# are loaded before the functions of the same names are bound here, so that importing
# them later cannot rebind shieldkit.compare or shieldkit.verify to the modules.
from shieldkit import compare as _compare_module  # noqa: F401
from shieldkit import envs  # registers the Gymnasium ids
from shieldkit import verify as _verify_module  # noqa: F401
from shieldkit.errors import (
    BackendContractError,
    InvalidInputError,
    NotFittedError,
    PersistenceError,
    ShieldkitError,
)
from shieldkit.evaluation import Comparison, compare, sweep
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
from shieldkit.oracle_shields import oracle_shield
from shieldkit.predictors import (
    EffectPredictor,
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
    SafetyModel,
    SklearnPredictor,
    load_predictor,
)
from shieldkit.shield import Shield, load_shield
from shieldkit.shield.decision import BatchDecision, Decision, ShieldStats
from shieldkit.verification import VerificationReport, verify
from shieldkit.wrappers import ShieldWrapper, VectorShieldWrapper

__version__ = "0.2.0.dev0"

__all__ = [
    "BackendContractError",
    "BatchDecision",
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
    "oracle_shield",
    "sweep",
    "verify",
]
