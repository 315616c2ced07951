"""The goals the benchmark report checks, each a ratio of two rows measured in one run.

Each target reads medians from the pytest-benchmark JSON of one run (``Lookup``) and
gives (target, measured, verdict). Ratios within a run survive a noisy machine far
better than absolute times; where the steadier ratio of minima differs, it is shown too.
"""

from __future__ import annotations

from typing import Any

from tests.benchmarks.constants import (
    BLOCKED_GROUP,
    ENV_GROUP,
    EPISODE_GROUP,
    FALLBACKS,
    LIVE_MLP_GROUP,
    MEMORY_GROUP,
    batch_group,
)

#: The formal groups of test_bench_formal.py (names kept in one place there).
FORMAL_H50 = "formal: H=50 value iteration, random MDP 100k x 4 x 3"
FORMAL_DECISIONS = ("formal: decisions on FrozenLake 8x8 (precomputed shields, the risk "
                    "budget's step)")
FORMAL_SYNTHESIS = "formal: synthesis on FrozenLake 8x8"
WRAPPER_GROUP = "wrapper-cliffwalking"
SPEC_WRAPPER_GROUP = ("formal: a wrapped FrozenLake 8x8 step (gym.make), unsafe-set shield "
                      "against a specification shield")


def per_call(bench: dict[str, Any], stat: str = "median") -> float:
    """Seconds per unit (per step for episodes, per call otherwise)."""
    value = bench["stats"][stat]
    steps = bench["extra_info"].get("steps")
    return value / steps if steps else value


class Lookup:
    """Medians (or minima) per unit by (group, test name); missing entries are None."""

    def __init__(self, benchmarks: list[dict[str, Any]]):
        self.by_key = {(b["group"], b["name"]): b for b in benchmarks}

    def get(self, group: str, name: str, stat: str = "median") -> float | None:
        bench = self.by_key.get((group, name))
        return None if bench is None else per_call(bench, stat)

    def extra(self, group: str, name: str, key: str) -> Any:
        bench = self.by_key.get((group, name))
        return None if bench is None else bench["extra_info"].get(key)


def fmt_us(seconds: float) -> str:
    us = seconds * 1e6
    if us >= 100:
        return f"{us:,.0f}"
    if us >= 10:
        return f"{us:.1f}"
    if us >= 1:
        return f"{us:.2f}"
    return f"{us:.3f}"


def fmt_ratio(x: float) -> str:
    return f"{x:.0f}x" if x >= 100 else f"{x:.1f}x" if x >= 10 else f"{x:.2f}x"


def _verdict(ok: bool) -> str:
    return "**met**" if ok else "**missed**"


def targets(benchmarks: list[dict[str, Any]]) -> list[tuple[str, str, str]]:
    """(target, measured, verdict) of every goal whose rows are in the run."""
    m = Lookup(benchmarks)
    rows: list[tuple[str, str, str]] = []
    # Issue 18: every precomputed decision, permitted or blocked, with or without
    # preferences, costs at most 10 % of the CliffWalking-v1 step it guards.
    cliff = m.get(ENV_GROUP, "test_gymnasium_cliffwalking_v1_step[wrapped]")
    precomputed = [("permitted", "test_baseline_precomputed_permitted"),
                   ("permitted, with preferences and an env mask",
                    "test_precomputed_permitted_with_preferences_and_mask")]
    for prefs in ("no-preferences", "preferences"):
        for fallback in FALLBACKS:
            precomputed.append((f"blocked, fallback {fallback}, {prefs.replace('-', ' ')}",
                                f"test_precomputed_blocked[{fallback}-{prefs}]"))
    precomputed.append(("blocked, with preferences and an env mask",
                        "test_precomputed_blocked_with_mask"))
    for what, name in precomputed:
        t = m.get(BLOCKED_GROUP, name)
        if t is not None and cliff:
            rows.append((f"precomputed decision, {what}: <= 10 % of a CliffWalking-v1 step",
                         f"{fmt_us(t)} vs {fmt_us(cliff)} µs = {100 * t / cliff:.1f} %",
                         _verdict(t <= 0.1 * cliff)))
    eager = m.get(LIVE_MLP_GROUP, "test_baseline_live_mlp_torch_eager[mlp-local]")
    step = m.get(LIVE_MLP_GROUP, "test_live_mlp_cartpole_v1_step")
    for case in ("permitted", "blocked"):
        t = m.get(LIVE_MLP_GROUP, f"test_live_mlp_decide[{case}]")
        if t is not None and eager and step:
            ok = eager / t >= 4 and t <= step
            rows.append((f"live MLP 4-190-1 decision, {case}: >= 4x faster than torch eager "
                         f"and <= one CartPole-v1 step",
                         f"{fmt_us(t)} µs; torch eager {fmt_us(eager)} µs "
                         f"({fmt_ratio(eager / t)}); CartPole-v1 step {fmt_us(step)} µs "
                         f"({fmt_ratio(t / step)})", _verdict(ok)))
    boxes = m.get(LIVE_MLP_GROUP, "test_boxes_table_decide")
    if boxes is not None and step:
        rows.append(("lookup-table decision on a continuous observation through BOXES: "
                     "<= 25 % of a CartPole-v1 step", f"{fmt_us(boxes)} vs {fmt_us(step)} µs "
                     f"= {100 * boxes / step:.0f} %", _verdict(boxes <= 0.25 * step)))
    plain = m.get(SPEC_WRAPPER_GROUP, "test_wrapped_frozen_lake_step[unsafe-set]")
    spec = m.get(SPEC_WRAPPER_GROUP, "test_wrapped_frozen_lake_step[specification]")
    if plain and spec:
        rows.append(("specification-shielded FrozenLake 8x8 step: <= 1.5x a step under the "
                     "unsafe-set shield", f"{fmt_us(spec)} vs {fmt_us(plain)} µs = "
                     f"{fmt_ratio(spec / plain)}", _verdict(spec <= 1.5 * plain)))
    raw = m.get(WRAPPER_GROUP, "test_baseline_raw_step")
    for name in ("oracle-no-feature-map", "oracle-live"):
        t = m.get(WRAPPER_GROUP, f"test_wrapped_step[{name}]")
        if t is not None and raw:
            rows.append((f"ShieldWrapper on CliffWalking-v1, oracle shield ({name}): added "
                         f"cost per step", f"{fmt_us(t - raw)} µs over the raw "
                         f"{fmt_us(raw)} µs ({fmt_ratio(t / raw)})", "measured"))
    storm = m.get(FORMAL_H50, "test_baseline_storm_h50[brief]")
    for name in ("test_analyse_h50[brief]", "test_reach_probability_h50[brief]"):
        t = m.get(FORMAL_H50, name)
        if t is not None and storm:
            rows.append((f"`{name}`: within 2x of Storm's model checking, same model, "
                         f"same run", f"{fmt_us(t)} vs {fmt_us(storm)} µs = "
                         f"{fmt_ratio(t / storm)}", _verdict(t / storm <= 2)))
    for step_name in ("analyse-H10", "analyse-unbounded", "delta_shield-H10",
                      "RiskBudgetShield"):
        t = m.get(FORMAL_SYNTHESIS, f"test_synthesis_frozen_lake[{step_name}]")
        if t is not None:
            rows.append((f"FrozenLake 8x8 synthesis, {step_name}: milliseconds",
                         f"{t * 1e3:.2f} ms", _verdict(t < 0.05)))
    gate = m.get(FORMAL_DECISIONS, "test_baseline_formal_dict_gate")
    for name in ("test_formal_precomputed_decide[delta-permitted]",
                 "test_formal_precomputed_decide[delta-blocked]", "test_risk_budget_step"):
        t = m.get(FORMAL_DECISIONS, name)
        if t is not None and gate:
            rows.append((f"`{name}` against a dict lookup", f"{fmt_us(t)} µs = "
                         f"{fmt_ratio(t / gate)}", "measured"))
    for name in ("test_predict_proba[mlp-local-1024]", "test_predict_proba_unchecked_mlp[1024]"):
        t = m.get(batch_group(1024), name)
        if t is not None:
            rows.append((f"`{name}`: >= 5 million rows/s", f"{1024 / t / 1e6:.1f} M rows/s",
                         _verdict(1024 / t >= 5e6)))
    base = m.get(EPISODE_GROUP, "test_baseline_sarsa_unshielded")
    t = m.get(EPISODE_GROUP, "test_sarsa_shielded[table-precomputed]")
    if t is not None and base:
        rows.append(("SARSA step gated by the precomputed lookup table: <= 3x unshielded",
                     f"{fmt_us(t)} vs {fmt_us(base)} µs = {fmt_ratio(t / base)}",
                     _verdict(t / base <= 3)))
    for name in ("test_memory_lookup_table_shield", "test_memory_mlp_shield"):
        retained = m.extra(MEMORY_GROUP, name, "retained_bytes")
        if retained is not None:
            rows.append((f"memory, {m.extra(MEMORY_GROUP, name, 'what')}: under 5 MB",
                         f"{retained / 1e6:.2f} MB retained", _verdict(retained < 5e6)))
    return rows
