"""The wheel holds the package (with its type marker) and nothing from the checkout's
tests, examples or docs. Usage: ``python .ci/check_wheel.py dist/shieldkit-*.whl``."""

from __future__ import annotations

import sys
import zipfile

REQUIRED = ("shieldkit/__init__.py", "shieldkit/py.typed", "shieldkit/cli/__init__.py",
            "shieldkit/formal/storm.py", "shieldkit/envs/cartpole/_chipmunk.py")
FORBIDDEN_PREFIXES = ("tests/", "properties/", "examples/", "docs/", ".ci/")


def main(path: str) -> int:
    names = zipfile.ZipFile(path).namelist()
    missing = [name for name in REQUIRED if name not in names]
    stray = [name for name in names if name.startswith(FORBIDDEN_PREFIXES)]
    compiled = [name for name in names if "__pycache__" in name or name.endswith(".pyc")]
    for label, bad in (("missing", missing), ("not package files", stray),
                       ("bytecode", compiled)):
        if bad:
            print(f"{path}: {label}: {bad}", file=sys.stderr)
    if missing or stray or compiled:
        return 1
    modules = sum(name.endswith(".py") for name in names)
    print(f"{path}: {len(names)} files, {modules} modules, py.typed present, no tests")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
