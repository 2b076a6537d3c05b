"""The tree's layering, read from the source (no imports run): no import circle in bench/ or
methods/, nothing below bench/commands/ imports from it, the jobs and the backends do not import
each other, the run key hashes every module a run's row depends on, and no function in bench/ or
methods/ is over 100 lines."""

from __future__ import annotations

import ast
from pathlib import Path

from bench.jobs import NOT_RESULTS
from bench.paths import REPO_ROOT

TOPS = ("bench", "methods")


def _modules() -> dict[str, Path]:
    out = {}
    for top in TOPS:
        for path in sorted((REPO_ROOT / top).rglob("*.py")):
            parts = list(path.relative_to(REPO_ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _ours(name: str) -> str | None:
    """The module of ours that `name` (a module or a name inside one) lives in."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(module: str) -> set[str]:
    """Every module of ours `module` imports, at the top or inside a function (an import under
    `if TYPE_CHECKING:` runs never and is left out)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    todo: list[ast.AST] = [ast.parse(path.read_text())]
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            todo += node.orelse
            continue
        if isinstance(node, ast.Import):
            found |= {_ours(a.name) for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                root = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{root}.{base}" if base else root
            found |= {_ours(f"{base}.{a.name}") for a in node.names}
        todo += ast.iter_child_nodes(node)
    found.discard(None)
    found.discard(module)
    return found  # type: ignore[return-value]


GRAPH = {m: _imports(m) for m in MODULES}


def _reachable(start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += GRAPH[m]
    return seen


def test_the_walk_sees_imports_we_know_of():
    # the walker itself can fail: these edges are in the source
    assert "bench.jobs" in GRAPH["bench.runner"]
    assert "bench.errors" in GRAPH["bench.pipeline"]
    assert "bench.clips.human" in GRAPH["bench.pipeline"]
    assert "bench.jobs" in GRAPH["bench.runjob"]  # a function-level import counts too
    assert "bench.commands" in _reachable("bench.cli")


def test_no_import_circle():
    circles = sorted(m for m in MODULES if any(m in _reachable(d) for d in GRAPH[m]))
    assert circles == []


def test_nothing_below_the_command_layer_imports_from_it():
    upper = {m for m in MODULES if m == "bench.cli" or m.startswith("bench.commands")}
    offenders = {m: sorted(GRAPH[m] & upper) for m in MODULES if m not in upper and GRAPH[m] & upper}
    assert offenders == {}


def test_jobs_and_backends_are_apart():
    assert "bench.runjob" not in _reachable("bench.runner")
    assert "bench.runner" not in _reachable("bench.runjob")
    assert "bench.runner" not in _reachable("bench.jobs") and "bench.runjob" not in _reachable("bench.jobs")


def test_the_run_key_covers_every_module_a_row_depends_on():
    # methods are imported by name (methods.get), so a row depends on every one of them
    shaping = _reachable("bench.runjob").union(*(_reachable(m) for m in MODULES if m.startswith("methods")))
    skipped = sorted(m for m in shaping if MODULES[m].relative_to(REPO_ROOT).as_posix().startswith(NOT_RESULTS))
    assert skipped == []


def _long_functions(limit: int) -> list[str]:
    out = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > limit:
                    out.append(f"{module}.{node.name} ({length} lines)")
    return sorted(out)


def test_no_function_over_100_lines():
    assert _long_functions(100) == []
