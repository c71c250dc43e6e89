"""The project's layout (issue 18): offshore and nearshore never import each other, no solver
package (offshore, nearshore, coupling) imports cases (the checks, the stages and the CLI live
there and drive the library), and no import cycle among the modules. Every import counts,
those inside functions too: a lazy import still ties the modules together. And no function
reads a global its module does not define (code moved between modules loses helpers)."""
import ast
import builtins
import dis
import importlib
import inspect
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGES = ("offshore", "nearshore", "coupling", "cases")
SOLVERS = ("offshore", "nearshore", "coupling")


def _modules():
    mods = {}
    for pk in PACKAGES:
        for f in sorted((ROOT / pk).rglob("*.py")):
            parts = f.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = f
    return mods


def _targets(name, path, node, mods):
    """The project modules an import statement of module ``name`` names."""
    if isinstance(node, ast.ImportFrom):
        if node.level:
            pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
            pkg = pkg[:len(pkg) - (node.level - 1)]
            base = ".".join(pkg + ([node.module] if node.module else []))
        else:
            base = node.module or ""
        names = [base] + [f"{base}.{a.name}" for a in node.names]
    else:
        names = [a.name for a in node.names]
    out = set()
    for m in names:
        while m and m not in mods:
            m = m.rpartition(".")[0]
        if m and m != name:
            out.add(m)
    return out


def import_graph():
    """{module: set of project modules it imports} over the four packages."""
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                deps |= _targets(name, path, node, mods)
        graph[name] = deps
    return graph


def cycles(graph):
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _top(m):
    return m.split(".")[0]


def test_no_solver_package_imports_cases():
    graph = import_graph()
    up = sorted((a, b) for a, deps in graph.items() for b in deps
                if _top(a) in SOLVERS and _top(b) == "cases")
    assert not up, f"solver modules import cases: {up}"


def test_offshore_and_nearshore_never_import_each_other():
    graph = import_graph()
    cross = sorted((a, b) for a, deps in graph.items() for b in deps
                   if {_top(a), _top(b)} == {"offshore", "nearshore"})
    assert not cross, f"offshore <-> nearshore imports: {cross}"


def test_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 60            # the walk found the project's modules (86 today)
    assert not cycles(graph), f"import cycles: {cycles(graph)}"


def test_the_layout_check_sees_a_cycle_and_an_arrow_up():
    """The checks themselves can fail: a cycle and an arrow up added to a copy of the graph."""
    graph = {k: set(v) for k, v in import_graph().items()}
    graph["nearshore.distributed"].add("nearshore.model")       # model imports distributed
    # the component holds every module on the loop (balance_round imports distributed too)
    assert any({"nearshore.distributed", "nearshore.model"} <= set(c) for c in cycles(graph))
    graph["coupling.inflow"].add("cases.scene")
    up = [(a, b) for a, deps in graph.items() for b in deps
          if _top(a) in SOLVERS and _top(b) == "cases"]
    assert ("coupling.inflow", "cases.scene") in up


def _codes(code):
    """A code object and every code object nested in it (inner functions, comprehensions)."""
    yield code
    for c in code.co_consts:
        if inspect.iscode(c):
            yield from _codes(c)


def _functions(mod):
    """(name, function) of the functions and methods written in ``mod``'s own file."""
    path = getattr(mod, "__file__", None)
    for name, obj in vars(mod).items():
        members = [(name, obj)]
        if inspect.isclass(obj) and obj.__module__ == mod.__name__:
            members = [(f"{name}.{k}", v) for k, v in vars(obj).items()]
        for label, f in members:
            f = f.__func__ if isinstance(f, (staticmethod, classmethod)) else f
            f = f.fget if isinstance(f, property) else f
            if inspect.isfunction(f) and f.__code__.co_filename == path:
                yield label, f


def unresolved_globals(module_name):
    """(function, name) for every global a function of the module reads that neither the
    module nor the builtins define: a helper lost when code moved between modules (a
    `sojo validate` check read `_row` after its definition had been cut)."""
    mod = importlib.import_module(module_name)
    known = vars(mod)
    out = []
    for label, f in _functions(mod):
        for code in _codes(f.__code__):
            for ins in dis.get_instructions(code):
                if ins.opname == "LOAD_GLOBAL" and ins.argval not in known \
                        and not hasattr(builtins, ins.argval):
                    out.append((label, ins.argval))
    return out


def test_no_function_reads_a_global_its_module_lacks():
    missing = {m: unresolved_globals(m) for m in sorted(_modules())}
    missing = {m: v for m, v in missing.items() if v}
    assert not missing, f"functions read undefined globals: {missing}"


def scene_takers(package):
    """(module, function) of the functions and methods of ``package`` with a parameter named
    ``scene``: a solver or the coupling reading a cases.scene.Scene by duck typing."""
    out = []
    for m in sorted(_modules()):
        if _top(m) != package:
            continue
        for label, f in _functions(importlib.import_module(m)):
            if "scene" in inspect.signature(f).parameters:
                out.append((m, label))
    return out


def test_the_solvers_and_the_coupling_take_typed_inputs_not_a_scene():
    # the hand-over reads coupling.site's HandoverSite (cases.handover_site builds it), the
    # boundary sampler a HandoverLine; the scene stays in cases
    for pk in SOLVERS:
        assert scene_takers(pk) == [], pk
    assert ("cases.handover_site", "handover_site") in scene_takers("cases")
