"""The dependency direction of DESIGN.md: tracker imports nothing from simbench, and no module of
either package imports itself back through others (imports inside functions count too: a lazy
import hides a cycle from the interpreter, not from a reader)."""

import ast
from pathlib import Path

import simbench
import tracker

TRACKER = Path(tracker.__file__).parent
PACKAGES = (TRACKER, Path(simbench.__file__).parent)


def test_no_tracker_module_imports_simbench():
    offenders = []
    for path in sorted(TRACKER.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{path.name}: {n}" for n in names if n == "simbench" or n.startswith("simbench.")]
    assert not offenders, offenders


def _module_name(path: Path, package: Path) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """{module: the project modules it imports}. `from package import submodule` depends on the
    submodule, not on the package's __init__ (which the interpreter runs first either way)."""
    paths = {_module_name(p, pkg): p for pkg in PACKAGES for p in sorted(pkg.rglob("*.py"))}
    graph = {}
    for name, path in paths.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                subs = {f"{node.module}.{a.name}" for a in node.names} & paths.keys()
                deps.update(subs or {node.module})
        graph[name] = {d for d in deps if d in paths and d != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_cycle_finder_finds_a_planted_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_sees_lazy_imports():
    graph = import_graph()
    # tracker.image_problem imports the objective at module level; simbench.oracle imports the
    # feature stream only inside a function: both are edges.
    assert "tracker.objective" in graph["tracker.image_problem"]
    assert "tracker.feature_stream" in graph["simbench.oracle"]


def test_no_import_cycles():
    assert cycles(import_graph()) == []
