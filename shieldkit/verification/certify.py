"""Certification beyond sampling: an MLP shield blocks an action in a whole box of states.

Interval bound propagation (:meth:`shieldkit.MLPPredictor.risk_bounds`) gives sound lower
and upper bounds of the network's risk over a box; if the lower bound exceeds the
threshold, the shield blocks that action for *every* state in the box. The geometry of
the boxes is the discretiser's (:meth:`shieldkit.discretize.Boxes.cell_boxes`). Not
certified means "not proven", not "permitted somewhere".
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shieldkit._validation import check_probability
from shieldkit.discretize import Boxes
from shieldkit.errors import InvalidInputError
from shieldkit.features import Columns, Identity
from shieldkit.predictors.mlp import MLPPredictor
from shieldkit.shield import Shield


def certify_blocked(predictor: MLPPredictor, low: Any, high: Any, threshold: float,
                    margin: float = 1e-5) -> np.ndarray:
    """Actions certified blocked for *every* state in the box ``[low, high]``.

    An action is certified when the sound lower bound of its risk exceeds ``threshold +
    margin`` (the margin covers floating-point rounding and the float32 batch path); a
    shield with that predictor and threshold then blocks it everywhere in the box.

    Parameters
    ----------
    predictor : MLPPredictor
    low, high : array-like of shape (n_features,)
    threshold : float in [0, 1]
    margin : float

    Returns
    -------
    ndarray of bool, shape (n_actions,)
    """
    threshold = check_probability(threshold, "threshold")
    if not isinstance(predictor, MLPPredictor):
        raise InvalidInputError(f"predictor == {predictor!r}, certification needs a fitted "
                                f"MLPPredictor")
    lower, _ = predictor.risk_bounds(low, high)
    return lower > threshold + margin


def certify_cells(shield: Shield, boxes: Boxes,
                  bounds: tuple[Sequence[float], Sequence[float]] | None = None,
                  margin: float = 1e-5) -> dict[str, Any]:
    """Certify, for every cell of a BOXES discretiser, the actions an MLP shield blocks in
    *every* state of the cell.

    The shield's predictor must be an :class:`~shieldkit.MLPPredictor` and its feature map
    ``None``, :class:`~shieldkit.Identity` or :class:`~shieldkit.Columns` (a box of states
    is then a box of features). Sound: a certified (cell, action) is blocked for every
    state in the cell (the known-unsafe constraint can only raise a risk).

    Parameters
    ----------
    shield : Shield
    boxes : Boxes
    bounds : (low, high) or None
        Narrower per-variable ranges than the discretiser's (its edge bins reach +-inf
        for clipped variables otherwise).
    margin : float
        Risk margin above the threshold.

    Returns
    -------
    dict
        ``cells`` (the number of cells), ``certified_pairs`` (the number of certified
        (cell, action) pairs), ``per_action`` (certified cells per action) and ``pairs``
        (the certified pairs, as [cell, action] lists).
    """
    predictor = shield.predictor
    if not isinstance(predictor, MLPPredictor):
        raise InvalidInputError(f"shield.predictor == {predictor!r}, certification needs an "
                                f"MLPPredictor")
    features = shield.features
    if features is None or isinstance(features, Identity):
        columns = np.arange(predictor.n_features_in_)
    elif isinstance(features, Columns):
        columns = np.asarray(features.columns)
    else:
        raise InvalidInputError(f"shield.features == {features!r}, certification needs None, "
                                f"Identity or Columns")
    low, high = boxes.cell_boxes(bounds)
    pairs = []
    for cell in range(len(low)):
        blocked = certify_blocked(predictor, low[cell, columns], high[cell, columns],
                                  shield.threshold, margin)
        pairs += [[cell, int(a)] for a in np.flatnonzero(blocked)]
    per_action = [sum(1 for _, a in pairs if a == k) for k in range(shield.n_actions)]
    return {"cells": len(low), "certified_pairs": len(pairs), "per_action": per_action,
            "pairs": pairs}
