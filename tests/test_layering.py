"""The package's layers point one way, and its modules import each other without cycles.

Every ``import`` statement in ``shieldkit/`` is read from the source (module level and
inside functions alike) and resolved to the module file it loads. A module may import:

- anything in a lower layer;
- modules of its own group (one package, or the few modules that make up the shield);

and nothing else: no upward import, no import of a sibling group in the same layer
(``envs`` does not import ``predictors``; ``verification`` does not import
``evaluation``). The import graph between files has no cycle. The package's
``__init__``, ``__main__`` and the modules that only forward moved names are the
facade on top. The planted-defect tests at the end show that the checks bite.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "shieldkit"

#: Lowest first; each layer is a list of groups, each group a set of top-level names.
LAYERS: list[list[set[str]]] = [
    [{"errors"}],
    [{"_validation"}, {"_seeding"}, {"_io"}, {"_threads"}, {"_moved"},
     {"_lazy"}, {"types"}, {"info"}],
    [{"features"}, {"discretize"}, {"fallback"}, {"persistence", "_config"}],
    [{"predictors"}, {"envs"}, {"agents"}],
    [{"shield", "oracle_shields"}],
    [{"evaluation"}, {"verification"}, {"wrappers"}, {"formal"}],
    [{"specs"}],
    [{"learners"}],
    [{"calibration"}, {"testing"}, {"datasets"}],
    [{"experiments"}],
    [{"cli"}],
]
#: Modules that forward moved names (they import only ``_moved``) and the entry points.
FACADE = {"__init__", "__main__", "compare", "sweep", "verify", "decision"}
#: Forwarding modules inside packages: (path relative to the package).
FORWARDERS = {"envs/toy_text.py", "experiments/collect.py", "experiments/training.py",
              "experiments/figures.py"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _files() -> dict[str, Path]:
    return {module_name(p): p for p in PACKAGE.rglob("*.py")}


def _resolve(target: str, modules: dict[str, Path]) -> str | None:
    """The shieldkit module a dotted name loads (the longest prefix that is a module)."""
    parts = target.split(".")
    while parts:
        name = ".".join(parts)
        if name in modules:
            return name
        parts.pop()
    return None


def _runtime_nodes(tree: ast.AST):
    """Every node but those under ``if TYPE_CHECKING:`` (annotations only, never run)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if (isinstance(child, ast.If) and isinstance(child.test, ast.Name)
                    and child.test.id == "TYPE_CHECKING"):
                stack.extend(child.orelse)
                continue
            stack.append(child)


def imports_of(path: Path, modules: dict[str, Path], name: str | None = None) -> set[str]:
    """The shieldkit modules one file imports, anywhere in it (``name``: the file's own
    module name, default from its path); imports for type checking only are not run and
    do not count."""
    name = module_name(path) if name is None else name
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in _runtime_nodes(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            targets = [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        for target in targets:
            if target.split(".")[0] != "shieldkit":
                continue
            resolved = _resolve(target, modules)
            if resolved is not None and resolved != name:
                found.add(resolved)
    return found


def _position(module: str) -> tuple[int, int] | None:
    """(layer, group) of a module, None for the facade."""
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else "__init__"
    if top in FACADE and len(parts) <= 2:
        return None
    for layer, groups in enumerate(LAYERS):
        for group, names in enumerate(groups):
            if top in names:
                return layer, group
    raise AssertionError(f"{module} is in no layer: add its package to LAYERS")


def violations(graph: dict[str, set[str]], forwarders: set[str] = frozenset()) -> list[str]:
    """Upward and sideways imports in an import graph ``module -> imported modules``."""
    problems = []
    for module, targets in sorted(graph.items()):
        here = _position(module)
        if here is None or module in forwarders:
            continue
        for target in sorted(targets):
            there = _position(target)
            if there is None:
                problems.append(f"{module} imports the facade {target}")
            elif there[0] > here[0]:
                problems.append(f"{module} (layer {here[0]}) imports {target} "
                                f"(layer {there[0]}): upward")
            elif there[0] == here[0] and there[1] != here[1]:
                problems.append(f"{module} imports its sibling {target} (layer {here[0]})")
    return problems


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def package_graph() -> dict[str, set[str]]:
    modules = _files()
    return {name: imports_of(path, modules) for name, path in modules.items()}


def _forwarders() -> set[str]:
    return {module_name(PACKAGE / rel) for rel in FORWARDERS}


# --------------------------------------------------------------------------- the checks
def test_layers_point_one_way():
    problems = violations(package_graph(), _forwarders())
    assert not problems, "\n".join(problems)


def test_no_import_cycles():
    found = cycles(package_graph())
    assert not found, f"import cycles: {found}"


def test_forwarders_only_forward():
    graph = package_graph()
    for module in sorted(_forwarders() | {f"shieldkit.{m}" for m in ("compare", "sweep",
                                                                     "verify")}):
        assert graph[module] <= {"shieldkit._moved"}, (module, graph[module])


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(
    p.relative_to(PACKAGE)))
def test_modules_stay_under_500_lines(path):
    assert len(path.read_text(encoding="utf-8").splitlines()) < 500


# --------------------------------------------------------------------------- they bite
def test_an_upward_function_level_import_is_caught(tmp_path):
    """A function-level import of the evaluation layer from a predictor is found."""
    source = tmp_path / "bad.py"
    source.write_text("def f():\n    from shieldkit.evaluation.compare import compare\n")
    modules = _files()
    found = imports_of(source, modules, "shieldkit.predictors.bad")
    assert found == {"shieldkit.evaluation.compare"}
    graph = {"shieldkit.predictors.bad": found}
    assert violations(graph) == ["shieldkit.predictors.bad (layer 3) imports "
                                 "shieldkit.evaluation.compare (layer 5): upward"]


def test_learners_sit_between_evaluation_and_the_tools():
    """SB3 adapters use wrappers and evaluation's learner contract (below them, with the
    specifications in between); the tools above (calibration, testing, datasets) may use
    them."""
    assert _position("shieldkit.learners.sb3")[0] == _position("shieldkit.wrappers.single")[0] + 2
    assert _position("shieldkit.learners.sb3")[0] == _position("shieldkit.testing")[0] - 1
    assert violations({"shieldkit.wrappers.single": {"shieldkit.learners.sb3"}}) == [
        "shieldkit.wrappers.single (layer 5) imports shieldkit.learners.sb3 (layer 7): upward"]


def test_type_checking_imports_do_not_count(tmp_path):
    source = tmp_path / "typed.py"
    source.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                      "    from shieldkit.cli import main\nelse:\n"
                      "    from shieldkit.errors import ShieldkitError\n")
    assert imports_of(source, _files(), "shieldkit.errors_user") == {"shieldkit.errors"}


def test_a_sibling_import_is_caught():
    graph = {"shieldkit.envs.cliff_walking": {"shieldkit.predictors.base"}}
    assert violations(graph) == ["shieldkit.envs.cliff_walking imports its sibling "
                                 "shieldkit.predictors.base (layer 3)"]


def test_a_cycle_is_caught():
    graph = {"shieldkit.evaluation.compare": {"shieldkit.evaluation.figures"},
             "shieldkit.evaluation.figures": {"shieldkit.evaluation.compare"},
             "shieldkit.errors": set()}
    assert cycles(graph) == [["shieldkit.evaluation.compare", "shieldkit.evaluation.figures"]]
