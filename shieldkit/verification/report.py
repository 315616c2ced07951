"""The result of checking a shield against an oracle: counts, per-state errors, JSON."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from shieldkit._io import atomic_write

REPORT_FORMAT_VERSION = 1


@dataclass
class StateResult:
    """The shield's errors in one state.

    Attributes
    ----------
    index : int
        Position of the state in the verified sequence.
    state : list or scalar
        The observation (JSON-able).
    label : str or int or None
        A caller's name for the state (for example a BOXES cell id).
    unsafe, permitted : list of bool
        The oracle's truth and the shield's mask, per action (unchecked actions too).
    risk : list of float or None
        The shield's risk per action (None for NaN: a predictor failure).
    false_permits, false_blocks : list of int
        Checked actions that are unsafe but permitted / safe but blocked.
    """

    index: int
    state: Any
    label: Any
    unsafe: list[bool]
    permitted: list[bool]
    risk: list[float | None]
    false_permits: list[int]
    false_blocks: list[int]


@dataclass
class VerificationReport:
    """Result of :func:`verify`.

    Attributes
    ----------
    n_states : int
        States verified.
    n_pairs : int
        (state, action) pairs checked.
    n_unsafe : int
        Checked pairs the oracle says are unsafe.
    false_permits, false_blocks : int
        Counts over all checked pairs.
    errors : list of StateResult
        One entry per state with at least one false permit or false block.
    shield, oracle : str
        Descriptions (reprs) of what was compared.
    metadata : dict
        Caller's context (environment, training setup, seeds, ...), JSON-able.
    predictor_failures : int
        Predictor failures the shield counted while being verified (fail-closed).
    """

    n_states: int
    n_pairs: int
    n_unsafe: int
    false_permits: int
    false_blocks: int
    errors: list[StateResult] = field(default_factory=list)
    shield: str = ""
    oracle: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)
    predictor_failures: int = 0

    @property
    def ok(self) -> bool:
        """No false permits (false blocks cost performance, not safety)."""
        return self.false_permits == 0

    @property
    def exact(self) -> bool:
        """No false permits and no false blocks: the shield equals the oracle."""
        return self.false_permits == 0 and self.false_blocks == 0

    def false_permit_pairs(self) -> list[tuple[Any, int]]:
        """Every (state, action) the shield wrongly permits."""
        return [(e.state, a) for e in self.errors for a in e.false_permits]

    def false_block_pairs(self) -> list[tuple[Any, int]]:
        """Every (state, action) the shield wrongly blocks."""
        return [(e.state, a) for e in self.errors for a in e.false_blocks]

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        return {"format": "shieldkit-verification", "format_version": REPORT_FORMAT_VERSION,
                **data, "ok": self.ok, "exact": self.exact}

    def to_json(self, indent: int | None = 2) -> str:
        """The report as a JSON string (``format``, counts, ``errors`` per state)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def write(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_json` to ``path`` atomically (temporary file + ``os.replace``);
        return the path."""
        return atomic_write(path, self.to_json() + "\n")

    def summary(self, max_listed: int = 5) -> str:
        """A few lines of text: counts, then the first offending states."""
        verdict = ("EXACT" if self.exact else "SAFE (false blocks only)" if self.ok
                   else "UNSAFE")
        lines = [f"{verdict}: {self.n_states} states, {self.n_pairs} (state, action) pairs "
                 f"checked, {self.n_unsafe} unsafe",
                 f"  false permits: {self.false_permits}   false blocks: {self.false_blocks}"
                 f"   predictor failures: {self.predictor_failures}"]
        for kind in ("false_permits", "false_blocks"):
            offending = [e for e in self.errors if getattr(e, kind)]
            for e in offending[:max_listed]:
                where = f"state {e.state!r}" + ("" if e.label is None else f" ({e.label})")
                lines.append(f"  {kind[:-1].replace('_', ' ')}: {where} actions "
                             f"{getattr(e, kind)} risk {e.risk}")
            if len(offending) > max_listed:
                lines.append(f"  ... {len(offending) - max_listed} more states with "
                             f"{kind.replace('_', ' ')}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()
