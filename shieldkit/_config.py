"""Describing library objects as JSON data so that they can be saved without pickle.

An object that can be saved implements ``to_config() -> dict`` (JSON-able keyword
arguments) and ``from_config(config)``; it is stored as its import path plus that dict.
Loading imports the class by path and checks that it derives from the expected base, so a
file can only rebuild the kind of object it claims to hold.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any, TypeVar

from shieldkit.errors import PersistenceError

T = TypeVar("T")


def describe(obj: object, *, what: str) -> dict[str, Any]:
    """Return ``{"class": "module:QualName", "config": obj.to_config()}``.

    Raises
    ------
    PersistenceError
        If ``obj`` has no ``to_config`` (for example a lambda or a user callable).
    """
    to_config = getattr(obj, "to_config", None)
    if to_config is None:
        raise PersistenceError(
            f"{what} == {obj!r} cannot be saved as data: it has no to_config(). Give it "
            f"to_config()/from_config() or pass it again after loading."
        )
    cls = type(obj)
    return {"class": f"{cls.__module__}:{cls.__qualname__}", "config": to_config()}


def rebuild(description: dict[str, Any], *, base: type[T], what: str) -> T:
    """Rebuild an object written by :func:`describe`, checking it subclasses ``base``."""
    try:
        module_name, qualname = description["class"].split(":")
        # A file may only name shieldkit's own modules or modules the program has already
        # imported (a user's backend): loading never runs the code of a module it names.
        if module_name.split(".")[0] != "shieldkit" and module_name not in sys.modules:
            raise ImportError(f"module {module_name!r} is not shieldkit's and is not "
                              f"imported; import it before loading")
        obj: Any = importlib.import_module(module_name)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (KeyError, ValueError, ImportError, AttributeError) as exc:
        raise PersistenceError(f"cannot rebuild {what} from {description!r}: {exc}") from None
    if not (isinstance(obj, type) and issubclass(obj, base) and hasattr(obj, "from_config")):
        raise PersistenceError(f"{what}: {description['class']!r} is not a {base.__name__} "
                               f"with from_config()")
    return obj.from_config(description.get("config", {}))  # type: ignore[attr-defined]
