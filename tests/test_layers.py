"""The layers of docs/design.md §2, enforced: every import (lazy ones inside functions included) points down.

A unit is a subpackage of ``hyperlora_core`` (``motion``, ``shards``, ...), one of its top-level modules
(``errors``, ``fileio``, ``arrays``, ``shutdown``), the ``schemas`` package or the ``jobs`` scripts. A unit
may import units of a lower rank only; within a unit, modules must not import each other in a cycle.
"""
from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# rank: a unit imports only units of strictly lower rank (docs/design.md §2 draws the same graph).
RANKS = {
    "errors": 0, "progress": 0, "core": 0, "failures": 1, "shutdown": 2,
    "motion": 1, "fileio": 1, "typed_config": 1, "schemas": 1, "arrays": 2,
    "shards": 3,
    "data": 4, "models": 4, "diffusion": 4,
    "viz": 5, "weights": 5, "judges": 5,
    "training": 6,
    "pipeline": 7,
    "eval": 8, "bench": 8,
    "cli": 9, "jobs": 9,
}


def _modules() -> dict[str, Path]:
    mods = {}
    for top in ("hyperlora_core", "schemas", "jobs"):
        for p in (REPO / top).rglob("*.py"):
            name = ".".join(p.relative_to(REPO).with_suffix("").parts)
            mods[name.removesuffix(".__init__")] = p
    return mods


def _unit(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "hyperlora_core":
        return parts[0]
    return parts[1] if len(parts) > 1 else "core"


def _imports(mods: dict[str, Path]) -> dict[str, set[str]]:
    edges: dict[str, set[str]] = defaultdict(set)
    for mod, path in mods.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                names = [target] + [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                if name in mods and name != mod:
                    edges[mod].add(name)
    return edges


@pytest.fixture(scope="module")
def graph():
    mods = _modules()
    return mods, _imports(mods)


def test_every_unit_has_a_rank(graph):
    mods, _ = graph
    assert {_unit(m) for m in mods} <= set(RANKS), sorted({_unit(m) for m in mods} - set(RANKS))


def test_no_module_imports_a_layer_above_or_beside_it(graph):
    _, edges = graph
    upward = sorted(f"{a} -> {b}" for a, targets in edges.items() for b in targets
                    if _unit(a) != _unit(b) and RANKS[_unit(b)] >= RANKS[_unit(a)])
    assert upward == []


def test_there_is_no_import_cycle_between_modules(graph):
    mods, edges = graph
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            # a package's __init__ importing its own submodules is how re-exports work, not a cycle
            if nxt.startswith(node + "."):
                continue
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for m in sorted(mods):
        if m not in state:
            visit(m, [])
    assert cycles == []


def test_nothing_in_the_core_imports_ray_outside_the_ray_runner(graph):
    mods, _ = graph
    users = []
    for mod, path in mods.items():
        if not mod.startswith("hyperlora_core"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            if any(n == "ray" or n.startswith("ray.") for n in names):
                users.append(mod)
    assert sorted(set(users)) == ["hyperlora_core.pipeline.ray_runner"]


def test_job_scripts_do_not_edit_sys_path_and_jobs_is_not_a_package():
    assert not (REPO / "jobs" / "__init__.py").exists()
    for script in (REPO / "jobs").glob("*.py"):
        assert "sys.path" not in script.read_text(encoding="utf-8"), script.name
