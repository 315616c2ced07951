"""Saving shieldkit objects as data: arrays plus a JSON header, never pickles.

The one home of the file format and of describing objects as data:

**Archives** (:func:`write_archive`, :func:`read_archive`). A file is a NumPy ``.npz``
archive (a zip with a CRC per member, so truncation and corruption are detected) holding
the arrays of the object and one member ``__header__``: UTF-8 JSON bytes with the format
name and version, the kind of object, the backend and its parameters, and the shape and
dtype of every array. Loading uses ``allow_pickle=False`` and checks every array against
the header.

**Components as data** (:func:`describe`, :func:`rebuild`, :func:`params_config`,
:func:`params_from_config`). An object that can be saved implements ``to_config() ->
dict`` (JSON-able keyword arguments) and ``from_config(config)``; it is stored as its
import path plus that dict. Loading imports the class by path and checks that it derives
from the expected base, so a file can only rebuild the kind of object it claims to hold.

What a file of each kind holds is its owner's: a predictor's header and arrays are
:meth:`~shieldkit.predictors.EffectPredictor.to_header` and ``from_header`` (they
restore the predictor's known-unsafe pairs, a class of :mod:`shieldkit.predictors`,
which sits above this module), a shield's are written by ``Shield.save``.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
import zipfile
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.lib.npyio import NpzFile

from shieldkit._io import atomic_write
from shieldkit.errors import PersistenceError

T = TypeVar("T")

FORMAT_NAME = "shieldkit"
FORMAT_VERSION = 1
_HEADER_KEY = "__header__"
#: What writes each kind of file, for messages.
_WRITERS = {"predictor": "EffectPredictor.save", "shield": "Shield.save"}


def write_archive(path: str | os.PathLike, header: dict[str, Any],
                  arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` and ``header`` to ``path`` atomically (temporary file + rename).

    Parameters
    ----------
    path : path-like
        Destination; ``.npz`` is not appended.
    header : dict
        JSON-serialisable description of the object (the format fields are added here).
    arrays : dict of str to ndarray
        Named arrays; names must not start with ``__``.
    """
    path = Path(path)
    for name, array in arrays.items():
        if not isinstance(array, np.ndarray) or array.dtype.hasobject:
            raise PersistenceError(f"array {name!r} is not a plain numeric ndarray; shieldkit "
                                   f"saves data only, never pickles")
    full_header = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, **header,
                   "arrays": {name: {"shape": list(a.shape), "dtype": a.dtype.str}
                              for name, a in arrays.items()}}
    header_bytes = np.frombuffer(json.dumps(full_header, sort_keys=True).encode(), np.uint8)
    # Any: otherwise mypy matches a dict of arrays unpacked into savez against allow_pickle.
    head: dict[str, Any] = {_HEADER_KEY: header_bytes}
    named: dict[str, Any] = arrays
    atomic_write(path, lambda handle: np.savez(handle, **head, **named))
    return path


def read_archive(path: str | os.PathLike, *, kind: str) -> tuple[dict[str, Any],
                                                                  dict[str, np.ndarray]]:
    """Read a file written by :func:`write_archive` and check it against its header.

    Parameters
    ----------
    path : path-like
    kind : str
        The expected ``header["kind"]`` (``"predictor"`` or ``"shield"``).

    Returns
    -------
    header : dict
    arrays : dict of str to ndarray

    Raises
    ------
    PersistenceError
        If the path is a directory or missing, or the file is truncated, corrupted, not a
        shieldkit file, of another format version or kind, or an array's shape or dtype
        differs from the header. Every file handle is closed before it is raised.
    """
    path = Path(path)
    writer = _WRITERS.get(kind, "shieldkit")
    if path.is_dir():
        raise PersistenceError(f"path == {str(path)!r} is a directory, expected a file "
                               f"saved by {writer}")
    if not path.is_file():
        raise PersistenceError(f"path == {str(path)!r}: no such file (expected a file "
                               f"saved by {writer})")
    try:
        # The handle is ours, so it is closed whatever np.load or the zip reader raise
        # (np.load(path) leaks its own handle when the zip directory is unreadable).
        with open(path, "rb") as handle:
            loaded = np.load(handle, allow_pickle=False)
            if not isinstance(loaded, NpzFile):  # a bare .npy array: not an archive
                raise ValueError(f"it holds a single {type(loaded).__name__}, not an .npz "
                                 f"archive")
            with loaded as archive:
                members = {name: archive[name] for name in archive.files}
    # zipfile raises NotImplementedError or RuntimeError when a corrupted byte changes
    # a member's compression method or flags.
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError,
            NotImplementedError, RuntimeError) as exc:
        # numpy reads a file that is no archive at all as pickled data and suggests
        # allow_pickle=True, advice a file of unknown origin must not come with
        reason = ("it is not an .npz archive" if "allow_pickle" in str(exc) else str(exc))
        raise PersistenceError(
            f"{str(path)!r} is not a readable shieldkit file (truncated or corrupted?): "
            f"{reason}") from None
    if _HEADER_KEY not in members:
        raise PersistenceError(f"{str(path)!r} has no shieldkit header")
    try:
        header = json.loads(members.pop(_HEADER_KEY).tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PersistenceError(f"{str(path)!r} has a corrupted header: {exc}") from None
    if not isinstance(header, dict):
        raise PersistenceError(f"{str(path)!r} has a corrupted header: a JSON "
                               f"{type(header).__name__}, expected an object")
    if header.get("format") != FORMAT_NAME:
        raise PersistenceError(f"{str(path)!r} is not a shieldkit file "
                               f"(format == {header.get('format')!r})")
    version = header.get("format_version")
    if type(version) is not int or version != FORMAT_VERSION:  # not 1.0, not True
        raise PersistenceError(
            f"{str(path)!r} has format_version == {header.get('format_version')!r}; this "
            f"shieldkit reads version {FORMAT_VERSION}"
        )
    if header.get("kind") != kind:
        raise PersistenceError(f"{str(path)!r} holds a {header.get('kind')!r}, "
                               f"expected a {kind!r}")
    expected = header.get("arrays", {})
    if set(expected) != set(members):
        raise PersistenceError(f"{str(path)!r}: arrays {sorted(members)} do not match the "
                               f"header's {sorted(expected)}")
    for name, spec in expected.items():
        array = members[name]
        if not isinstance(spec, dict) or not {"shape", "dtype"} <= spec.keys():
            raise PersistenceError(f"{str(path)!r} has a corrupted header: array {name!r} "
                                   f"is described as {spec!r}")
        if list(array.shape) != spec["shape"] or array.dtype.str != spec["dtype"]:
            raise PersistenceError(
                f"{str(path)!r}: array {name!r} has shape {array.shape} and dtype "
                f"{array.dtype.str}, the header says {tuple(spec['shape'])} and {spec['dtype']}"
            )
    return header, members



# --------------------------------------------------------------------------- components
def describe(obj: object, *, what: str) -> dict[str, Any]:
    """Return ``{"class": "module:QualName", "config": obj.to_config()}``.

    Parameters
    ----------
    obj : object
        Has ``to_config()`` returning JSON-able keyword arguments of its class.
    what : str
        Its name in messages (``"fallback"``, ``"features"``, a parameter's name).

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
    """Rebuild an object written by :func:`describe`, checking it subclasses ``base``.

    Raises
    ------
    PersistenceError
        The class cannot be found (a module that is neither shieldkit's nor already
        imported is never imported), or is not a ``base`` with ``from_config``.
    """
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


def params_config(obj: Any) -> dict[str, Any]:
    """An object's constructor parameters (``obj.get_params(deep=False)``, scikit-learn's
    protocol) as JSON data: plain values as they are, components (discretisers, models)
    as ``{"__component__": describe(value)}``."""
    config = {}
    for name, value in obj.get_params(deep=False).items():
        if value is None or isinstance(value, bool | int | float | str | list | dict):
            config[name] = value
        else:
            config[name] = {"__component__": describe(value, what=name)}
    return config


def params_from_config(config: dict[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`params_config`: keyword arguments, components rebuilt."""
    params = {}
    for name, value in config.items():
        if isinstance(value, dict) and "__component__" in value:
            value = rebuild(value["__component__"], base=object, what=name)
        params[name] = value
    return params


__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "describe", "params_config",
           "params_from_config", "read_archive", "rebuild", "write_archive"]
