"""The package's layout: layers import only downwards, no import circles, sizes a reader can take in."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "hemob_mj"
CONTROLLERS = Path(__file__).resolve().parent.parent / "controllers"
# lowest first: a module may import its own layer and those before it
LAYERS = ("inputs", "physics", "mjcf", "io", "engine", "apps")


def _modules():
    mods = {}
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(PKG).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        mods[".".join(["hemob_mj", *parts])] = f
    for f in CONTROLLERS.glob("*.py"):
        name = "hemob_mj.controllers" + ("" if f.stem == "__init__" else f".{f.stem}")
        mods[name] = f
    return mods


MODULES = _modules()
assert len(MODULES) > 20, f"the package's modules not found under {PKG}"


def _imports(name: str, path: Path) -> set[str]:
    """Every hemob_mj module ``name`` imports, at module level or inside functions."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        for t in targets:
            if t in MODULES and t != name:
                out.add(t)
    return out


GRAPH = {m: _imports(m, f) for m, f in MODULES.items()}


def _layer(mod: str) -> int | None:
    parts = mod.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


def test_layers_import_downwards():
    bad = []
    for m, deps in GRAPH.items():
        lm = _layer(m)
        if lm is None:
            continue
        for d in deps:
            ld = _layer(d)
            if ld is not None and ld > lm:
                bad.append(f"{m} ({LAYERS[lm]}) imports {d} ({LAYERS[ld]})")
    assert not bad, "\n".join(sorted(bad))


def test_no_import_circles():
    """Package __init__ modules aside (importing a submodule runs its package's __init__)."""
    graph = {m: {d for d in deps if not MODULES[d].name == "__init__.py"}
             for m, deps in GRAPH.items() if MODULES[m].name != "__init__.py"}
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = 1
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                cycles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d, stack + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(cycles)


def _sizes():
    for m, f in MODULES.items():
        tree = ast.parse(f.read_text())
        yield "module", m, len(f.read_text().splitlines())
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                yield "class", f"{m}.{node.name}", node.end_lineno - node.lineno + 1
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield "function", f"{m}.{node.name}", node.end_lineno - node.lineno + 1


LIMITS = {"module": 800, "class": 400, "function": 120}


@pytest.mark.parametrize("kind", sorted(LIMITS))
def test_sizes(kind):
    over = [f"{name}: {n} lines" for k, name, n in _sizes() if k == kind and n > LIMITS[kind]]
    assert not over, f"{kind}s over {LIMITS[kind]} lines:\n" + "\n".join(over)
