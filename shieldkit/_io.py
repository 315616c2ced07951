"""Atomic file writes: a file is either its old content or its complete new content.

Every file shieldkit writes (saved predictors and shields, results, reports, checkpoints,
figures) goes through :func:`atomic_write`: the data is written to a temporary file in
the destination's folder and renamed over the destination, so an interrupted run never
leaves a torn file. The new file gets the permissions a plain ``open(path, "w")`` would
give (``0o666`` less the umask), not the ``0o600`` of ``tempfile.mkstemp``.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def _replacing(path: Path, mode: str) -> Iterator[IO[Any]]:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, mode, encoding=None if "b" in mode else "utf-8") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write(path: str | os.PathLike, data: str | bytes | Callable[[IO[Any]], Any]
                 ) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder + rename).

    Parameters
    ----------
    path : path-like
        Destination; missing parent folders are created.
    data : str, bytes, or callable ``(binary file) -> None``
        Text (written as UTF-8), bytes, or a function that writes into the open binary
        temporary file (for example ``numpy.savez`` or ``Figure.savefig``).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    with _replacing(path, "w" if isinstance(data, str) else "wb") as handle:
        if callable(data):
            data(handle)
        else:
            handle.write(data)
    return path


def _file_above(path: Path) -> Path | None:
    """The nearest existing ancestor of ``path`` if it is not a folder (a file or
    another non-folder), else None."""
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def check_writable_dir(path: str | os.PathLike, *, name: str = "out") -> Path:
    """Return ``path`` as a folder that exists or can be created and that accepts files.

    The folder (and its missing parents) is created, and a temporary file is written
    into it and removed.

    Raises
    ------
    InvalidInputError
        If ``path`` is an existing file or lies under one, or the folder cannot be
        created or written to. Callers check this before a long computation, not after
        it.
    """
    from shieldkit.errors import InvalidInputError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InvalidInputError(f"{name} == {str(path)!r} is an existing file, expected a "
                                f"folder (or a path where one can be created)")
    above = _file_above(path)
    if above is not None:
        raise InvalidInputError(f"{name} == {str(path)!r} lies under {str(above)!r}, which "
                                f"is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise InvalidInputError(f"{name} == {str(path)!r} cannot be written to: "
                                f"{exc.strerror or exc}") from None
    return path


def check_writable_file(path: str | os.PathLike, *, name: str = "out") -> Path:
    """Return ``path`` as a file path that :func:`atomic_write` can write.

    ``path`` must not be a folder; its folder is created if missing and must accept a
    temporary file (written and removed here), which is what :func:`atomic_write`
    needs. An existing file at ``path`` is left as it is.

    Raises
    ------
    InvalidInputError
        If ``path`` is a folder, lies under a file, or its folder cannot be created or
        written to. Callers check this before a long computation, not after it.
    """
    from shieldkit.errors import InvalidInputError

    path = Path(path)
    if path.is_dir():
        raise InvalidInputError(f"{name} == {str(path)!r} is a folder, expected a file path")
    above = _file_above(path)
    if above is not None:
        raise InvalidInputError(f"{name} == {str(path)!r} lies under {str(above)!r}, which "
                                f"is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path.parent):
            pass
    except OSError as exc:
        raise InvalidInputError(f"{name} == {str(path)!r} cannot be written to: "
                                f"{exc.strerror or exc}") from None
    return path


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays turned into Python numbers and lists, tuples
    into lists, and non-finite floats into ``None`` (NaN) or ``"inf"``/``"-inf"``, so that
    ``json.dumps(..., allow_nan=False)`` accepts it."""
    import math

    import numpy as np

    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    return obj
