"""Saving predictors and shields as data: arrays plus a JSON header, never pickles.

A file is a NumPy ``.npz`` archive (a zip with a CRC per member, so truncation and
corruption are detected) holding the arrays of the object and one member ``__header__``:
UTF-8 JSON bytes with the format name and version, the kind of object, the backend and
its parameters, and the shape and dtype of every array. Loading uses
``allow_pickle=False`` and checks every array against the header.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib.npyio import NpzFile

from shieldkit._io import atomic_write
from shieldkit.errors import PersistenceError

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
