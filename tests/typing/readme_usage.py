"""The README's "ten lines", as a user would type them: ``mypy`` checks this file.

Each result is assigned to an annotated variable, so a public signature that stops
returning what the README promises (``fit`` returning a bare ``EffectPredictor``,
``decide`` losing its ``Decision``) fails the type check. It also runs as plain Python:
``python tests/typing/readme_usage.py``.
"""

import numpy as np

from shieldkit import Decision, MLPPredictor, Shield
from shieldkit.envs import GridFeatures

local6, local12 = GridFeatures(6, 4, "local"), GridFeatures(12, 4, "local")  # border distances
cells = np.array([14, 14, 14, 14, 18, 12, 17])  # cells of the 6x4 controlled grid
actions = np.array([2, 0, 1, 3, 1, 2, 2])  # 0 up, 1 right, 2 down, 3 left
unsafe = np.array([1, 0, 0, 0, 1, 0, 0])  # did the move enter the cliff?
predictor: MLPPredictor = MLPPredictor(hidden=32, n_actions=4).fit(
    local6.transform(cells), actions, unsafe)
shield: Shield = Shield(predictor, threshold=0.7, fallback="best", features=local12)
decision: Decision = shield.decide(27, action=2, preferences=[0.1, 0.5, 0.9, 0.0])

action: int = decision.action
overridden: bool = decision.overridden
risk: np.ndarray = decision.risk
features: np.ndarray = local12.transform(np.array([27]))
print(action, overridden, risk.round(2))  # 1 True [0. 0. 1. 0.]
