"""The house's shape: every module imports on its own in a fresh interpreter, and no
import circle joins two of rampbench's rooms (packages and top-level modules)."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted([*ROOT.glob("rampbench/**/*.py"), *ROOT.glob("baselines/*.py")])


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in SOURCES}


def imported(path: Path) -> set[str]:
    """The project modules a file imports anywhere in it (function-level and
    type-checking imports included: a circle there is a circle in the design)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        else:
            continue
        found |= {n for n in names if n in MODULES}
    return found


def room(module: str) -> str:
    """rampbench.scenarios.ramp_env -> rampbench.scenarios; baselines.x -> baselines."""
    parts = module.split(".")
    return "baselines" if parts[0] == "baselines" else ".".join(parts[:2])


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def room_edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        for target in imported(path):
            if room(target) != room(name):
                edges.setdefault(room(name), set()).add(room(target))
    return edges


def test_the_walk_finds_a_circle_where_there_is_one():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_joins_two_rooms():
    edges = room_edges()
    assert "rampbench.scenarios" in edges and "rampbench.traffic" in edges  # the walk sees
    assert circles(edges) == []


def test_the_data_flows_one_way_between_the_simulation_rooms():
    """road <- traffic <- scenarios: the road knows no traffic, traffic no scenario."""
    edges = room_edges()
    assert not edges.get("rampbench.road", set()) & {"rampbench.traffic", "rampbench.scenarios"}
    assert "rampbench.scenarios" not in edges.get("rampbench.traffic", set())
    assert "rampbench.agents" not in edges.get("rampbench.features", set())


def third_party_imports() -> list[str]:
    """The outside packages the modules import when they load (the module bodies' import
    statements; those inside functions run later), by top-level name."""
    found: set[str] = set()
    for path in SOURCES:
        body = ast.parse(path.read_text(encoding="utf-8")).body
        for node in [*body, *(n for t in body if isinstance(t, ast.Try) for n in t.body)]:
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module.split(".")[0])
    project = {name.split(".")[0] for name in MODULES}
    return sorted(found - project - set(sys.stdlib_module_names))


def test_every_module_imports_in_a_fresh_interpreter():
    """Each module imports in a process of its own that has none of rampbench loaded, so
    a module cannot lean on another's imports. The processes fork from one server that
    has loaded the outside packages once (torch alone takes two seconds a process);
    where one fails, a plain interpreter says why."""
    import importlib
    import multiprocessing

    assert {"numpy", "torch"} <= set(third_party_imports())  # the walk sees
    names = sorted(n for n in MODULES if not n.endswith(".__main__"))  # not scripts
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(third_party_imports())
    failed = []
    for name in names:
        process = context.Process(target=importlib.import_module, args=(name,))
        process.start()
        process.join(300)
        if process.exitcode != 0:
            failed.append(name)
    why = {name: subprocess.run([sys.executable, "-c", f"import {name}"], capture_output=True,
                                text=True, cwd=ROOT, timeout=300).stderr[-600:]
           for name in failed}  # fmt: skip
    assert not failed, why


def test_the_readme_rooms_table_names_every_package():
    """README's "How it fits together" and the tree agree: every package of rampbench is
    in the table, and every package the table names exists."""
    import re

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    table = text[text.index("| room | package |") : text.index("## Documentation")]
    named = set(re.findall(r"`(rampbench/[a-z_]+/|baselines/)`", table))
    packages = {
        f"{p.parent.relative_to(ROOT).as_posix()}/" for p in ROOT.glob("rampbench/*/__init__.py")
    }
    assert packages | {"baselines/"} == named
