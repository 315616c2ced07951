"""Files of another format version are rejected.

A shieldkit file is an ``.npz`` archive whose ``__header__`` member is JSON with a
``format_version`` (``shieldkit/persistence.py``). For a saved shield and saved
predictors (a lookup table, an MLP), the same file with its ``format_version`` replaced
by any other JSON value -- another integer, a float, a string such as ``"1"``, ``null``,
``true``, a list -- is refused by ``load_shield`` / ``load_predictor`` with a
:class:`~shieldkit.errors.PersistenceError` that names the version; the unchanged file
loads (so the rewriting itself is sound). Only the integer ``1`` is this version: ``true``
and ``1.0`` are other values (JSON tells them apart, and shieldkit writes ``1``).

Planted defect at the end: a loader that accepts any version up to its own (``<=``
where ``==`` is meant: an older file is read as if it were current).
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

import shieldkit.persistence as persistence_module
from properties._helpers import FAILS, no_shrink_settings, plant
from shieldkit import LookupTablePredictor, MLPPredictor, Shield, load_shield
from shieldkit.envs.cliff_walking import GridFeatures
from shieldkit.errors import PersistenceError
from shieldkit.predictors import load_predictor

#: The library's own reader, kept for the planted defect (which wraps it).
READ_ARCHIVE = persistence_module.read_archive
HEADER = "__header__"  # the archive member holding the JSON header


def _members(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


def with_version(source: Path, target: Path, version: Any) -> Path:
    """A copy of the archive ``source`` whose header says ``format_version: version``."""
    members = _members(source)
    header = json.loads(members[HEADER].tobytes().decode())
    header["format_version"] = version
    members[HEADER] = np.frombuffer(json.dumps(header, sort_keys=True).encode(), np.uint8)
    named: dict[str, Any] = members  # Any: else mypy matches them against allow_pickle
    with open(target, "wb") as handle:
        np.savez(handle, **named)
    return target


#: JSON values other than the integer 1 (the current version).
other_versions = (st.integers(-3, 10).filter(lambda v: v != 1) | st.just(True)
                  | st.booleans() | st.none() | st.floats(-5.0, 5.0).filter(lambda v: v != 1)
                  | st.just(1.0) | st.text(max_size=3) | st.just("1")
                  | st.lists(st.integers(0, 2), max_size=2))


def other_versions_are_rejected(saved: dict[str, tuple[Any, Callable[[Path], Any]]],
                                versions: st.SearchStrategy[Any] = other_versions,
                                pinned: bool = True, **given_settings: Any
                                ) -> Callable[[], None]:
    """The property for ``saved``: name -> (object with ``save(path)``, its loader);
    ``pinned`` adds the explicit examples ``true``, ``1.0`` and ``0``."""
    from hypothesis import settings

    def body(version: Any) -> None:
        assert FORMAT_VERSION == 1, "update other_versions for the new format version"
        for name, (original, load) in files.items():
            changed = with_version(original, original.with_name(f"{name}-v.npz"), version)
            try:
                load(changed)
            except PersistenceError as error:
                assert "format_version" in str(error), f"{name}: {error}"
            else:
                raise AssertionError(f"{name}: a file with format_version == "
                                     f"{version!r} was loaded as version 1")

    check = settings(**given_settings)(given(version=versions)(body))
    if pinned:
        for version in (0, 1.0, True):  # an older version; a float, a bool: not 1
            check = example(version=version)(check)

    def run() -> None:
        with tempfile.TemporaryDirectory() as tmp:
            for name, (thing, load) in saved.items():
                files[name] = (thing.save(Path(tmp) / f"{name}.npz"), load)
                load(files[name][0])  # the current version loads
            check()

    files: dict[str, tuple[Path, Callable[[Path], Any]]] = {}
    return run


FORMAT_VERSION = persistence_module.FORMAT_VERSION


def _saved(cliff_table: Any, cartpole_mlp: Any) -> dict[str, tuple[Any, Callable[[Path], Any]]]:
    return {"shield": (Shield(cliff_table, features=GridFeatures(6, 4, "index")), load_shield),
            "table": (cliff_table, load_predictor), "mlp": (cartpole_mlp, load_predictor)}


def test_files_of_another_format_version_are_rejected(cliff_table: LookupTablePredictor,
                                                      cartpole_mlp: MLPPredictor) -> None:
    other_versions_are_rejected(_saved(cliff_table, cartpole_mlp))()


# --------------------------------------------------------------------------- planted
def reads_older_versions(path: Any, *args: Any, **kwargs: Any) -> Any:
    """Defect: a reader that refuses only *newer* files (``version > FORMAT_VERSION``):
    an older version is read as the current one."""
    path = Path(path)
    header = json.loads(_members(path)[HEADER].tobytes().decode())
    version = header.get("format_version")
    if isinstance(version, int | float) and version <= FORMAT_VERSION:
        with tempfile.TemporaryDirectory() as tmp:
            current = with_version(path, Path(tmp) / path.name, FORMAT_VERSION)
            return READ_ARCHIVE(current, *args, **kwargs)
    return READ_ARCHIVE(path, *args, **kwargs)


def test_catches_a_loader_that_reads_older_versions(cliff_table: LookupTablePredictor,
                                                    cartpole_mlp: MLPPredictor,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    plant(monkeypatch, READ_ARCHIVE, reads_older_versions)
    with pytest.raises(FAILS, match="was loaded as version 1"):
        # older integer versions only, which the library itself rejects (the test
        # above): what is caught here is the planted defect alone
        other_versions_are_rejected(_saved(cliff_table, cartpole_mlp), st.integers(-3, 0),
                                    pinned=False, phases=no_shrink_settings().phases)()
