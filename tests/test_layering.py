"""Imports run one way: no cirl_trl module imports a higher layer, and no chain of imports
leads back to where it started, counting the imports inside functions too."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "cirl_trl"

LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("shared", ("cirl_trl.errors", "cirl_trl.schema", "cirl_trl.files", "cirl_trl.checkpoints",
                "cirl_trl.guards", "cirl_trl.loggers", "cirl_trl.processes")),
    ("envs", ("cirl_trl.envs",)),
    ("transforms", ("cirl_trl.transforms",)),
    ("expert", ("cirl_trl.expert",)),
    ("data", ("cirl_trl.data",)),
    ("models", ("cirl_trl.models",)),
    ("evaluation", ("cirl_trl.evaluation",)),
    ("config", ("cirl_trl.config",)),
    ("imitation", ("cirl_trl.imitation",)),
    ("reinforcement", ("cirl_trl.reinforcement",)),
    ("modular", ("cirl_trl.modular",)),
    ("benchmark", ("cirl_trl.benchmark",)),
    ("pipeline", ("cirl_trl.pipeline",)),
    ("package", ("cirl_trl",)),  # its __init__ imports envs, to register the town env
)
"""The layers, bottom to top, each with the modules (and packages) in it. A module may import
its own layer and the layers below it."""


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _layer(module: str) -> int | None:
    """The index in LAYERS of the entry naming ``module`` or a package above it. The root
    package names only itself: a new module under it needs a layer of its own."""
    for index, (_, names) in enumerate(LAYERS):
        for name in names:
            if module == name or (name != "cirl_trl" and module.startswith(name + ".")):
                return index
    return None


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


class _Imports(ast.NodeVisitor):
    """The cirl_trl modules one module imports: ``(target, line, typing_only)`` each.

    An import runs the packages above its target first (``import a.b.c`` runs ``a`` and
    ``a.b``), so they count too, except the root package and the importer's own packages,
    which are being imported already. Imports under ``if TYPE_CHECKING:`` never run: they
    count for the layers (a lower layer does not name a higher one's types) but cannot
    make a cycle."""

    def __init__(self, module: str) -> None:
        self.module, self.is_package = module, MODULES[module].name == "__init__.py"
        self.found: list[tuple[str, int, bool]] = []
        self._typing_only = False

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):
            self._typing_only, before = True, self._typing_only
            for child in node.body:
                self.visit(child)
            self._typing_only = before
            for child in node.orelse:
                self.visit(child)
        else:
            self.generic_visit(node)

    def _add(self, target: str, line: int) -> None:
        """``target``, and the packages above it but the root and the importer's own."""
        parts, own = target.split("."), self.module.split(".")
        for k in range(2, len(parts) + 1):
            name = ".".join(parts[:k])
            if name == target or (name in MODULES and parts[:k] != own[:k]):
                self.found.append((name, line, self._typing_only))

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            if alias.name.split(".")[0] == "cirl_trl":
                self._add(alias.name, node.lineno)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = node.module or ""
        if node.level:
            package = self.module.split(".")
            package = package if self.is_package else package[:-1]
            base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
        if base.split(".")[0] != "cirl_trl":
            return
        if base != "cirl_trl":
            self._add(base, node.lineno)
        for alias in node.names:
            if f"{base}.{alias.name}" in MODULES:
                self._add(f"{base}.{alias.name}", node.lineno)


def _imports() -> dict[str, list[tuple[str, int, bool]]]:
    graph = {}
    for module, path in MODULES.items():
        visitor = _Imports(module)
        visitor.visit(ast.parse(path.read_text(), str(path)))
        graph[module] = visitor.found
    return graph


def _where(module: str, line: int) -> str:
    return f"{MODULES[module].relative_to(PACKAGE.parent)}:{line}"


def test_the_layer_map_names_every_module_and_only_modules_that_exist():
    unplaced = [m for m in MODULES if _layer(m) is None]
    assert not unplaced, f"modules in no layer of LAYERS: {unplaced}"
    stale = [name for _, names in LAYERS for name in names if name not in MODULES]
    assert not stale, f"LAYERS names modules that do not exist: {stale}"


def test_no_module_imports_a_higher_layer():
    upward = []
    for module, imports in _imports().items():
        for target, line, _ in imports:
            if target not in MODULES:
                upward.append(f"{_where(module, line)} imports {target}, which does not exist")
                continue
            mine, theirs = _layer(module), _layer(target)
            if theirs > mine:
                upward.append(f"{_where(module, line)} imports {target}: {LAYERS[mine][0]} "
                              f"may not import {LAYERS[theirs][0]}, a higher layer")
    assert not upward, "\n".join(upward)


def test_no_chain_of_imports_comes_back_to_where_it_started():
    graph = {m: [(t, line) for t, line, typing_only in imports if not typing_only]
             for m, imports in _imports().items()}
    cycles: dict[frozenset[str], str] = {}
    done: set[str] = set()

    def visit(module: str, path: list[tuple[str, int]]) -> None:
        """Walks ``module``'s imports, noting each cycle once, as the imports that make it."""
        on_path = [m for m, _ in path]
        if module in on_path:
            cycle = path[on_path.index(module):]
            cycles.setdefault(frozenset(m for m, _ in cycle), " -> ".join(
                f"{_where(m, line)} imports {t}"
                for (m, line), (t, _) in zip(cycle, [*cycle[1:], (module, 0)], strict=True)))
            return
        if module in done:
            return
        for target, line in graph.get(module, []):
            visit(target, [*path, (module, line)])
        done.add(module)

    for module in graph:
        visit(module, [])
    assert not cycles, "import cycles:\n" + "\n".join(cycles.values())
