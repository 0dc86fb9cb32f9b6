"""Where things live, checked: the domain layer loads no torch, the world imports no job, and neither the
packages nor the modules import each other in a cycle (function-level imports included: a lazy cycle is one
too; the command line is checked like every other module).

A unit is a sub-package (alfredmat.sim, alfredmat.train, ...) or a top-level module (alfredmat.grid).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "alfredmat"
TOOLS = PACKAGE.parent / "tools"


def _unit(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "alfredmat" else None


def _imports() -> dict[str, set[str]]:
    """unit → the units it imports (anywhere in its files)."""
    edges: dict[str, set[str]] = defaultdict(set)
    for f in PACKAGE.rglob("*.py"):
        rel = f.relative_to(PACKAGE.parent).with_suffix("")
        here = _unit(".".join(rel.parts))
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for name in names:
                there = _unit(name)
                if here and there and there != here and ((PACKAGE / there).is_dir() or (PACKAGE / f"{there}.py").is_file()):
                    edges[here].add(there)
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one unit (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in list(edges):
        if v not in index:
            visit(v)
    return found


def _module_name(f: Path) -> str:
    parts = list(f.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _module_imports() -> dict[str, set[str]]:
    """module → the package modules it imports, anywhere in its file (`from a.b import c` names a.b.c when c is a
    module, else a.b; relative imports resolved; an import of a package is one of its __init__)."""
    files = {_module_name(f): f for f in PACKAGE.rglob("*.py")}
    edges: dict[str, set[str]] = {}
    for mod, f in files.items():
        package = mod if f.name == "__init__.py" else mod.rpartition(".")[0]
        found: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(up + [base] if base else up)
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names]
            else:
                continue
            for name in names:
                while name and name not in files:
                    name = name.rpartition(".")[0]
                if name and name != mod:
                    found.add(name)
        edges[mod] = found | _lazy_modules(f, mod)
    return edges


def _lazy_modules(f: Path, package: str) -> set[str]:
    """The modules a package's `lazy_names(__name__, {module: names})` imports on first use (util/lazy.py):
    an import of the package's names is an import of those modules, later."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(f.read_text())):
        if (isinstance(node, ast.Call) and getattr(node.func, "id", "") == "lazy_names" and len(node.args) == 2
                and isinstance(node.args[1], ast.Dict)):
            found |= {f"{package}.{k.value}" for k in node.args[1].keys if isinstance(k, ast.Constant)}
    return found


def test_the_domain_layer_imports_no_torch() -> None:
    code = ("import pkgutil, importlib, sys, alfredmat.alfred as a\n"
            "for m in pkgutil.walk_packages(a.__path__, 'alfredmat.alfred.'): importlib.import_module(m.name)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'transformers'))\n"
            "print(bad[:3]); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_the_command_line_starts_without_torch() -> None:
    """Importing the CLI, and `--help` of every command and sub-command, load no torch (the jobs import it)."""
    code = "import sys, alfredmat.cli\nsys.exit(1 if 'torch' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    code = ("import sys, typer.main\nfrom typer.testing import CliRunner\nfrom alfredmat.cli import app\n"
            "group = typer.main.get_command(app)\n"
            "paths = [[]] + [[n, *s] for n, c in group.commands.items() for s in [[], *([k] for k in getattr(c, 'commands', {}))]]\n"
            "codes = {' '.join(p): CliRunner().invoke(app, [*p, '--help']).exit_code for p in paths}\n"
            "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'transformers'))\n"
            "print(len(paths), codes, heavy[:3]); sys.exit(1 if heavy or any(codes.values()) or len(paths) < 10 else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_no_import_cycle() -> None:
    """The units form no cycle, with no exemption."""
    assert _cycles(_imports()) == []


def test_no_module_import_cycle() -> None:
    """Nor do the modules inside a unit (alfred.containment → evidence → scene → containment was one)."""
    assert _cycles(_module_imports()) == []


def test_the_module_graph_sees_lazy_and_relative_imports() -> None:
    """The module graph has the edges the cycle check relies on: a function-level import (cli → the jobs) and
    `from package import module`."""
    edges = _module_imports()
    assert "alfredmat.train" in edges["alfredmat.cli"]  # `from alfredmat.train import resolve_config, run`, lazy
    assert "alfredmat.alfred.scene" in edges["alfredmat.alfred.evidence"]
    assert "alfredmat.cli" in edges["alfredmat.__main__"]
    assert "alfredmat.model.subgoal" in edges["alfredmat.model"]  # lazy_names: SubgoalModel on first use


def test_the_maintenance_tools_run() -> None:
    """Each script of tools/ (outside the library) imports what it names from the library: `--help` works."""
    scripts = sorted(TOOLS.glob("*.py"))
    assert scripts
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(PACKAGE.parent), os.environ.get("PYTHONPATH", "")])}
    for script in scripts:
        proc = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, env=env)
        assert proc.returncode == 0 and "usage:" in proc.stdout, f"{script.name}: {proc.stderr}"


def test_the_world_imports_no_job() -> None:
    """alfredmat.sim is the world: it imports nothing from evaluate, train or model."""
    edges = _imports()
    assert not edges.get("sim", set()) & {"evaluate", "train", "model"}


def _private_imports(tree: ast.AST) -> list[str]:
    """`from M import _name` and `import M._name` (a private name of another module); dunders are not private."""
    private = lambda n: n.startswith("_") and not n.startswith("__")  # noqa: E731
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            found += [f"{node.module}.{a.name}" for a in node.names if private(a.name)]
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names if any(map(private, a.name.split(".")))]
    return found


def test_no_private_name_is_imported_across_modules() -> None:
    """A name shared between modules is public; `_name` stays inside its own module."""
    found = {str(f.relative_to(PACKAGE.parent)): bad for f in sorted(PACKAGE.rglob("*.py"))
             if (bad := _private_imports(ast.parse(f.read_text())))}
    assert found == {}


def test_the_private_import_check_sees_both_forms() -> None:
    tree = ast.parse("from a.b import _c, d, __version__\nimport a._e\nimport f\n")
    assert _private_imports(tree) == ["a.b._c", "a._e"]


def test_the_library_has_no_script_entry_points() -> None:
    """Maintenance scripts live in tools/; inside the package only `alfredmat/__main__.py` runs as a script and
    only the CLI parses arguments (no argparse, no `if __name__ == "__main__":`)."""
    found = []
    for f in sorted(PACKAGE.rglob("*.py")):
        if f.name == "__main__.py":
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import | ast.ImportFrom) and any(
                    (getattr(node, "module", None) or a.name).split(".")[0] == "argparse" for a in node.names):
                found.append(f"{f.relative_to(PACKAGE.parent)}: argparse")
            if isinstance(node, ast.If) and "__main__" in ast.unparse(node.test) and "__name__" in ast.unparse(node.test):
                found.append(f"{f.relative_to(PACKAGE.parent)}: __main__ guard")
    assert found == []


MAX_MODULE_LINES = 400
MAX_CLI_FUNCTION_LINES = 60


def test_no_module_is_over_400_lines() -> None:
    """A module does one job; past 400 lines it is doing several (issue 28's bound)."""
    long = {str(f.relative_to(PACKAGE.parent)): n for f in sorted(PACKAGE.rglob("*.py"))
            if (n := len(f.read_text().splitlines())) > MAX_MODULE_LINES}
    assert long == {}


def test_no_command_line_function_is_over_60_lines() -> None:
    """cli.py only translates options into a config and calls one job function; a long function there does a
    job's work (its body counted from `def` to its last line, decorators left out)."""
    tree = ast.parse((PACKAGE / "cli.py").read_text())
    long = {n.name: n.end_lineno - n.lineno + 1 for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef) and n.end_lineno - n.lineno + 1 > MAX_CLI_FUNCTION_LINES}
    assert long == {}
