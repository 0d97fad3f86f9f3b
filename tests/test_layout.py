"""The package's shape: the core (`wce_mjx.*` outside `wce_mjx.lab`) is the paper and reads
top to bottom, so its modules import each other only at module level, without a cycle, and
never import the lab (benchmarks, probes, diagnoses, comparisons). Evaluating a trained run
needs its config, world, networks and checkpoints, never the trainers."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "wce_mjx"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> list[tuple[str, bool]]:
    """(imported wce_mjx module, at module level?) for every import in the file; `from
    wce_mjx import x` counts as importing wce_mjx.x where that is a module."""
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            base = node.module
            names = [base]
            for a in node.names:
                sub = f"{base}.{a.name}"
                if (PACKAGE.parent / Path(*sub.split("."))).with_suffix(".py").exists() or (
                        PACKAGE.parent / Path(*sub.split("."))).is_dir():
                    names.append(sub)
        for n in names:
            if n.split(".")[0] == "wce_mjx" and n != "wce_mjx":
                out.append((n, id(node) in top))
    return out


def graph() -> dict[str, list[tuple[str, bool]]]:
    return {module_name(p): imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def is_lab(name: str) -> bool:
    return name == "wce_mjx.lab" or name.startswith("wce_mjx.lab.")


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the directed graph as a path [a, b, ..., a], or None."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(edges.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (c := visit(m)) is not None:
                return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(edges):
        if n not in state and (c := visit(n)) is not None:
            return c
    return None


def test_find_cycle_finds_one_and_only_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"a"}}) == ["a", "a"]


def test_graph_sees_every_kind_of_import(tmp_path, monkeypatch):
    pkg = tmp_path / "wce_mjx"
    (pkg / "lab").mkdir(parents=True)
    for f in ("__init__.py", "a.py", "b.py", "lab/__init__.py", "lab/probe.py"):
        (pkg / f).write_text("")
    (pkg / "a.py").write_text("from wce_mjx import b\nfrom wce_mjx.lab import probe\n"
                              "def f():\n    import wce_mjx.b\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    assert set(imports(pkg / "a.py")) == {("wce_mjx.b", True), ("wce_mjx.lab", True),
                                          ("wce_mjx.lab.probe", True), ("wce_mjx.b", False)}


@pytest.mark.parametrize("lab", [False, True], ids=["core", "whole package"])
def test_no_import_cycle(lab):
    g = graph()
    edges = {m: {n for n, _ in deps if n in g and n != m}
             for m, deps in g.items() if lab or not is_lab(m)}
    assert find_cycle(edges) is None, f"import cycle: {' -> '.join(find_cycle(edges))}"


def test_core_never_imports_the_lab():
    bad = [f"{m} -> {n}" for m, deps in graph().items() if not is_lab(m)
           for n, _ in deps if is_lab(n)]
    assert not bad, f"core modules import the lab: {bad}"


def test_core_imports_its_modules_at_module_level():
    late = sorted({f"{m} -> {n}" for m, deps in graph().items() if not is_lab(m)
                   for n, top in deps if not top})
    assert not late, f"function-local imports of package modules in the core: {late}"


TRAINERS = ("wce_mjx.train", "wce_mjx.ddpg", "wce_mjx.sl")
EVALUATION = ("wce_mjx.evaluate", "wce_mjx.ablate", "wce_mjx.figures")


def reachable(g: dict[str, list[tuple[str, bool]]], start: str) -> dict[str, str]:
    """Every module `start` imports, directly or not -> the module that imports it."""
    seen: dict[str, str] = {}
    todo = [start]
    while todo:
        m = todo.pop()
        for n, _ in g.get(m, ()):
            if n in g and n not in seen and n != start:
                seen[n] = m
                todo.append(n)
    return seen


def test_reachable_follows_imports_of_imports():
    g = {"a": [("b", True)], "b": [("c", False)], "c": [("a", True)], "d": [("a", True)]}
    assert reachable(g, "a") == {"b": "a", "c": "b"}


@pytest.mark.parametrize("module", EVALUATION)
def test_evaluation_imports_no_trainer(module):
    seen = reachable(graph(), module)
    bad = [f"{t} (imported by {seen[t]})" for t in TRAINERS if t in seen]
    assert not bad, f"{module} reaches the trainers: {bad}"


# physics implementations that a run of another implementation must not need: native reaches
# into JAX internals (a JAX upgrade may move them), warp needs its extra; physics.make imports
# the one a world asks for
OPTIONAL_PHYSICS = ("wce_mjx.physics.native", "wce_mjx.physics.mjx_warp")


@pytest.mark.parametrize("module", ["wce_mjx.env", "wce_mjx.train", "wce_mjx.reproduce",
                                    "wce_mjx.evaluate"])
def test_optional_physics_is_imported_only_when_asked_for(module):
    seen = reachable(graph(), module)
    bad = [f"{t} (imported by {seen[t]})" for t in OPTIONAL_PHYSICS if t in seen]
    assert not bad, f"{module} imports an optional physics implementation: {bad}"


def _functions(tree: ast.AST, names: tuple[str, ...]) -> list[ast.FunctionDef]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name in names]


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")),
                         ids=lambda p: str(p.relative_to(PACKAGE)))
def test_every_main_is_a_cli_command_without_a_broad_except(path):
    """A command's `main` builds a `cli.Command` (shared flags, one rule for errors), and no
    main swallows every exception: a broad `except` there must print the traceback."""
    tree = ast.parse(path.read_text())
    for fn in _functions(tree, ("main",)):
        last = fn.body[-1]  # return <a cli.Command>.run(body, argv, ...)
        assert (isinstance(last, ast.Return) and isinstance(last.value, ast.Call)
                and isinstance(last.value.func, ast.Attribute)
                and last.value.func.attr == "run"), f"{path.name}: main does not end in Command.run"
    for fn in _functions(tree, ("main", "_main", "body")):
        for h in [n for n in ast.walk(fn) if isinstance(n, ast.ExceptHandler)]:
            broad = h.type is None or (isinstance(h.type, ast.Name)
                                       and h.type.id in ("Exception", "BaseException"))
            if broad:
                assert "traceback.print_exc" in ast.unparse(h), (
                    f"{path.name}:{h.lineno}: a broad except in a main hides bugs")
