"""Names and fixed inputs shared by the benchmark files and the report writer, so that the
suite and the report agree on groups and cases."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

WIDTH, HEIGHT = 12, 4
#: A 12x4 cell in the open (no unsafe action, no known-unsafe state): the common case.
SAFE_CELL = 13
#: The cell above the first cliff cell: "down" (2) is unsafe; a known-unsafe state.
EDGE_CELL = 25
BATCH_SIZES = (1, 4, 1024, 65_536)
BACKENDS = ("mlp-local", "mlp-absolute", "table", "oracle", "sklearn-logreg")
FALLBACKS = ("best", "random", "least-risky", "fixed:0")

# Group names, shared by the benchmark files and the target table below.
RISK_GROUP = "risk(state): one state, 4 actions"
EDGE_GROUP = "risk(state): known-unsafe state, 4 actions"
BLAS_GROUP = "MLP 4-190-1, 1024 rows: BLAS threads"
PRECOMPUTED_GROUP = "Shield.decide, precomputed table (Cliff feature map), proposal permitted"
BLOCKED_GROUP = ("Shield.decide, precomputed lookup-table shield: blocked against permitted "
                 "(per fallback, with and without preferences, with an env mask)")
LIVE_MLP_GROUP = ("Shield.decide, live MLP 4-190-1, one state, 4 actions: against torch eager "
                  "and a Gymnasium CartPole-v1 step")
COLD_GROUP = "cold start: building a shield, first decision"
ENV_GROUP = "env step: Cliff Walking 12x4"
EPISODE_GROUP = "SARSA episode on Cliff Walking 12x4 (per step)"
MEMORY_GROUP = "cart-pole shields: decide and memory"


def batch_group(n: int) -> str:
    return f"predict_proba: {n} rows"


def live_group(backend: str) -> str:
    return f"Shield.decide, live (precompute=False): {backend}"


def measure(benchmark: Any, group: str, fn: Callable[[], Any], *, baseline: bool = False,
            **extra: Any) -> Any:
    """Benchmark ``fn()`` in ``group``; ``baseline=True`` marks the group's reference row.

    ``extra`` goes to the JSON report (``rows`` for batches, ``steps`` for episodes,
    memory figures in bytes) and is shown by the report.
    """
    benchmark.group = group
    benchmark.extra_info["baseline"] = baseline
    benchmark.extra_info.update(extra)
    return benchmark(fn)
