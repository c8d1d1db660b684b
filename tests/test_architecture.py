"""The layering of the package, checked on its import graph (read from the source, not by importing).

``grid`` -> ``hazards`` -> ``sim`` -> ``envs`` -> ``models`` -> ``policies`` -> ``train`` | ``replay``
-> ``eval`` -> ``cli``: a module may import its own subpackage and the ones below it, never one above
or beside it. Function-local imports exist only for heavy or optional third-party libraries (and,
in ``cli.py``, for the subcommands' modules), each marked ``# lazy:``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import marl_restore

ROOT = Path(marl_restore.__file__).parent
#: rank of each unit (a subpackage, or a top-level module); equal ranks may not import each other
RANK = {"__init__": 0, "_atomic": 0, "workers": 0, "grid": 1, "hazards": 2, "sim": 3, "envs": 4, "opt": 4, "models": 5,
        "policies": 6, "train": 7, "replay": 7, "eval": 8, "cli": 9}


def _modules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        parts = list(rel.with_suffix("").parts)
        name = ".".join(["marl_restore", *parts])
        if parts[-1] == "__init__":
            name = name[: -len(".__init__")]
        yield path, name, (parts[0] if len(parts) > 1 else parts[0])


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path, name: str):
    """``(target module, lineno, function-local?)`` for every import of the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rsplit(".", 1)[0]
    local = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    local.add(id(sub))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno, id(node) in local
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if node.module is None and node.level:  # "from . import x": x may be a submodule
                for a in node.names:
                    sub = ROOT.joinpath(*f"{mod}.{a.name}".split(".")[1:])
                    is_module = sub.with_suffix(".py").is_file() or (sub / "__init__.py").is_file()
                    yield (f"{mod}.{a.name}" if is_module else mod), node.lineno, id(node) in local
            else:
                yield mod, node.lineno, id(node) in local


MODULES = list(_modules())


def test_every_unit_has_a_rank():
    units = {u for _, _, u in MODULES}
    assert units <= set(RANK), sorted(units - set(RANK))


@pytest.mark.parametrize("path,name,unit", MODULES, ids=[m[1] for m in MODULES])
def test_no_upward_or_sideways_import(path, name, unit):
    bad = []
    for target, line, _ in _imports(path, name):
        if not target.startswith("marl_restore"):
            continue
        t = _unit(target)
        if t != unit and RANK[t] >= RANK[unit]:
            bad.append(f"{path.relative_to(ROOT)}:{line} imports {target} ({t}, rank {RANK[t]}; {unit} is rank "
                       f"{RANK[unit]})")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path,name,unit", MODULES, ids=[m[1] for m in MODULES])
def test_function_local_imports_are_marked_lazy(path, name, unit):
    lines = path.read_text(encoding="utf-8").splitlines()
    bad = []
    for target, line, local in _imports(path, name):
        if not local:
            continue
        if target.startswith("marl_restore"):
            if unit != "cli":  # the CLI imports each subcommand's modules when it runs (fast --help)
                bad.append(f"{path.relative_to(ROOT)}:{line}: function-local import of {target}")
            continue
        text = lines[line - 1] + (lines[line - 2] if line >= 2 else "")
        if "# lazy:" not in text:
            bad.append(f"{path.relative_to(ROOT)}:{line}: function-local import of {target} without '# lazy:' reason")
    assert not bad, "\n".join(bad)


def test_no_import_cycle_between_modules():
    names = {n for _, n, _ in MODULES}
    graph = {}
    for path, name, _ in MODULES:
        deps = set()
        for target, _, local in _imports(path, name):
            if local or not target.startswith("marl_restore"):
                continue
            while target not in names and "." in target:  # "pkg.module.attr" -> the module
                target = target.rsplit(".", 1)[0]
            if target in names and target != name:
                deps.add(target)
        graph[name] = deps
    # a package's __init__ imports its modules, which import the package: not a cycle of concern
    for n in graph:
        graph[n] = {d for d in graph[n] if not n.startswith(d + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for d in sorted(graph[n]):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_rank_table_catches_an_upward_import(tmp_path):
    """The checker itself: a grid module importing sim is flagged."""
    p = tmp_path / "x.py"
    p.write_text("from ..sim.config import SimConfig\n")
    targets = [t for t, _, _ in _imports(p, "marl_restore.grid.x")]
    assert targets == ["marl_restore.sim.config"] and RANK[_unit(targets[0])] > RANK["grid"]


@pytest.mark.parametrize("module, banned", [
    ("marl_restore.sim", ("pettingzoo", "torch", "torch_geometric", "gymnasium")),
    ("marl_restore.policies", ("torch", "torch_geometric")),
    ("marl_restore.cli", ("torch", "pandas", "pandapower", "pettingzoo")),
])
def test_light_imports(module, banned):
    code = (f"import {module}, sys; bad = sorted(m for m in sys.modules if m.split('.')[0] in {banned!r}); "
            "assert not bad, bad")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


def test_subpackages_declare_all():
    for path, name, _ in MODULES:
        if path.name == "__init__.py" and name != "marl_restore":
            tree = ast.parse(path.read_text(encoding="utf-8"))
            names = [t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets
                     if isinstance(t, ast.Name)]
            assert "__all__" in names, f"{name} has no __all__"
            assert ast.get_docstring(tree), f"{name} has no docstring"
