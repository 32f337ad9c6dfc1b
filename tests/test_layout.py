"""The house rules of DESIGN.md, read from the code's own imports: who may import whom, no circles, small files."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("daq", "calibration", "learners", "plugins", "hw_sim", "rhhi")
MAX_LINES = 700

# room -> the rooms it must never import (not even lazily, inside a function)
FORBIDDEN = {
    "daq": {"learners", "plugins", "calibration", "hw_sim", "rhhi"},
    "calibration": {"learners", "plugins", "hw_sim", "rhhi"},
    "learners": {"calibration", "hw_sim", "rhhi"},
    "plugins": {"daq", "calibration", "hw_sim", "rhhi"},
    "hw_sim": {"learners", "plugins", "calibration", "rhhi"},
}


def sources() -> Iterator[Path]:
    for room in ROOMS:
        yield from sorted((ROOT / room).rglob("*.py"))


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _runtime_nodes(tree: ast.AST) -> Iterator[ast.AST]:
    """Every node but those under `if TYPE_CHECKING:` (annotations only, never imported at run time)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            stack.extend(node.orelse)
            continue
        yield node
        stack.extend(ast.iter_child_nodes(node))


def imported_modules(path: Path, runtime_only: bool = False) -> Iterator[tuple[int, str]]:
    """(line, absolute module name) of every import in the file, at any depth (functions included);
    runtime_only leaves out the imports for type checking alone."""
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    for node in _runtime_nodes(tree) if runtime_only else ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            yield node.lineno, mod
            for alias in node.names:  # `from daq import clock` imports the module daq.clock
                yield node.lineno, f"{mod}.{alias.name}"


def test_no_room_imports_a_room_it_must_not_know() -> None:
    offences = []
    for path in sources():
        room = path.relative_to(ROOT).parts[0]
        for line, mod in imported_modules(path):
            top = mod.split(".")[0]
            if top in FORBIDDEN.get(room, ()):
                offences.append(f"{path.relative_to(ROOT)}:{line}: {room} imports {mod}")
    assert not offences, "\n".join(sorted(set(offences)))


def test_no_import_circle_between_modules() -> None:
    known = {module_name(p): p for p in sources()}
    graph: dict[str, set[str]] = {m: set() for m in known}
    for name, path in known.items():
        for _, mod in imported_modules(path, runtime_only=True):
            while mod and mod not in known:
                mod = mod.rpartition(".")[0]
            # a package's __init__ importing its own modules is not a circle with them
            if mod and mod != name and not mod.startswith(name + ".") and not name.startswith(mod + "."):
                graph[name].add(mod)
    circles = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                circles.append(" -> ".join([*stack[stack.index(nxt) :], nxt]))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert not circles, "import circles:\n" + "\n".join(circles)


@pytest.mark.parametrize("room", ROOMS)
def test_no_source_file_over_700_lines(room: str) -> None:
    long = [
        f"{p.relative_to(ROOT)}: {n} lines"
        for p in sorted((ROOT / room).rglob("*.py"))
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    ]
    assert not long, "one job per file (DESIGN.md): split\n" + "\n".join(long)
