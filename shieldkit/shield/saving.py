"""Reading a shield saved with :meth:`Shield.save <shieldkit.shield.Shield.save>` (data
and a JSON header, no pickle), and the check that a shield fits an environment."""

from __future__ import annotations

import os

from shieldkit import _config
from shieldkit._validation import check_int
from shieldkit.errors import InvalidInputError, PersistenceError
from shieldkit.fallback import (
    LEAST_RISKY,
    Fallback,
    FallbackCallable,
    NonePermittedSpec,
    WhenNonePermitted,
)
from shieldkit.features import FeatureMap
from shieldkit.persistence import read_archive
from shieldkit.predictors.base import EffectPredictor
from shieldkit.shield.core import Shield


def load_shield(path: str | os.PathLike, fallback: str | Fallback | FallbackCallable | None = None,
                *, when_none_permitted: NonePermittedSpec | None = None) -> Shield:
    """Load a shield saved with :meth:`Shield.save`.

    Parameters
    ----------
    path : path-like
    fallback : optional
        Replaces the saved fallback (needed for a user callable, which is not saved).
    when_none_permitted : optional
        Replaces the saved rule (needed for a callable, which is not saved). Files saved
        before the rule existed load with ``"least-risky"``, what they did.
    """
    header, arrays = read_archive(path, kind="shield")
    predictor = EffectPredictor.from_header(header["predictor"], arrays)
    # type-abstract: rebuild checks a class with issubclass(obj, base), never builds base.
    features = (None if header["features"] is None
                else _config.rebuild(header["features"], base=FeatureMap,  # type: ignore[type-abstract]
                                     what="features"))
    if fallback is None:
        fallback = _config.rebuild(header["fallback"], base=Fallback,  # type: ignore[type-abstract]
                                   what="fallback")
    if when_none_permitted is None:
        saved = header.get("when_none_permitted", LEAST_RISKY)
        try:
            if isinstance(saved, bool) or not isinstance(saved, str | int):
                raise InvalidInputError(f"when_none_permitted == {saved!r}")
            when_none_permitted = WhenNonePermitted(saved, predictor.n_actions_).spec
        except InvalidInputError as exc:
            raise PersistenceError(f"{str(path)!r} has a corrupted header: {exc}") from None
    return Shield(predictor, threshold=header["threshold"], fallback=fallback,
                  features=features, precompute=header.get("precompute", True),
                  when_none_permitted=when_none_permitted)


def check_n_actions(shield: Shield, n_actions: int) -> None:
    """Raise if ``shield`` scores a different number of actions than ``n_actions``."""
    n_actions = check_int(n_actions, "n_actions", min_value=1)
    if shield.n_actions != n_actions:
        raise InvalidInputError(f"the shield scores {shield.n_actions} actions, the "
                                f"environment has {n_actions}")
