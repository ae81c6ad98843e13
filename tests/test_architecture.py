"""The library's structure, checked on its source: the layers, no import cycles, no private names
across modules, and no generic layer that knows a robot by name (a third robot is one new module)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Where each installed package lives in the repository (pyproject's package-dir).
PACKAGES = {"rprs": "src/rprs", "rprs.dynamics": "dynamics", "rprs.design": "design", "rprs.control": "control"}
# Each layer and the layers it may import. util is at the bottom, the CLI and the flat namespace at the top.
LAYERS = {
    "rprs.util": set(),
    "rprs.dynamics": {"rprs.util"},
    "rprs.design": {"rprs.util", "rprs.dynamics"},
    "rprs.control": {"rprs.util", "rprs.dynamics"},
    "rprs.cli": {"rprs.util", "rprs.dynamics", "rprs.design", "rprs.control", "rprs"},
}


def modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = [p for p in path.relative_to(ROOT / folder).with_suffix("").parts if p != "__init__"]
            out[".".join([pkg, *parts])] = path
    return out


MODULES = modules()


def imports(name: str) -> list[tuple[str, str | None, int]]:
    """(module imported, name taken from it or None, line) for every import of a module, at any depth."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: list[tuple[str, str | None, int]] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")
                base = ".".join(up[: len(up) - node.level + 1] + ([node.module] if node.module else []))
            for a in node.names:
                full = f"{base}.{a.name}"
                out.append((full, None, node.lineno) if full in MODULES else (base, a.name, node.lineno))
    return [x for x in out if x[0] in MODULES and x[0] != name]


def layer(name: str) -> str:
    for lay in sorted(LAYERS, key=len, reverse=True):
        if name == lay or name.startswith(lay + "."):
            return lay
    return "rprs"


def test_every_module_imports_only_its_own_layer_and_those_below():
    wrong = [
        f"{m} (line {line}) imports {t}"
        for m in MODULES
        if layer(m) != "rprs"
        for t, _, line in imports(m)
        if layer(t) != layer(m) and layer(t) not in LAYERS[layer(m)]
    ]
    assert not wrong, "\n".join(wrong)


def test_no_import_cycles_even_inside_functions():
    graph = {m: {t for t, _, _ in imports(m)} for m in MODULES}
    # A cycle is a module that reaches itself; report each one once, by its members.
    cycles = set()
    for start in graph:
        stack: list[tuple[str, tuple[str, ...]]] = [(start, (start,))]
        seen = set()
        while stack:
            node, trail = stack.pop()
            for nxt in graph[node]:
                if nxt == start:
                    cycles.add(tuple(sorted(trail)))
                elif nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, (*trail, nxt)))
    assert not cycles, "\n".join(" <-> ".join(c) for c in sorted(cycles))


def test_no_private_name_is_used_across_modules():
    used = []
    for m, path in MODULES.items():
        tree = ast.parse(path.read_text())
        aliases = {}
        for t, name, line in imports(m):
            if name is not None and name.startswith("_") and not name.startswith("__"):
                used.append(f"{m} (line {line}) imports {t}.{name}")
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for a in node.names:
                    target = [t for t, n, _ in imports(m) if n is None and t.endswith(a.name)]
                    if target:
                        aliases[a.asname or a.name.split(".")[-1]] = target[0]
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                used.append(f"{m} (line {node.lineno}) uses {aliases[node.value.id]}.{node.attr}")
    assert not used, "\n".join(used)


GENERIC = [m for m in MODULES if not m.startswith("rprs.dynamics.robots.")]
ROBOT_WORDS = re.compile(
    r"\bStewart\w*|\brobots\.(?:ups|rprs)\b|==\s*[\"'](?:ups|rprs)[\"']|[\"'](?:ups|rprs)[\"']\s*=="
)


@pytest.mark.parametrize("layer_name", ["rprs.design", "rprs.control", "rprs.cli"])
def test_no_generic_layer_knows_a_robot_by_name(layer_name):
    # Adding a robot is one module in rprs.dynamics.robots: nothing above it may name one.
    hits = [
        f"{m}:{i}: {line.strip()}"
        for m in GENERIC
        if layer(m) == layer_name
        for i, line in enumerate(MODULES[m].read_text().splitlines(), 1)
        if ROBOT_WORDS.search(line)
    ]
    assert not hits, "\n".join(hits)


def test_the_checks_see_the_whole_library():
    # The walk must find the layers it checks, or every test above passes on nothing.
    assert {layer(m) for m in MODULES} >= set(LAYERS) - {"rprs.util"} and len(MODULES) > 40
    assert any(t == "rprs.dynamics.params" for t, _, _ in imports("rprs.dynamics.kinematics"))
