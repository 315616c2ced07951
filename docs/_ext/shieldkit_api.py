"""Sphinx glue for shieldkit's API reference.

Every public object is documented once, on the page of its *home*: the public module
closest to where it is defined (``Shield`` on :mod:`shieldkit.shield`, ``EffectPredictor``
on :mod:`shieldkit.predictors`, ``oracle_shield`` on :mod:`shieldkit`). Every other public
module that exports it links to that page. A public package's page also shows the
docstrings of its *implementation modules* (``shieldkit.formal.shields``, ...: neither
listed as public, nor private, nor forwarding moved names) and documents their public
names that no public module exports. This module computes:

- ``API``: per public module, its own classes, exceptions, functions and constants, the
  names it re-exports (as the home's full name), its public submodules and its
  implementation modules; the autosummary templates (``docs/_templates/autosummary``)
  read it through ``autosummary_context``;
- ``MEMBERS``: per documented class, the public members to document: those defined in a
  shieldkit class of its MRO (inherited ones included; Gymnasium's, ``tuple``'s and
  ``Exception``'s left out);
- a ``missing-reference`` handler that resolves a reference to another public path of a
  documented object (``shieldkit.Shield``, ``shieldkit.envs.CliffWalkingEnv``,
  ``shieldkit.predictors.base.EffectPredictor``) or to a short name that names exactly
  one documented object (``Shield.decide`` in a docstring that imports ``Shield``) to its
  home. Anything else that is not documented stays unresolved, so nitpicky mode reports
  it;
- an ``autodoc-process-signature`` handler that keeps signatures parsable (a dataclass
  field's factory default, a type alias);
- an ``autodoc-process-bases`` handler that shows a private base class (``_Base``) as its
  own public bases, and an ``autodoc-process-docstring`` handler that leaves out the
  docstrings shieldkit methods would inherit from Gymnasium.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import re
from pathlib import Path
from types import ModuleType
from typing import Any

#: The public modules, in the order of the API reference (``docs/api/index.rst`` lists
#: the same; ``conf.py`` checks it). Private modules (leading underscore) and the modules
#: that only forward moved names are not documented.
PUBLIC_MODULES = (
    "shieldkit",
    "shieldkit.shield",
    "shieldkit.shield.decision",
    "shieldkit.fallback",
    "shieldkit.features",
    "shieldkit.discretize",
    "shieldkit.errors",
    "shieldkit.info",
    "shieldkit.types",
    "shieldkit.persistence",
    "shieldkit.predictors",
    "shieldkit.envs",
    "shieldkit.envs.cliff_walking",
    "shieldkit.envs.cartpole",
    "shieldkit.envs.transition_table",
    "shieldkit.envs.minigrid",
    "shieldkit.agents",
    "shieldkit.evaluation",
    "shieldkit.verification",
    "shieldkit.wrappers",
    "shieldkit.calibration",
    "shieldkit.testing",
    "shieldkit.learners",
    "shieldkit.learners.callbacks",
    "shieldkit.formal",
    "shieldkit.formal.storm",
    "shieldkit.specs",
    "shieldkit.experiments",
    "shieldkit.experiments.reproduce",
    "shieldkit.experiments.configs",
    "shieldkit.experiments.results",
    "shieldkit.experiments.cliff",
    "shieldkit.experiments.cartpole",
    "shieldkit.experiments.frozenlake",
    "shieldkit.experiments.minigrid",
    "shieldkit.experiments.specs",
)

#: A class page documents the members defined in classes of these packages (not those
#: inherited from ``gymnasium.Env``, ``tuple`` or ``Exception``).
_OWN = ("shieldkit",)
_KINDS = ("class", "exception", "function", "data")


def _module(name: str) -> ModuleType:
    return importlib.import_module(name)


def _assigned_names(module: ModuleType) -> set[str]:
    """Names bound by a module-level assignment in the module's source."""
    source = Path(inspect.getfile(module)).read_text(encoding="utf-8")
    names: set[str] = set()
    for node in ast.parse(source).body:
        targets: list[ast.expr] = []
        if isinstance(node, ast.Assign):
            targets = list(node.targets)
        elif isinstance(node, ast.AnnAssign):
            targets = [node.target]
        for target in targets:
            elements = target.elts if isinstance(target, ast.Tuple) else [target]
            names.update(e.id for e in elements if isinstance(e, ast.Name))
    return names


def _kind(obj: Any) -> str:
    if inspect.ismodule(obj):
        return "module"
    if inspect.isclass(obj):
        return "exception" if issubclass(obj, BaseException) else "class"
    if inspect.isfunction(obj):
        return "function"
    return "data"


def public_names(module: ModuleType) -> list[str]:
    """``__all__``, or else the public classes and functions defined in the module and
    the public names its own source assigns at module level."""
    if hasattr(module, "__all__"):
        return list(module.__all__)
    assigned = _assigned_names(module)
    names = []
    for name, obj in vars(module).items():
        if name.startswith("_") or inspect.ismodule(obj):
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj):
            if obj.__module__ == module.__name__:
                names.append(name)
        elif name in assigned and name != "annotations":
            names.append(name)
    return names


def is_forwarder(module: ModuleType) -> bool:
    """A module that only forwards moved names (``shieldkit._moved.moved_module``)."""
    hook = vars(module).get("__getattr__")
    return getattr(hook, "__module__", None) == "shieldkit._moved"


def implementation_modules(modname: str) -> list[str]:
    """The direct submodules of a public package that are neither public modules
    themselves, nor private, nor forwarders."""
    module = _module(modname)
    if not hasattr(module, "__path__"):
        return []
    found = []
    for info in pkgutil.iter_modules(module.__path__, modname + "."):
        short = info.name.rsplit(".", 1)[1]
        if short.startswith("_") or info.name in PUBLIC_MODULES:
            continue
        if not is_forwarder(_module(info.name)):
            found.append(info.name)
    return found


def _is_prefix(prefix: str, name: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _key(name: str, obj: Any) -> tuple[int, str]:
    """Identity of an exported object: constants (small ints, strings) are told apart by
    name as well."""
    return (id(obj), name if _kind(obj) == "data" else "")


def _exports(modname: str) -> list[tuple[str, Any]]:
    module = _module(modname)
    return [(name, getattr(module, name)) for name in public_names(module)]


def _homes(exports: dict[str, list[tuple[str, Any]]]) -> dict[tuple[int, str], str]:
    """The home of every object a public module exports: for classes and functions the
    longest public module name that prefixes the object's own module (else the first
    public module exporting it); for constants the public module whose source assigns
    them (else the deepest exporting one)."""
    places: dict[tuple[int, str], list[tuple[str, str]]] = {}
    for modname, items in exports.items():
        for name, obj in items:
            places.setdefault(_key(name, obj), []).append((modname, name))
    home: dict[tuple[int, str], str] = {}
    for items in exports.values():
        for name, obj in items:
            key = _key(name, obj)
            kind = _kind(obj)
            if key in home or kind == "module":
                continue
            where = places[key]
            if kind == "data":
                defining = [(m, n) for m, n in where if n in _assigned_names(_module(m))]
                best = (defining or sorted(where, key=lambda p: -len(p[0])))[0]
            else:
                own = [(m, n) for m, n in where if _is_prefix(m, obj.__module__)]
                best = max(own, key=lambda p: len(p[0])) if own else where[0]
            home[key] = f"{best[0]}.{best[1]}"
    return home


def _build() -> tuple[dict[str, dict[str, Any]], dict[str, str], dict[int, str]]:
    exports = {modname: _exports(modname) for modname in PUBLIC_MODULES}
    home = _homes(exports)
    aliases: dict[str, str] = {}

    def note_real_name(obj: Any, target: str) -> None:
        if _kind(obj) in ("class", "exception", "function"):
            real = f"{obj.__module__}.{obj.__qualname__}"
            if real != target:
                aliases.setdefault(real, target)

    api: dict[str, dict[str, Any]] = {}
    for modname, items in exports.items():
        entry: dict[str, Any] = {kind: [] for kind in _KINDS}
        entry.update(reexported=[], submodules=[], implementation=[])
        for name, obj in items:
            kind = _kind(obj)
            if kind == "module":
                entry["submodules"].append(obj.__name__)
                continue
            fullname, target = f"{modname}.{name}", home[_key(name, obj)]
            if target == fullname:
                entry[kind].append(name)
            else:
                entry["reexported"].append(target)
                aliases[fullname] = target
            note_real_name(obj, target)
        for sub in PUBLIC_MODULES:
            if ("." in sub and sub.rsplit(".", 1)[0] == modname
                    and sub not in entry["submodules"]):
                entry["submodules"].append(sub)
        api[modname] = entry

    # Implementation modules: their docstrings, and their public names that no public
    # module exports (documented there, full names).
    documented = {f"{m}.{n}" for m, e in api.items() for kind in _KINDS for n in e[kind]}
    for modname, entry in api.items():
        for sub in implementation_modules(modname):
            part: dict[str, Any] = {kind: [] for kind in _KINDS}
            part.update(name=sub, noindex=sub in documented)
            for name, obj in _exports(sub):
                key, kind = _key(name, obj), _kind(obj)
                if key in home or kind == "module":
                    continue
                home[key] = f"{sub}.{name}"
                part[kind].append(f"{sub}.{name}")
                note_real_name(obj, home[key])
            entry["implementation"].append(part)
    by_id = {key[0]: target for key, target in home.items() if not key[1]}
    return api, aliases, by_id


def _class_members(cls: type) -> list[str]:
    """Public members of ``cls`` defined in shieldkit classes of its MRO: methods,
    properties, and attributes with a ``#:`` comment (dataclass and named-tuple fields are
    described in the class docstring)."""
    from sphinx.pycode import ModuleAnalyzer

    members = []
    for name in sorted(dir(cls)):
        if name.startswith("_"):
            continue
        owner = next((c for c in cls.__mro__ if name in vars(c)), None)
        if owner is None or not owner.__module__.startswith(_OWN):
            continue
        raw = vars(owner)[name]
        if isinstance(raw, staticmethod | classmethod | property) or inspect.isfunction(raw):
            members.append(name)
            continue
        try:
            docs = ModuleAnalyzer.for_module(owner.__module__).find_attr_docs()
        except Exception:  # pragma: no cover - no source
            docs = {}
        if (owner.__qualname__, name) in docs:
            members.append(name)
    return members


API, ALIASES, _HOME = _build()

#: Short name -> the homes of the documented objects of that name.
SHORT: dict[str, list[str]] = {}
#: Documented class -> its members to document.
MEMBERS: dict[str, list[str]] = {}


def _note(fullname: str, kind: str) -> None:
    SHORT.setdefault(fullname.rsplit(".", 1)[1], []).append(fullname)
    if kind in ("class", "exception"):
        modname, name = fullname.rsplit(".", 1)
        MEMBERS[fullname] = _class_members(getattr(_module(modname), name))


for _modname, _entry in API.items():
    for _kind_name in _KINDS:
        for _name in _entry[_kind_name]:
            _note(f"{_modname}.{_name}", _kind_name)
        for _part in _entry["implementation"]:
            for _fullname in _part[_kind_name]:
                _note(_fullname, _kind_name)


def _alias(target: str) -> str | None:
    """The home of a public path (or of a member under one)."""
    parts = target.split(".")
    for i in range(len(parts), 0, -1):
        prefix = ".".join(parts[:i])
        if prefix in ALIASES:
            return ".".join([ALIASES[prefix], *parts[i:]])
    return None


def _short(target: str) -> str | None:
    """The home of a short name (``Shield``, ``Shield.decide``, ``load_predictor``) whose
    first part names exactly one documented object."""
    first, _, rest = target.partition(".")
    homes = SHORT.get(first, [])
    if len(homes) != 1:
        return None
    return f"{homes[0]}.{rest}" if rest else homes[0]


def bind_type_checking_names() -> None:
    """Run every shieldkit module's ``if TYPE_CHECKING:`` imports in its namespace.

    Annotations that name ``Figure``, ``FiniteMDP``, ... (imported only for type
    checking, to keep imports light or acyclic) then evaluate to the real objects, so
    autodoc links them like any other. Only for the documentation build: the names are
    not part of any module's API (``public_names`` keeps classes defined elsewhere out).
    An import that fails (an optional dependency that is not installed) is skipped; its
    annotations stay as written.
    """
    import shieldkit

    root = Path(shieldkit.__file__).parent
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        modname = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        blocks = [node.body for node in tree.body if isinstance(node, ast.If)
                  and "TYPE_CHECKING" in ast.unparse(node.test)]
        if not blocks:
            continue
        try:
            namespace = vars(importlib.import_module(modname))
        except ImportError:
            continue
        for stmt in (stmt for body in blocks for stmt in body):
            if not isinstance(stmt, (ast.Import, ast.ImportFrom)):
                continue
            code = compile(ast.Module(body=[stmt], type_ignores=[]), str(path), "exec")
            try:
                exec(code, namespace)
            except ImportError:
                continue


def _is_private(target: str) -> bool:
    return target.startswith("shieldkit.") and any(
        part.startswith("_") for part in target.split("."))


def _in_signature(node: Any) -> bool:
    from sphinx import addnodes

    parent = node.parent
    while parent is not None:
        if isinstance(parent, addnodes.desc_signature):
            return True
        parent = parent.parent
    return False


def resolve_alias(app: Any, env: Any, node: Any, contnode: Any) -> Any:
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    new_target = _alias(target) or _short(target)
    if new_target is None and _is_private(target) and _in_signature(node):
        return contnode  # a private class in an annotation: text, not a link
    if new_target is None or new_target == target:
        return None
    domain = env.domains.python_domain
    return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"],
                               new_target, node, contnode)


def _public_bases(base: Any) -> list[Any]:
    if (inspect.isclass(base) and base.__module__.startswith(_OWN)
            and base.__name__.startswith("_")):
        return [b for parent in base.__bases__ for b in _public_bases(parent)]
    return [base]


def public_bases(app: Any, name: str, obj: Any, options: Any, bases: list[Any]) -> None:
    """``Bases:`` shows a private base class as its public bases."""
    bases[:] = [b for base in bases for b in _public_bases(base)]


def _doc_owner(cls: type, name: str) -> type | None:
    """The first class of ``cls``'s MRO that gives member ``name`` a docstring."""
    for klass in cls.__mro__:
        raw = vars(klass).get(name)
        if raw is None:
            continue
        raw = getattr(raw, "__func__", raw)
        if getattr(raw, "__doc__", None):
            return klass
    return None


def drop_foreign_docstrings(app: Any, what: str, name: str, obj: Any, options: Any,
                            lines: list[str]) -> None:
    """A shieldkit method without a docstring of its own would show the docstring it
    inherits; one from Gymnasium (``Env.step``, ``Wrapper.reset``) is about another class
    and refers to names not documented here, so it is left out."""
    if what not in ("method", "attribute", "property") or not name.startswith("shieldkit"):
        return
    owner_path, _, member = name.rpartition(".")
    modname, _, clsname = owner_path.rpartition(".")
    try:
        cls = getattr(_module(modname), clsname)
    except (ImportError, AttributeError):
        return
    if not inspect.isclass(cls):
        return
    owner = _doc_owner(cls, member)
    if owner is not None and not owner.__module__.startswith(_OWN):
        lines[:] = []


_HEADING = re.compile(r"^(\s*)## (.+?)\s*$")
_MD_CODE = re.compile(r"(?<![`:\w])`([^`]+)`(?![`_\w])")


def _table(rows: list[str], indent: str) -> list[str]:
    """A Markdown pipe table as a reST list-table."""
    cells = [[c.strip() for c in row.strip().strip("|").split("|")] for row in rows
             if not re.fullmatch(r"\s*\|[\s|:-]+\|\s*", row)]
    out = [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
    for row in cells:
        out += [f"{indent}   * - {row[0]}", *(f"{indent}     - {c}" for c in row[1:])]
    return [*out, ""]


def gymnasium_docstrings(app: Any, what: str, name: str, obj: Any, options: Any,
                         lines: list[str]) -> None:
    """Environment classes document themselves as Gymnasium's own do, in Markdown
    (``## Action Space`` headings, pipe tables, `code`): turned into reST here (rubrics,
    list tables, literals) so that the source keeps Gymnasium's convention."""
    if what != "class" or not any(_HEADING.match(line) for line in lines):
        return
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        heading = _HEADING.match(line)
        if heading:
            if heading.group(2) != "Description":
                out += [f"{heading.group(1)}.. rubric:: {heading.group(2)}", ""]
            i += 1
            while i < len(lines) and not lines[i].strip():
                i += 1
            continue
        if line.lstrip().startswith("|"):
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(lines[i])
                i += 1
            out += _table(rows, line[: len(line) - len(line.lstrip())])
            continue
        out.append(_MD_CODE.sub(r"``\1``", line))
        i += 1
    while out and not out[0].strip():
        out.pop(0)
    lines[:] = out


def parsable_signatures(app: Any, what: str, name: str, obj: Any, options: Any,
                        signature: str | None, return_annotation: str | None,
                        ) -> tuple[str | None, str | None] | None:
    """Signatures Sphinx can parse.

    - A dataclass field's ``default_factory`` default is shown as ``...``: ``inspect``
      writes it ``<factory>``, which is not Python, and Sphinx then splits the signature
      at every comma (``tuple[int`` | ``int]``), breaking the annotations' links.
    - A constant (a type alias such as ``Dataset = tuple[...]``) has no signature:
      numpydoc would otherwise offer the aliased class's (``tuple(iterable=(), /)``),
      which Sphinx cannot place on a constant. ``(None, None)`` is an answer (numpydoc is
      not asked) that changes nothing.
    """
    if what == "data" and signature is None:
        return None, None
    if signature is None or "<factory>" not in signature:
        return None
    return signature.replace("<factory>", "..."), return_annotation


def setup(app: Any) -> dict[str, Any]:
    app.connect("autodoc-process-signature", parsable_signatures, priority=400)
    app.connect("missing-reference", resolve_alias)
    app.connect("autodoc-process-bases", public_bases)
    app.connect("autodoc-process-docstring", drop_foreign_docstrings, priority=400)
    app.connect("autodoc-process-docstring", gymnasium_docstrings, priority=400)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
