"""The package's import graph has no circle: every `import` and `from ... import` of a module in
ssct_drjit/, at module level or inside a function, read from the source (nothing is imported)."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "ssct_drjit"


def modules() -> dict[str, Path]:
    """Dotted module name -> file, for every .py file of the package (packages by __init__.py)."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the package's modules it imports (a name imported from a package counts as its
    submodule when there is one; a module's own package, run first by Python, is not an edge)."""
    graph = {}
    for name, path in mods.items():
        here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module else []))
                targets |= {f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names}
        graph[name] = set()
        for t in targets:
            while t and t not in mods:
                t = t.rpartition(".")[0]
            if t and t != name:
                graph[name].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The circles of a graph: its strongly connected components of two or more nodes (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while not comp or comp[-1] != v:
                comp.append(stack.pop())
                on.discard(comp[-1])
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_package_imports_form_no_circle():
    graph = import_graph(modules())
    assert "ssct_drjit.sweeps.rows" in graph["ssct_drjit.sweeps.cluster"]       # the graph sees imports
    found = cycles(graph)
    assert not found, "import circles: " + "; ".join(
        " <-> ".join(f"{m} (imports {', '.join(sorted(graph[m] & set(c)))})" for m in c) for c in found)


def test_the_check_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


MAX_MODULE_LINES = 450


def test_no_module_is_over_the_line_limit():
    long = {name: n for name, path in modules().items()
            if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by job): {long}"


def method_files() -> dict[str, Path]:
    """Method name -> its own file: every trace/ module that declares a string `NAME`."""
    out = {}
    for path in (PACKAGE / "trace").glob("*.py"):
        for node in ast.parse(path.read_text()).body:
            if (isinstance(node, ast.Assign) and [getattr(t, "id", None) for t in node.targets] == ["NAME"]
                    and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)):
                out[node.value.value] = path
    return out


def string_comparisons(tree, names: set[str]) -> list[tuple[int, str]]:
    """(line, name) of every comparison (==, !=, in, not in) with a literal in `names`, alone or
    in a literal tuple, list or set."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for side in [node.left, *node.comparators]:
                elts = side.elts if isinstance(side, (ast.Tuple, ast.List, ast.Set)) else [side]
                found += [(node.lineno, e.value) for e in elts
                          if isinstance(e, ast.Constant) and isinstance(e.value, str) and e.value in names]
    return found


def test_no_method_name_is_compared_as_a_string_outside_its_file():
    """Code outside a method's own file asks the method's record (`trace.methods`), not its name."""
    own = method_files()
    assert {"ssct", "sssr"} <= set(own), own              # the check sees the methods
    bad = []
    for name, path in modules().items():
        for line, method in string_comparisons(ast.parse(path.read_text()), set(own)):
            if path != own[method]:
                bad.append(f"{path.relative_to(PACKAGE.parent)}:{line} compares '{method}'")
    assert not bad, "method names compared as strings: " + "; ".join(bad)


def test_the_string_check_finds_a_comparison():
    tree = ast.parse("if p.method == 'sssr' or m in ('ssct', 'x'): pass\nk = 'sssr'")
    assert sorted(string_comparisons(tree, {"ssct", "sssr"})) == [(1, "ssct"), (1, "sssr")]


def test_the_layout_file_names_every_module_and_no_other():
    """ssct_drjit/README.md (one line per file) names each module as `path.py`, and only those."""
    import re
    text = (PACKAGE / "README.md").read_text()
    named = set(re.findall(r"`([a-z_/]+\.py)`", text)) - {"tests/test_imports.py"}
    files = {str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")}
    assert not files - named, f"ssct_drjit/README.md does not name: {sorted(files - named)}"
    assert not named - files, f"ssct_drjit/README.md names files that do not exist: {sorted(named - files)}"


# The stages in data-flow order: a module imports only from its own unit and the units before it.
STAGES = ("base", "optics", "scenes", "gbuffer", "probe", "prefilter", "trace", "reference", "testing",
          "measure", "preflight", "pipeline", "paths", "outside", "sweeps", "report", "ci", "runpage",
          "cli", "__init__")


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def upward(graph: dict[str, set[str]]) -> list[str]:
    """'a -> b' for every import from a unit later in STAGES (at module level or in a function)."""
    rank = {u: i for i, u in enumerate(STAGES)}
    return sorted(f"{a} -> {b}" for a, bs in graph.items() for b in bs
                  if rank[_unit(b)] > rank[_unit(a)])


def test_imports_run_down_the_stages():
    graph = import_graph(modules())
    assert {_unit(m) for m in graph} <= set(STAGES), sorted({_unit(m) for m in graph} - set(STAGES))
    assert not upward(graph), "imports that run up the stages: " + "; ".join(upward(graph))


def test_the_stage_check_finds_an_upward_import():
    assert upward({"ssct_drjit.base.x": {"ssct_drjit.trace.y"}, "ssct_drjit.trace.y": set()}) == [
        "ssct_drjit.base.x -> ssct_drjit.trace.y"]


def test_at_most_eight_modules_at_the_package_root():
    root = sorted(p.name for p in PACKAGE.glob("*.py") if p.name != "__init__.py")
    assert len(root) <= 8, root


def test_no_filter_name_is_compared_as_a_string_outside_the_pre_filter_stage():
    """Code outside prefilter/ (where each filter declares its record) and the numpy twins in
    testing/ asks the filter records (`prefilter.question`, a record's rank or label), not names."""
    from ssct_drjit.prefilter import PREFILTERS
    names = set(PREFILTERS)
    assert {"mip", "gaussian"} <= names
    own = {PACKAGE / "prefilter", PACKAGE / "testing"}
    bad = []
    for name, path in modules().items():
        if path.parent in own:
            continue
        for line, flt in string_comparisons(ast.parse(path.read_text()), names):
            bad.append(f"{path.relative_to(PACKAGE.parent)}:{line} compares '{flt}'")
    assert not bad, "filter names compared as strings: " + "; ".join(bad)
