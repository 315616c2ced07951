"""The errors shieldkit raises.

Every error derives from :class:`ShieldkitError`, so ``except ShieldkitError`` catches
anything the library raises on purpose. Invalid input also derives from ``ValueError``
(scikit-learn's convention), so code written against scikit-learn keeps working.
"""

from __future__ import annotations


class ShieldkitError(Exception):
    """Base class of every error raised by shieldkit."""


class NotFittedError(ShieldkitError, ValueError, AttributeError):
    """A learned predictor was used before ``fit``.

    Derives from ``ValueError`` and ``AttributeError`` like scikit-learn's own
    ``NotFittedError``.
    """


class InvalidInputError(ShieldkitError, ValueError):
    """An argument has the wrong shape, dtype, range or value."""


class BackendContractError(ShieldkitError, RuntimeError):
    """A predictor backend returned something that breaks the ``EffectPredictor`` contract.

    For example probabilities of the wrong shape or outside [0, 1]. The message names the
    backend class.
    """


class PersistenceError(ShieldkitError, ValueError):
    """A saved predictor or shield could not be loaded: truncated, corrupted, of another
    format version, or with shapes that do not match its header."""
