"""The import rule of docs/architecture.md, checked from the code's own imports.

Every ``import`` / ``from ... import`` in the package (module level and inside functions alike) is
parsed with ``ast``; an import of another unit must go to a lower layer, so there is no cycle.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "fmu_src" / "rotorbearing"

#: unit -> layer (docs/architecture.md, "layers and the import rule")
LAYERS = {
    "rig": 0, "harmonics": 0, "_blas": 0, "outputs": 0,
    "reynolds": 1, "kinematics": 1, "rotors": 1, "datafolder": 1, "effects": 1,
    "bearing": 2, "__init__": 2.5,  # re-exports layers 0-2
    "models": 3, "studies": 3, "sweep": 3,
    "fmus": 4, "virtual_rig": 4,  # the truth model is the models' system
    "cosim": 5,
    "diagnosis": 6,
    "experiments": 7,
    "cli": 8,
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import of the package in one file."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                if node.module:
                    found.append((node.lineno, ".".join(base + [node.module])))
                else:  # from . import x: x is a module of the package, or a name of its __init__
                    for alias in node.names:
                        here = PACKAGE.parent.joinpath(*base, alias.name)
                        is_module = here.is_dir() or here.with_suffix(".py").is_file()
                        found.append((node.lineno, ".".join(base + ([alias.name] if is_module else []))))
            elif node.module:
                found.append((node.lineno, node.module))
    return [(line, name) for line, name in found if name == "rotorbearing" or name.startswith("rotorbearing.")]


def _import_edges():
    edges = []
    for path in sorted(PACKAGE.rglob("*.py")):
        src = _unit(_module_name(path))
        for line, target in _imported_modules(path):
            dst = _unit(target)
            if dst != src:
                edges.append((src, dst, f"{path.relative_to(PACKAGE.parent)}:{line} imports {target}"))
    return edges


def test_every_unit_has_a_layer():
    units = {_unit(_module_name(p)) for p in PACKAGE.rglob("*.py")}
    assert units - set(LAYERS) == set(), "add the new unit to LAYERS and to docs/architecture.md"


def test_units_import_only_from_lower_layers():
    wrong = [where for src, dst, where in _import_edges() if LAYERS[dst] >= LAYERS[src]]
    assert wrong == []


def test_no_import_cycle_between_units():
    graph: dict[str, set[str]] = {}
    for src, dst, _ in _import_edges():
        graph.setdefault(src, set()).add(dst)
    state: dict[str, int] = {}

    def visit(unit, stack):
        state[unit] = 1
        for nxt in graph.get(unit, ()):
            if state.get(nxt) == 1:
                pytest.fail("import cycle: " + " -> ".join(stack + [unit, nxt]))
            if nxt not in state:
                visit(nxt, stack + [unit])
        state[unit] = 2

    for unit in sorted(graph):
        if unit not in state:
            visit(unit, [])


def test_the_checker_sees_lazy_and_relative_imports(tmp_path):
    """The parser itself: a lazy relative import inside a function is found and resolved."""
    fake = PACKAGE / "models.py"
    names = [name for _, name in _imported_modules(fake)]
    assert "rotorbearing.bearing" in names and "rotorbearing.harmonics" in names
    lazy = [name for line, name in _imported_modules(PACKAGE / "cli.py")]
    assert any(name.startswith("rotorbearing.experiments") for name in lazy)  # imported inside functions
