"""The package's import graph has no cycle, counting imports inside functions too (a deferred
import that closes a cycle is still two modules that cannot be understood apart), and no module
imports another module's private names."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "jaxbeam"


def _modules():
    mods = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = p
    return mods


def _imports(name, path, mods):
    """``[(target module, [imported names])]`` of every ``jaxbeam`` import in ``path``."""
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("jaxbeam"):
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.append((sub, []) if sub in mods else (target, [a.name]))
        elif isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names if a.name.startswith("jaxbeam")]
    return out


def _graph():
    mods = _modules()
    return mods, {m: {t for t, _ in _imports(m, p, mods) if t in mods and t != m and t != "jaxbeam"}
                  for m, p in mods.items()}


def _cycles(graph):
    colour, stack, found = {}, [], []

    def visit(u):
        colour[u] = 1
        stack.append(u)
        for v in sorted(graph[u]):
            if colour.get(v) == 1:
                found.append(stack[stack.index(v):] + [v])
            elif not colour.get(v):
                visit(v)
        stack.pop()
        colour[u] = 2

    for m in sorted(graph):
        if not colour.get(m):
            visit(m)
    return found


def test_cycle_detector_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    _, graph = _graph()
    assert len(graph) > 20
    cycles = _cycles(graph)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("allowed", [("jaxbeam._checks",)])
def test_no_private_imports(allowed):
    """A module may import a private *module* meant for the package (``_checks``) but not a
    private name of another module."""
    mods = _modules()
    bad = []
    for m, p in mods.items():
        for target, names in _imports(m, p, mods):
            if target in allowed:
                continue
            bad += [f"{m} imports {target}.{n}" for n in names if n.startswith("_") and not n.startswith("__")]
    assert not bad, "\n".join(bad)


#: the package's layers, lowest first: a module imports only from its own layer package or lower
#: layers (the folder list reads as the architecture). A layer is a package or a top-level module.
LAYERS = (
    ("jaxbeam._checks", "jaxbeam._aliases", "jaxbeam.runtime"),
    ("jaxbeam.geometry", "jaxbeam.solvers"),
    ("jaxbeam.environment",),
    ("jaxbeam.model",),
    ("jaxbeam.integrators", "jaxbeam.checkpointing"),
    ("jaxbeam.simulate", "jaxbeam.statics"),
    ("jaxbeam.sharding",),
    ("jaxbeam.io",),
    ("jaxbeam.cli",),
)


def _layer(module):
    for rank, units in enumerate(LAYERS):
        for unit in units:
            if module == unit or module.startswith(unit + "."):
                return rank, unit
    raise AssertionError(f"{module} is in no layer of LAYERS")


def test_layers_import_only_downwards():
    mods, graph = _graph()
    bad = []
    for m, targets in graph.items():
        if m == "jaxbeam":
            continue
        rank, unit = _layer(m)
        for t in sorted(targets):
            rt, ut = _layer(t)
            if rt > rank or (rt == rank and ut != unit):
                bad.append(f"{m} (layer {rank}) imports {t} (layer {rt})")
    assert not bad, "\n".join(bad)
    assert {_layer(m)[1] for m in mods if m != "jaxbeam"} == {u for units in LAYERS for u in units}


def test_private_modules_stay_in_their_package():
    """``integrators._common`` is the integrators' business: only its own package imports it
    (``_checks`` and ``_aliases`` serve the whole package)."""
    mods, graph = _graph()
    bad = [f"{m} imports {t}" for m, targets in graph.items() for t in targets
           if t.rpartition(".")[2].startswith("_") and t not in ("jaxbeam._checks", "jaxbeam._aliases")
           and not m.startswith(t.rpartition(".")[0] + ".")]
    assert not bad, "\n".join(bad)


def test_old_module_paths_resolve_with_a_warning():
    """The flat layout's paths (``jaxbeam.scenefile``) are the moved modules themselves, with a
    DeprecationWarning; exported namespaces (``jaxbeam.lie``) resolve silently."""
    import importlib
    import sys
    import warnings

    from jaxbeam import _aliases

    assert len(_aliases.MOVED) == sum(len(v) for v in _aliases.LAYERS.values())
    for old, new in _aliases.MOVED.items():
        assert (PKG / (new.replace(".", "/") + ".py")).exists(), new
        assert not (PKG / f"{old}.py").exists(), old
    sys.modules.pop("jaxbeam.scenefile", None)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        old = importlib.import_module("jaxbeam.scenefile")
    assert old is importlib.import_module("jaxbeam.io.scenefile")
    assert [str(x.message) for x in w if issubclass(x.category, DeprecationWarning)] == [
        "jaxbeam.scenefile moved to jaxbeam.io.scenefile; the old path works for one more release"]
    sys.modules.pop("jaxbeam.lie", None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lie = importlib.import_module("jaxbeam.lie")
    assert lie is importlib.import_module("jaxbeam.geometry.lie")
