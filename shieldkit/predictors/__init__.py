"""Effect predictors: P(unsafe | state, action) from data or from a model."""

from shieldkit.predictors.base import EffectPredictor, load_predictor
from shieldkit.predictors.known_unsafe import KnownUnsafePairs
from shieldkit.predictors.mlp import MLPPredictor
from shieldkit.predictors.oracle import OraclePredictor, SafetyModel
from shieldkit.predictors.sklearn import SklearnPredictor
from shieldkit.predictors.table import LookupTablePredictor

__all__ = ["EffectPredictor", "KnownUnsafePairs", "LookupTablePredictor", "MLPPredictor",
           "OraclePredictor", "SafetyModel", "SklearnPredictor", "load_predictor"]
