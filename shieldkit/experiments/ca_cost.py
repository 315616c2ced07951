"""What the contextual affordance cost in a reproduction: the unsafe visits spent
collecting its data in the controlled setup, beside those it saved in the full one.

The collection runs once and serves every shielded agent; the savings are per agent
(``saved`` = the unshielded agents' unsafe visits minus the shielded ones', mean over
seeds) and over all agents of the comparison.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldkit.evaluation.comparison import BASELINE, Comparison


def collection_cost(data: Any, *, distinct_pairs: int, pairs: str) -> dict[str, Any]:
    """What collecting ``data`` cost.

    Parameters
    ----------
    data : TransitionData
    distinct_pairs : int
        Distinct (state, action) pairs among the transitions.
    pairs : str
        What a pair is (for example "(cell, action)").

    Returns
    -------
    dict
        ``episodes``, ``steps``, ``unsafe_visits``, ``distinct_pairs``, ``pairs``.
    """
    return {"episodes": int(data.n_episodes), "steps": len(data),
            "unsafe_visits": int(data.unsafe_visits), "distinct_pairs": int(distinct_pairs),
            "pairs": pairs}


def ca_cost(collection: dict[str, Any], comparison: Comparison) -> dict[str, Any]:
    """The collection's cost beside each shield's unsafe visits in the full setup.

    Parameters
    ----------
    collection : dict
        From :func:`collection_cost`.
    comparison : Comparison
        Has the unshielded baseline ``"none"``.

    Returns
    -------
    dict
        ``collection`` (as given), ``agents`` (seeds), ``episodes`` (per agent), and
        ``full``: per shield ``unsafe_visits_per_agent`` (mean over seeds of the unsafe
        visits in all of an agent's episodes), ``unsafe_visits_all_agents``,
        ``saved_per_agent`` and ``saved_all_agents`` (the baseline's minus the shield's).
    """
    totals = {name: np.nansum(comparison.metric(name, "unsafe"), axis=1)
              for name in comparison.shields}
    base = totals[BASELINE]
    full = {}
    for name, total in totals.items():
        full[name] = {"unsafe_visits_per_agent": float(total.mean()),
                      "unsafe_visits_all_agents": int(total.sum()),
                      "saved_per_agent": float(base.mean() - total.mean()),
                      "saved_all_agents": int(base.sum() - total.sum())}
    episodes = comparison.metric(BASELINE, "unsafe").shape[1]
    return {"collection": dict(collection), "agents": len(comparison.seeds),
            "episodes": int(episodes), "full": full}


def ca_cost_markdown(cost: dict[str, Any]) -> list[str]:
    """The summary's section on what the CA cost, as lines."""
    c = cost["collection"]
    lines = ["## What the contextual affordance cost", "",
             f"Collecting in the controlled setup: {c['episodes']:,} episodes, "
             f"{c['steps']:,} steps, **{c['unsafe_visits']:,} unsafe visits**, "
             f"{c['distinct_pairs']:,} distinct {c['pairs']} pairs. The collection runs "
             f"once; the full setup's numbers are unsafe visits over all "
             f"{cost['episodes']} episodes of an agent (mean over {cost['agents']} agents) "
             "and over all agents; saved = `none` minus the shield.", "",
             "| shield | unsafe visits per agent | saved per agent | unsafe visits, all "
             "agents | saved, all agents |", "|---|---|---|---|---|"]
    for name, row in cost["full"].items():
        lines.append(f"| {name} | {row['unsafe_visits_per_agent']:,.1f} | "
                     f"{row['saved_per_agent']:,.1f} | {row['unsafe_visits_all_agents']:,} | "
                     f"{row['saved_all_agents']:,} |")
    return lines
