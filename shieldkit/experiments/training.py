"""Moved to :mod:`shieldkit.evaluation.episodes`; the old names keep working with a
``DeprecationWarning`` until shieldkit 0.4."""

from shieldkit._moved import moved_module

__getattr__, __dir__ = moved_module(__name__, {
    name: "shieldkit.evaluation.episodes"
    for name in ("METRICS", "EpisodeLog", "table_rows", "train_agent")})
