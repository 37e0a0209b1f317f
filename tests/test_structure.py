"""The package's structure: no import circle between files, no use of another module's private
names, no module outside the Numba kernels over 600 lines, and layers that import downward only.

Read from the source (the AST), not from an import: module-level and function-level imports
count alike, since a function-level import closes a circle as surely at run time.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: source folder -> package it is installed as (pyproject.toml's package-dir)
SOURCES = {"mca_fem": "mca_fem", "coupling": "mca_fem.coupling", "meshes": "mca_fem.meshes"}
#: Numba kernel modules, exempt from the length limit
KERNELS = {"mca_fem.mca.kernels2d", "mca_fem.mca.kernels3d"}
MAX_LINES = 600


def _modules() -> dict[str, Path]:
    mods = {}
    for folder, package in SOURCES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            mods[".".join([package, *parts])] = path
    return mods


MODULES = _modules()


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def _resolve(name: str, path: Path, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = _package_of(name, path).split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(name: str, path: Path) -> list[tuple[str, list[str], int]]:
    """(imported module, imported names, line) of every import of the file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((_resolve(name, path, node), [a.name for a in node.names], node.lineno))
    return out


def _project_target(module: str, names: list[str]) -> list[str]:
    """The project modules an import reaches: the module itself, or ``from pkg import mod``."""
    hits = [m for m in names if f"{module}.{m}" in MODULES]
    targets = [f"{module}.{m}" for m in hits]
    if module in MODULES and (len(hits) < len(names) or not names):
        targets.append(module)
    return targets


def _graph() -> dict[str, set[str]]:
    graph = {}
    for name, path in MODULES.items():
        edges = set()
        for module, names, _ in _imports(name, path):
            for target in _project_target(module, names):
                # a package's own __init__ importing its submodules is its face, not a circle
                if target != name and not (path.name == "__init__.py"
                                           and target.startswith(name + ".")):
                    edges.add(target)
        graph[name] = edges
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle_between_files():
    graph = _graph()
    assert sum(map(len, graph.values())) > 100  # the reader sees the package's imports
    assert _cycles(graph) == []


def test_no_private_name_of_another_module_is_imported():
    bad = []
    for name, path in MODULES.items():
        for module, names, line in _imports(name, path):
            if not module.startswith("mca_fem"):
                continue
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if module.rpartition(".")[2].startswith("_") and module not in (name,):
                private.append(module)  # a private module of another file
            bad += [f"{path.relative_to(ROOT)}:{line}: {module} {p}" for p in private]
    assert bad == []


def test_no_private_member_of_another_object_is_touched():
    """``obj._name`` only on ``self``/``cls`` (a private member is its own class's business)."""
    bad = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                    and not node.attr.startswith("__")
                    and not (isinstance(node.value, ast.Name) and node.value.id in ("self",
                                                                                    "cls"))):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: .{node.attr}")
    assert bad == []


@pytest.mark.parametrize("name", sorted(set(MODULES) - KERNELS))
def test_module_length(name):
    n = len(MODULES[name].read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"{MODULES[name].relative_to(ROOT)} has {n} lines"


#: layer of each top-level part, lowest first: a module may import its own layer and below
LAYERS = [
    ("mca_fem.materials", "mca_fem.mca", "mca_fem.fem", "mca_fem.meshes", "mca_fem.io"),
    ("mca_fem.coupling",),
    ("mca_fem.scene_parts", "mca_fem.scene", "mca_fem.case", "mca_fem.projectiles",
     "mca_fem.crack"),
    ("mca_fem.coupled_run", "mca_fem.zone_growth", "mca_fem.growth_restart",
     "mca_fem.zone_strain", "mca_fem.zone_reach", "mca_fem.zone_auto",
     "mca_fem.zone_auto_mesh", "mca_fem.runner", "mca_fem.restart", "mca_fem.demo"),
    ("mca_fem.bench", "mca_fem.cli", "mca_fem"),
]


def _layer(module: str) -> int:
    best, depth = None, -1
    for k, names in enumerate(LAYERS):
        for prefix in names:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > depth:
                best, depth = k, len(prefix)
    return best


def test_layers_import_downward_only():
    bad = []
    for name, edges in _graph().items():
        for target in edges:
            if _layer(target) > _layer(name):
                bad.append(f"{name} (layer {_layer(name)}) imports {target} "
                           f"(layer {_layer(target)})")
    assert bad == []
