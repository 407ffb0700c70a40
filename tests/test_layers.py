"""Imports run one way: ``wastegan`` (ML) <- ``drake_systems`` (Drake) <- ``wastegan_cli``, with no cycles.

Every import statement is read with ``ast`` (module level and inside functions alike, so a lazy
import that runs back up fails too), and fresh interpreters check what importing really loads.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# package -> layer; a module may import only from its own layer or below
LAYERS = {"wastegan": 0, "drake_systems": 1, "wastegan_cli": 2}
THIRD_PARTY_LAYER = {"pydrake": 1}  # Drake belongs to drake_systems and what is above it


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> list[tuple[str, int, bool]]:
    """(imported module, line, at module level) for every import in ``path``; ``from a import b``
    yields ``a.b`` (a module or a name in ``a``: callers resolve it), relative imports resolved."""
    tree = ast.parse(path.read_text(), str(path))
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    top_level = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno, id(node) in top_level) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            found += [(f"{base}.{alias.name}", node.lineno, id(node) in top_level) for alias in node.names]
    return found


def project_files() -> list[Path]:
    return sorted(p for package in LAYERS for p in (ROOT / package).rglob("*.py"))


def test_no_import_runs_back_up_the_layers():
    violations = []
    for path in project_files():
        layer = LAYERS[path.relative_to(ROOT).parts[0]]
        for name, line, _ in imports(path):
            top = name.split(".")[0]
            target = LAYERS.get(top, THIRD_PARTY_LAYER.get(top, -1))
            if target > layer:
                violations.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert not violations, "imports that run back up the layers:\n" + "\n".join(violations)


def test_the_ml_package_does_not_even_name_drake():
    """The issue's criterion: `grep -rn "drake_systems\\|pydrake" wastegan/` finds nothing."""
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in sorted((ROOT / "wastegan").rglob("*.py"))
            for i, line in enumerate(p.read_text().splitlines(), 1) if "drake_systems" in line or "pydrake" in line]
    assert not hits


def import_graph(files: list[Path], include_function_level: bool = True) -> dict[str, set[str]]:
    """module -> the project modules it imports (``from a import b`` resolved to the module that holds b),
    at module level and, with ``include_function_level``, inside functions too."""
    modules = {module_name(p): p for p in files}
    graph = {}
    for name, path in modules.items():
        edges = set()
        for target, _, top_level in imports(path):
            if not (top_level or include_function_level):
                continue
            while target and target not in modules:  # ``from a import b``: b may be a name in a
                target = target.rpartition(".")[0]
            if target and target != name:
                edges.add(target)
        graph[name] = edges
    return graph


def cycles_of(graph: dict[str, set[str]]) -> list[str]:
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return cycles


def test_imports_have_no_cycles_not_even_inside_functions():
    cycles = cycles_of(import_graph(project_files()))
    assert not cycles, "import cycles (function-level imports included):\n" + "\n".join(cycles)


def test_a_cycle_made_of_function_level_imports_is_found(tmp_path, monkeypatch):
    """The fixture: a imports b at module level, b imports a inside a function; the test sees the cycle."""
    package = tmp_path / "wastegan"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from wastegan import b\n")
    (package / "b.py").write_text("def f():\n    from wastegan.a import g\n    return g\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    files = sorted(package.glob("*.py"))
    assert cycles_of(import_graph(files)) == ["wastegan.a -> wastegan.b -> wastegan.a"]
    assert cycles_of(import_graph(files, include_function_level=False)) == []


def _fresh(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_every_wastegan_module_loads_no_drake():
    loaded = _fresh(
        "import importlib, json, pkgutil, sys, wastegan\n"
        "names = [m.name for m in pkgutil.walk_packages(wastegan.__path__, 'wastegan.')]\n"
        "[importlib.import_module(n) for n in names]\n"
        "print(json.dumps({'n': len(names), 'drake': sorted(m for m in sys.modules "
        "if m.split('.')[0] in ('pydrake', 'drake_systems', 'wastegan_cli'))}))")
    assert loaded["n"] > 20 and loaded["drake"] == []


def test_the_command_line_starts_without_torch_or_drake():
    """`wastegan --help` and `wastegan data check` stay fast: heavy imports happen inside commands."""
    loaded = _fresh(
        "import json, sys\n"
        "from wastegan_cli.main import app\n"
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'pydrake', 'drake_systems'})))")
    assert loaded == []


def test_the_entry_point_is_the_cli_package_above_both():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    module, _, attr = project["project"]["scripts"]["wastegan"].partition(":")
    assert module.split(".")[0] == "wastegan_cli"
    import importlib

    assert callable(getattr(importlib.import_module(module), attr))
    assert "wastegan_cli*" in project["tool"]["setuptools"]["packages"]["find"]["include"]
