"""Checking shields: exhaustive verification against an oracle, and certification of
MLP shields over whole boxes of states."""

from shieldkit.verification.certify import certify_blocked, certify_cells
from shieldkit.verification.oracle import OracleFunction, as_oracle, oracle_labels
from shieldkit.verification.report import REPORT_FORMAT_VERSION, StateResult, VerificationReport
from shieldkit.verification.verify import verify

__all__ = ["REPORT_FORMAT_VERSION", "OracleFunction", "StateResult", "VerificationReport",
           "as_oracle", "certify_blocked", "certify_cells", "oracle_labels", "verify"]
