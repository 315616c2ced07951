"""Names that moved keep working at their old path, with a warning that says where to.

The deprecation policy (docs/deprecation.md): a name that moves keeps working at its old
path for two minor releases (moved in 0.2, still importable in 0.3, gone in 0.4). Each
access through the old path emits a ``DeprecationWarning`` naming the new one, raised
at the caller's line. Modules that only forward moved names are built with
:func:`moved_module`, as Gymnasium resolves renamed wrappers through a module-level
``__getattr__``.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from typing import Any

#: The release in which the forwarded names will be removed.
REMOVED_IN = "0.4"


def moved_module(old_module: str, table: dict[str, str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for a module whose names moved.

    Parameters
    ----------
    old_module : str
        The old module's ``__name__``.
    table : dict
        ``name -> new module`` (the name is the same there).
    """

    def __getattr__(name: str) -> Any:
        new_module = table.get(name)
        if new_module is None:
            raise AttributeError(f"module {old_module!r} has no attribute {name!r}")
        warnings.warn(f"{old_module}.{name} moved to {new_module}.{name}; the old path "
                      f"will be removed in shieldkit {REMOVED_IN}", DeprecationWarning,
                      stacklevel=2)
        return getattr(importlib.import_module(new_module), name)

    def __dir__() -> list[str]:
        return sorted(table)

    return __getattr__, __dir__
