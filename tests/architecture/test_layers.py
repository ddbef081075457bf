"""Imports point one way (docs/architecture.md, "Layers").

Every import in vdsl/ is read from the source, those inside functions included, and checked
against the layer order: a module may import its own layer and the layers below it, never a
layer above; and no two modules import each other, directly or through a chain.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "vdsl"

# Lowest first. vdsl/__init__.py (the public API) sits above them all.
LAYERS = ["core", "model", "formats", "toolchain", "runtime", "ir", "lang", "lowering", "codegen",
          "backends", "scene", "particles", "api", "rendering", "testing", "cli"]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for p in PKG.rglob("*.py")}


def imports_of(path: Path, modules) -> set[str]:
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    return imports_in(path.read_text(), me, package, modules)


def imports_in(source: str, me: str, package: str, modules) -> set[str]:
    """The vdsl modules a module's source imports anywhere (resolved to existing modules)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        for n in names:
            # the longest prefix that is a module: `from vdsl.ir import build` names vdsl.ir.build
            while n and n not in modules:
                n = n.rpartition(".")[0]
            if n and n != me and n.startswith("vdsl"):
                found.add(n)
    return found


def upward(g: dict[str, set[str]]) -> list[str]:
    bad = []
    for m, deps in g.items():
        for d in deps:
            if d == "vdsl":
                bad.append(f"{m} imports the package root vdsl")
            elif layer_of(d) > layer_of(m):
                here = LAYERS[layer_of(m)] if layer_of(m) < len(LAYERS) else "top"
                bad.append(f"{m} ({here}) imports {d} ({LAYERS[layer_of(d)]})")
    return sorted(bad)


def layer_of(mod: str) -> int:
    parts = mod.split(".")
    if len(parts) == 1:
        return len(LAYERS)          # vdsl/__init__.py: the top
    if parts[1] not in LAYERS:
        raise AssertionError(f"{mod}: vdsl/{parts[1]} is not a layer listed in LAYERS")
    return LAYERS.index(parts[1])


def graph() -> dict[str, set[str]]:
    modules = all_modules()
    # a package's __init__ is reached whenever one of its modules is: ignore edges into it
    # from its own modules (Python runs it first anyway, and it must import nothing above)
    return {m: imports_of(p, modules) for m, p in modules.items()}


def test_every_module_is_in_a_layer():
    for m in all_modules():
        layer_of(m)


def test_no_import_points_up():
    bad = upward(graph())
    assert not bad, "imports from a lower layer into a higher one:\n" + "\n".join(bad)


def find_cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in g:
        if root in index:
            continue
        work = [(root, iter(sorted(g[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in g:
                    continue
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(g[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_no_import_cycles():
    cycles = find_cycles(graph())
    assert not cycles, "modules that import each other: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_checker_sees_function_local_and_relative_imports():
    """A function-local or relative import counts like a top-level one: an ir module importing
    the scene layer inside a function is flagged, and so is a cycle made that way."""
    mods = {"vdsl.ir.node": 0, "vdsl.ir.probe": 0, "vdsl.scene.effects": 0, "vdsl.lang.ast": 0}
    src = ("def f():\n    from vdsl.scene import effects\n"
           "def g():\n    from ..lang import ast\n    from . import node\n")
    deps = imports_in(src, "vdsl.ir.probe", "vdsl.ir", mods)
    assert deps == {"vdsl.scene.effects", "vdsl.lang.ast", "vdsl.ir.node"}
    bad = upward({"vdsl.ir.probe": deps})
    assert len(bad) == 2 and all("vdsl.ir.probe (ir)" in b for b in bad), bad
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize("layer", LAYERS)
def test_layer_is_documented(layer):
    text = (ROOT / "docs" / "architecture.md").read_text()
    assert f"`vdsl/{layer}/`" in text, f"docs/architecture.md does not describe vdsl/{layer}/"
