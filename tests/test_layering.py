"""The layers of docs/design.md: every module is named there in one layer, no module imports a
higher layer (so tracker imports nothing from simbench), and no module of either package imports
itself back through others (imports inside functions count too: a lazy import hides a cycle from the
interpreter, not from a reader)."""

import ast
import re
from pathlib import Path

import simbench
import tracker

TRACKER = Path(tracker.__file__).parent
PACKAGES = (TRACKER, Path(simbench.__file__).parent)
DESIGN = Path(__file__).resolve().parents[1] / "docs" / "design.md"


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


def documented_layers(text: str) -> dict[str, int]:
    """{module: layer} from the "## Layers" section of the design document: each "### Layer N: ..."
    heading and the `package/module.py` rows of its table. A module named twice is an error."""
    section = text.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    layers, layer = {}, None
    for line in section.splitlines():
        heading = re.match(r"### Layer (\d+):", line)
        if heading:
            layer = int(heading.group(1))
        row = re.match(r"\| `((?:tracker|simbench)/[\w/]+\.py)` \|", line)
        if row:
            path = Path(row.group(1))
            name = ".".join(path.parts[:-1] if path.name == "__init__.py" else path.with_suffix("").parts)
            assert name not in layers, f"{row.group(1)} is named twice in {DESIGN.name}"
            layers[name] = layer
    return layers


def upward_imports(graph: dict[str, set[str]], layers: dict[str, int]) -> list[str]:
    return sorted(f"{m} (layer {layers[m]}) imports {d} (layer {layers[d]})"
                  for m, deps in graph.items() for d in deps if layers[d] > layers[m])


def _modules_with_code() -> set[str]:
    """The project's modules, less the empty package __init__.py files (no module of their own)."""
    return {_module_name(p, pkg) for pkg in PACKAGES for p in pkg.rglob("*.py")
            if p.read_text(encoding="utf-8").strip()}


def test_layer_parser_and_check_on_a_planted_document():
    doc = ("# x\n\n## Layers\n\n### Layer 1: low\n\n| module | holds |\n|---|---|\n| `tracker/a.py` | a |\n\n"
           "### Layer 2: high\n\n| `simbench/b/__init__.py` | b |\n| `simbench/b/c.py` | c |\n\n## Next\n\n"
           "| `tracker/z.py` | outside the section |\n")
    layers = documented_layers(doc)
    assert layers == {"tracker.a": 1, "simbench.b": 2, "simbench.b.c": 2}
    assert upward_imports({"tracker.a": {"simbench.b.c"}, "simbench.b": {"tracker.a"}, "simbench.b.c": set()},
                          layers) == ["tracker.a (layer 1) imports simbench.b.c (layer 2)"]


def test_the_design_document_names_every_module_and_only_modules():
    layers = documented_layers(DESIGN.read_text(encoding="utf-8"))
    code = _modules_with_code()
    assert not code - layers.keys(), f"modules missing from {DESIGN.name}'s layers: {sorted(code - layers.keys())}"
    assert not layers.keys() - code, f"{DESIGN.name} names modules that do not exist: {sorted(layers.keys() - code)}"


def test_every_tracker_layer_lies_below_every_simbench_layer():
    layers = documented_layers(DESIGN.read_text(encoding="utf-8"))
    assert (max(n for m, n in layers.items() if m.startswith("tracker"))
            < min(n for m, n in layers.items() if m.startswith("simbench")))


def test_no_module_imports_a_higher_layer():
    layers = documented_layers(DESIGN.read_text(encoding="utf-8"))
    # The empty package __init__.py files are in no layer: importing one imports nothing.
    graph = {m: deps & layers.keys() for m, deps in import_graph().items() if m in layers}
    assert upward_imports(graph, layers) == []
