"""Describing objects as data moved to :mod:`shieldkit.persistence` (its one home).

A private module: the names are re-exported without a warning, for the code that still
spells ``from shieldkit import _config``.
"""

from __future__ import annotations

from shieldkit.persistence import describe, rebuild

__all__ = ["describe", "rebuild"]
