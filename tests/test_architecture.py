"""The package's layers (docs/ARCHITECTURE.md, "Layers"): imports run one way, and no import
makes a circle.

The order is read from the document itself, so the two cannot disagree: the first code block
after the heading ``## Layers`` lists the layers from the top down, one line each, a line
starting with its folders (``log/``) and top-level modules (``errors.py``). A module may import
its own layer and the layers below it, never one above, nor another of its own line. Every
import that runs counts, at module level or inside a function (a lazy import is still a
dependency); an import under ``if TYPE_CHECKING:`` never runs and names a type for an
annotation only, so it is left out. ``formcli/__init__.py`` (the package's face, which every
module's import runs first) and ``formcli/_moved.py`` (the old names, served by importing the
new modules by name) are outside the layers.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from paths import ROOT

PACKAGE = ROOT / "formcli"
SOLVERS = ROOT / "solvers"  # installed as formcli.solvers
OUTSIDE = {"formcli", "formcli._moved"}


def _module_files() -> dict[str, Path]:
    """Dotted name -> file of every module of formcli (its solvers included)."""
    files = {}
    for top, name in ((PACKAGE, "formcli"), (SOLVERS, "formcli.solvers")):
        for path in sorted(top.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            parts = [*path.relative_to(top).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            files[".".join([name, *parts])] = path
    return files


def _imports(name: str, path: Path, modules: set[str]) -> list[tuple[str, bool, int]]:
    """``(module imported, at module level?, line)`` of every import of ``path`` that runs,
    resolved to a module of formcli (``from formcli.x import y``: ``formcli.x.y`` when that
    is a module, else ``formcli.x``)."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = []

    def visit(node: ast.AST, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                for other in child.orelse:
                    visit(other, top)
                continue
            if isinstance(child, ast.Import):
                targets = [alias.name for alias in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join([*parts, *([base] if base else [])])
                targets = [
                    f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                    for alias in child.names
                ]
            else:
                inner = not isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
                visit(child, top and inner)
                continue
            for target in targets:
                while target not in modules and "." in target:
                    target = target.rsplit(".", 1)[0]
                if target in modules and target != name:
                    found.append((target, top, child.lineno))

    visit(ast.parse(path.read_text()), True)
    return found


def _layers() -> list[list[str]]:
    """The layers of docs/ARCHITECTURE.md from the top down: each a list of folders
    (``log/``) and top-level modules (``errors.py``)."""
    text = (ROOT / "docs" / "ARCHITECTURE.md").read_text()
    block = re.search(r"^## Layers\n.*?^```text\n(.*?)^```", text, re.DOTALL | re.MULTILINE)
    assert block, "docs/ARCHITECTURE.md has no '## Layers' section with a text block"
    layers = []
    for line in block.group(1).splitlines():
        names = re.match(r"((?:[\w]+(?:/|\.py)\s+)+)", line + " ")
        if names:
            layers.append(names.group(1).split())
    return layers


def _layer_of(name: str) -> str:
    """The folder (``log/``) or top-level module (``errors.py``) that holds ``name``."""
    parts = name.split(".")
    if len(parts) == 2 and (PACKAGE / f"{parts[1]}.py").is_file():
        return f"{parts[1]}.py"
    return f"{parts[1]}/"


def test_every_folder_and_top_level_module_is_in_a_layer():
    listed = [entry for layer in _layers() for entry in layer]
    assert len(listed) == len(set(listed)), f"listed twice: {listed}"
    present = {_layer_of(name) for name in _module_files() if name not in OUTSIDE}
    assert present == set(listed), (
        f"not in docs/ARCHITECTURE.md's layers: {sorted(present - set(listed))}; "
        f"listed but absent: {sorted(set(listed) - present)}"
    )


def test_imports_run_down_the_layers():
    rank = {entry: (depth, entry) for depth, layer in enumerate(_layers()) for entry in layer}
    files = _module_files()
    wrong = []
    for name, path in files.items():
        if name in OUTSIDE:
            continue
        depth, entry = rank[_layer_of(name)]
        for target, _, line in _imports(name, path, set(files)):
            if target in OUTSIDE:
                continue
            target_depth, target_entry = rank[_layer_of(target)]
            # a lower layer is further down the list: its depth is larger
            if target_depth < depth or (target_depth == depth and target_entry != entry):
                wrong.append(f"{path.relative_to(ROOT)}:{line}: {name} imports {target}")
    assert not wrong, "imports up the layers (or across one):\n" + "\n".join(wrong)


def _circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected group of more than one node (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups = []

    def connect(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for other in edges.get(node, ()):
            if other not in index:
                connect(other)
                low[node] = min(low[node], low[other])
            elif other in stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            group = []
            while True:
                other = stack.pop()
                group.append(other)
                if other == node:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for node in sorted(edges):
        if node not in index:
            connect(node)
    return groups


def test_no_import_circle():
    """No circle of modules, counting every import that runs (module level and lazy)."""
    files = _module_files()
    edges = {
        name: {target for target, _, _ in _imports(name, path, set(files))} - OUTSIDE
        for name, path in files.items()
        if name not in OUTSIDE
    }
    assert not _circles(edges), _circles(edges)


def test_the_walk_sees_lazy_imports_and_skips_type_checking_ones():
    """The test's own walk, on a sample: an import inside a function counts, one under
    ``if TYPE_CHECKING:`` does not (else the tests above could pass by seeing nothing)."""
    sample = PACKAGE / "cli" / "main.py"
    found = {
        (target, top)
        for target, top, _ in _imports("formcli.cli.main", sample, set(_module_files()))
    }
    assert ("formcli.loop.closed_loop", False) in found  # in `run`, not at module level
    assert ("formcli.terminal.console", True) in found
    assert ("formcli.log.live", True) not in found  # under TYPE_CHECKING (and lazy in `run`)


def _named_modules(path: Path) -> list[tuple[str, int]]:
    """``(dotted name, line)`` of every module or module attribute an import of ``path``
    names absolutely (``from formcli.x import y`` gives ``formcli.x`` and ``formcli.x.y``)."""
    named = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            named += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            named.append((node.module, node.lineno))
            named += [(f"{node.module}.{alias.name}", node.lineno) for alias in node.names]
    return named


def test_no_code_imports_a_moved_module_by_its_old_name():
    """The old names (formcli/_moved.py) are for users' code, for one release: formcli's own
    code, tests, benchmarks and examples import the new ones (an old name would also slip
    past the layer check, which sees it as the package itself)."""
    from formcli._moved import new_name

    wrong = []
    for folder in ("formcli", "solvers", "tests", "benchmarks", "examples"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "__pycache__" in path.parts or path.name == "test_moved.py":
                continue
            for name, line in _named_modules(path):
                if name.startswith("formcli.") and new_name(name) is not None:
                    wrong.append(f"{path.relative_to(ROOT)}:{line}: {name} is {new_name(name)}")
    assert not wrong, "old module names:\n" + "\n".join(wrong)
