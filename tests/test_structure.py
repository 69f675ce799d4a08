"""The shape of the code in app/: no module over 450 lines, no function over 60, and no
cycle among the imports that run when a module is imported (imports inside functions and
under ``if TYPE_CHECKING:`` do not count).

``python tests/test_structure.py`` prints what breaks the rules (nothing, when all is well).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
APP = ROOT / "app"
MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 60
# The training code's own long functions (its owner shrinks them separately); nothing else.
KNOWN_LONG: set[str] = set()


def _modules() -> dict[str, Path]:
    out = {}
    for f in sorted(APP.rglob("*.py")):
        parts = list(f.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


def long_modules() -> list[str]:
    return [f"{f.relative_to(ROOT)}: {n} lines" for f in _modules().values()
            if (n := f.read_text().count("\n")) > MAX_MODULE_LINES]


def long_functions() -> list[str]:
    out = []
    for f in _modules().values():
        rel = f.relative_to(ROOT).as_posix()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES and f"{rel}:{node.name}" not in KNOWN_LONG:
                    out.append(f"{rel}:{node.lineno} {node.name}: {n} lines")
    return out


def _import_time_imports(tree: ast.Module):
    """Import statements that run on import: module level, not under TYPE_CHECKING."""
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        elif isinstance(node, ast.If):
            test = ast.unparse(node.test)
            if "TYPE_CHECKING" not in test:
                todo += node.body
            todo += node.orelse
        elif isinstance(node, ast.Try):
            todo += node.body + node.orelse + node.finalbody
            for h in node.handlers:
                todo += h.body


def import_graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, f in mods.items():
        is_pkg = f.name == "__init__.py"
        for node in _import_time_imports(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    pkg = name.split(".")[: len(name.split(".")) - node.level + is_pkg]
                    base = ".".join(pkg + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base
                           for a in node.names]
            graph[name] |= {t for t in targets if t in mods and t != name}
    return graph


def import_cycles() -> list[list[str]]:
    """Strongly connected groups of more than one module (Tarjan)."""
    graph, index, low, stack, on, out = import_graph(), {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    sys.setrecursionlimit(10_000)
    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_module_over_450_lines():
    assert long_modules() == []


def test_no_function_over_60_lines():
    assert long_functions() == []


def test_no_import_cycles():
    assert import_cycles() == []
    assert "app.ui.snapshot" in import_graph()["app.ui.scene"]  # the graph has its edges


if __name__ == "__main__":
    for line in long_modules() + long_functions():
        print(line)
    for cycle in import_cycles():
        print("cycle:", " <-> ".join(cycle))
