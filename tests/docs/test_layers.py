"""The package's layers point one way and its modules import each other without cycles.

The graph is built from the ``import`` statements of every module of ``pneutele_gym`` (read with ``ast``, so
imports inside functions count too): an edge ``a -> b`` for every module ``b`` of the package that ``a``
names. ``from pkg import name`` is an edge to the submodule ``pkg.name`` when that is a module, else to
``pkg`` (its ``__init__``). The parent packages Python initialises on the way are not edges: importing
``pkg.sub`` while ``pkg/__init__`` runs is how packages are built, not a cycle.

Layers, lowest first (a module may import its own layer and the ones below):

    params, layout, _indices, outputs, ray_tasks, runs -> physics -> scenarios -> control, estimation -> envs,
    policies -> stability -> cli

``pneutele_gym/__init__`` (which registers the environment by name and imports only ``params``) belongs to
the bottom layer.

Inside ``stability`` the rooms have levels of their own (:data:`STABILITY_LEVELS`), lowest first:

    core -> flows | maps | loop -> studies | plot -> cli -> the package's ``__init__`` (its front door)

A room imports its own modules and the rooms of lower levels; rooms of one level (the three drivers; the
studies and the plot) do not import each other. Modules of one folder never form a cycle, not even through
imports made only for type annotations (two modules that name each other are one room cut in two).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = "pneutele_gym"
ROOT = Path(__file__).resolve().parents[2] / PACKAGE

LAYERS: dict[str, int] = {
    "": 0,  # pneutele_gym/__init__
    "params": 0,
    "layout": 0,  # the leaf that declares every array layout by name
    "_indices": 0,  # the index constants generated from the layouts (imports nothing)
    "_kernel_cache": 0,  # numba's cache stamped with the compiled sources' fingerprint (imports nothing)
    "outputs": 0,  # output-path checks of the commands (imports nothing of the package)
    "ray_tasks": 0,  # Ray tasks of the commands (imports nothing of the package)
    "runs": 0,  # where a training run's files live (imports only outputs)
    "physics": 1,
    "scenarios": 2,
    "control": 3,
    "estimation": 3,
    "envs": 4,
    "policies": 4,
    "stability": 5,
    "cli": 6,
}

#: Edges allowed to point up (none: the SMC's observation decoding moved below control/ with the layout module).
#: ``test_allow_list_is_still_needed`` fails when an entry here is no longer used.
ALLOWED_UPWARD: set[tuple[str, str]] = set()


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, ast.Module]:
    return {_module_name(p): ast.parse(p.read_text(encoding="utf-8"), filename=str(p))
            for p in sorted(ROOT.rglob("*.py"))}


def _resolve_relative(module: str, is_package: bool, level: int, target: str | None) -> str:
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join(base + ([target] if target else []))


def _type_checking_only(tree: ast.Module) -> set[int]:
    """ids of the import nodes inside ``if TYPE_CHECKING:`` blocks: annotations only, never executed, so no
    runtime edge (a module may name the type of the object that owns it without importing it)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else test.attr if isinstance(test, ast.Attribute) else ""
            if name == "TYPE_CHECKING":
                skip.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return skip


def import_graph(annotations: bool = False) -> dict[str, set[str]]:
    """Module -> the package modules it imports at run time (imports inside functions included); with
    ``annotations``, also those imported only under ``if TYPE_CHECKING:``."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, tree in mods.items():
        is_pkg = (ROOT.parent / Path(*mod.split("."))).is_dir()
        skip = set() if annotations else _type_checking_only(tree)
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] == PACKAGE:
                        graph[mod].add(alias.name)
            elif isinstance(node, ast.ImportFrom):
                src = node.module if node.level == 0 else _resolve_relative(mod, is_pkg, node.level, node.module)
                if src is None or src.split(".")[0] != PACKAGE:
                    continue
                for alias in node.names:
                    sub = f"{src}.{alias.name}"
                    graph[mod].add(sub if sub in mods else src)
    for mod, targets in graph.items():
        unknown = targets - set(mods)
        assert not unknown, f"{mod} imports {sorted(unknown)}, which are not modules of {PACKAGE}"
    return graph


def layer_of(module: str) -> int:
    parts = module.split(".")
    key = parts[1] if len(parts) > 1 else ""
    assert key in LAYERS, f"{module} belongs to no layer: add its subpackage to LAYERS in {__file__}"
    return LAYERS[key]


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            found = visit(start)
            if found:
                return found
    return None


def test_graph_sees_the_packages_modules_and_their_imports():
    graph = import_graph()
    # a check that reads nothing would pass every test below: the graph must hold known edges
    assert len(graph) > 40
    assert "pneutele_gym.physics.plant" in graph["pneutele_gym.physics.integrator"]
    assert "pneutele_gym.stability.studies.paper_loop" in graph["pneutele_gym.stability.studies.paper"]
    assert "pneutele_gym.stability.core.record" in graph["pneutele_gym.stability.core.accumulator"]


def test_cycle_finder_finds_a_cycle():
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle():
    cycle = _find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_no_module_imports_a_higher_layer():
    bad = sorted((a, b) for a, targets in import_graph().items() for b in targets
                 if layer_of(b) > layer_of(a) and (a, b) not in ALLOWED_UPWARD)
    assert not bad, "imports of a higher layer: " + ", ".join(f"{a} -> {b}" for a, b in bad)


#: Levels of the rooms of ``stability`` (its subpackages; ``cli``, ``plot`` modules; ``""`` its ``__init__``).
STABILITY_LEVELS: dict[str, int] = {
    "core": 0,  # the engine, options, accumulator, estimators, verdict rules, result record, Jacobians
    "flows": 1,
    "maps": 1,
    "loop": 1,  # the drivers, each on the engine
    "studies": 2,
    "plot": 2,  # what is built from the drivers' results
    "cli": 3,
    "": 4,  # pneutele_gym.stability: the front door, re-exporting the public names
}
STABILITY = f"{PACKAGE}.stability"


def _in_stability(module: str) -> bool:
    return module == STABILITY or module.startswith(STABILITY + ".")


def stability_room(module: str) -> str:
    parts = module.split(".")
    room = parts[2] if len(parts) > 2 else ""
    assert room in STABILITY_LEVELS, f"{module} is in no room: add {room!r} to STABILITY_LEVELS in {__file__}"
    return room


def stability_violations(graph: dict[str, set[str]]) -> list[str]:
    """Edges inside ``stability`` that point to a higher level, or across to another room of the same level."""
    bad = []
    for a, targets in graph.items():
        for b in targets:
            if not (_in_stability(a) and _in_stability(b)):
                continue
            ra, rb = stability_room(a), stability_room(b)
            la, lb = STABILITY_LEVELS[ra], STABILITY_LEVELS[rb]
            if lb > la or (lb == la and ra != rb):
                bad.append(f"{a} -> {b}")
    return sorted(bad)


def test_stability_rooms_checker_sees_an_upward_and_a_sideways_edge():
    s = STABILITY
    graph = {f"{s}.core.engine": {f"{s}.loop.twin"}, f"{s}.flows.flow": {f"{s}.maps.iterated_map", f"{s}.core.engine"},
             f"{s}.studies.paper": {f"{s}.flows.flow"}, f"{s}.cli": {f"{s}.studies.paper"}, f"{s}": {f"{s}.cli"}}
    assert stability_violations(graph) == [f"{s}.core.engine -> {s}.loop.twin",
                                           f"{s}.flows.flow -> {s}.maps.iterated_map"]


def test_stability_rooms_point_down():
    graph = import_graph()
    rooms = {stability_room(m) for m in graph if _in_stability(m)}
    assert rooms == set(STABILITY_LEVELS), f"rooms of stability: {sorted(rooms)}"
    bad = stability_violations(graph)
    assert not bad, "imports inside stability that point up or sideways: " + ", ".join(bad)


def folder_cycles(graph: dict[str, set[str]]) -> dict[str, list[str]]:
    """folder -> an import cycle among that folder's own modules (its ``__init__`` included)."""
    folders: dict[str, set[str]] = {}
    for mod in graph:
        is_pkg = any(other.startswith(mod + ".") for other in graph)
        folders.setdefault(mod if is_pkg else mod.rpartition(".")[0], set()).add(mod)
    found = {}
    for folder, members in folders.items():
        cycle = _find_cycle({m: graph[m] & members for m in members})
        if cycle:
            found[folder] = cycle
    return found


#: Folders whose modules still name each other (in annotations only), with why.
#: ``test_folder_allow_list_is_still_needed`` fails when an entry is no longer used.
ALLOWED_FOLDER_CYCLES: set[str] = set()


def test_folder_cycle_finder_sees_a_cycle_inside_a_folder_only():
    graph = {"p": set(), "p.a": {"p.b"}, "p.b": {"p.a"}, "p.c": {"q.d"}, "q": set(), "q.d": {"p.c"}}
    assert folder_cycles(graph) == {"p": ["p.a", "p.b", "p.a"]}
    # the annotation-only imports are seen
    assert sum(map(len, import_graph(annotations=True).values())) > sum(map(len, import_graph().values()))


def test_no_import_cycle_inside_a_folder():
    cycles = {f: c for f, c in folder_cycles(import_graph(annotations=True)).items()
              if f not in ALLOWED_FOLDER_CYCLES}
    assert not cycles, "modules of one folder that import each other: " + "; ".join(
        f"{f}: " + " -> ".join(c) for f, c in sorted(cycles.items()))


def test_folder_allow_list_is_still_needed():
    stale = sorted(ALLOWED_FOLDER_CYCLES - set(folder_cycles(import_graph(annotations=True))))
    assert not stale, f"remove {stale} from ALLOWED_FOLDER_CYCLES: the cycle is gone"


def test_allow_list_is_still_needed():
    graph = import_graph()
    stale = sorted(e for e in ALLOWED_UPWARD if e[1] not in graph.get(e[0], set()))
    assert not stale, f"remove {stale} from ALLOWED_UPWARD: the edge is gone"


def test_library_never_edits_sys_path():
    offenders = []
    for mod, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "path" and isinstance(node.value, ast.Name) \
                    and node.value.id == "sys":
                offenders.append(f"{mod}:{node.lineno}")
            if isinstance(node, ast.ImportFrom) and node.module == "sys" and any(a.name == "path" for a in node.names):
                offenders.append(f"{mod}:{node.lineno}")
    assert not offenders, f"sys.path used in {offenders}"


#: An edit of Python's module search path: a call that changes ``sys.path`` or an assignment to it (in code, or in
#: a string of code handed to a subprocess), or ``site.addsitedir``.
PATH_EDIT = re.compile(r"\bsys\s*\.\s*path\s*"
                       r"(?:\.\s*(?:insert|append|extend|remove|pop|clear)\s*\(|(?:\[[^\]]*\])?\s*\+?=(?!=))"
                       r"|\bsite\s*\.\s*addsitedir\s*\(")
#: The code around the library: run from the repository root (``python -m scripts.bench``, ``python -m
#: agents.train``, pytest with the root's conftest.py), where the root is already first on the path.
AROUND = ("scripts", "agents", "baselines", "tests")


def test_path_edit_finder_sees_calls_assignments_and_strings():
    # written with {sys} and {site} so that this file does not hold what it looks for
    hits = [h.format(sys="sys", site="site") for h in (
        "{sys}.path.insert(0, str(ROOT))", "{sys}.path.append('x')", "{sys}.path[:0] = [d]", "{sys}.path = []",
        "{sys}.path += ['x']", "code = 'import sys; {sys}.path.insert(0, os.getcwd())'", "{site}.addsitedir(d)")]
    misses = ["if d in sys.path:", "print(sys.path)", "n = len(sys.path)", "env['PYTHONPATH'] = d", "sys.path == x"]
    assert all(PATH_EDIT.search(h) for h in hits)
    assert not any(PATH_EDIT.search(m) for m in misses)


def test_scripts_agents_baselines_and_tests_never_edit_sys_path():
    root = ROOT.parent
    files = [p for d in AROUND for p in sorted((root / d).rglob("*.py"))]
    assert len(files) > 60 and root / "scripts" / "__init__.py" in files
    offenders = [f"{p.relative_to(root)}:{text.count(chr(10), 0, m.start()) + 1}" for p in files
                 for text in [p.read_text(encoding="utf-8")] for m in PATH_EDIT.finditer(text)]
    assert not offenders, f"the module search path is edited in {offenders} (run from the root as a module instead)"


def test_library_never_imports_agents_or_baselines():
    offenders = []
    for mod, tree in _modules().items():
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            offenders += [f"{mod}:{node.lineno} imports {n}" for n in names
                          if n.split(".")[0] in ("agents", "baselines")]
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute | ast.Name):
                fname = node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id
                if fname in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant) \
                        and str(node.args[0].value).split(".")[0] in ("agents", "baselines"):
                    offenders.append(f"{mod}:{node.lineno} imports {node.args[0].value}")
    assert not offenders, "; ".join(offenders)


def test_only_imports_under_type_checking_are_left_out():
    tree = ast.parse(
        "from typing import TYPE_CHECKING\n"
        "import pneutele_gym.params\n"
        "if TYPE_CHECKING:\n"
        "    from pneutele_gym.envs.teleop_env import PneumaticTeleopEnv\n"
        "if True:\n"
        "    import pneutele_gym.physics\n"
    )
    skip = _type_checking_only(tree)
    kept = [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom) and id(n) not in skip]
    names = {a.name for n in kept for a in n.names} | {n.module for n in kept if isinstance(n, ast.ImportFrom)}
    assert "pneutele_gym.params" in names and "pneutele_gym.physics" in names
    assert "pneutele_gym.envs.teleop_env" not in names


#: The decorators that compile a function (numba's own and the package's wrappers of it).
COMPILING_DECORATORS = {"njit", "jit", "compiled", "parallel_compiled"}
#: Compiled functions of these subpackages take records (named tuples of arrays) instead of long argument lists.
RECORD_PACKAGES = ("envs", "stability")
#: (Their private kernels too; the public ones of every package are checked by
#: ``test_public_functions_take_few_parameters``.)
MAX_POSITIONAL = 8


def _decorator_name(node: ast.expr) -> str:
    if isinstance(node, ast.Call):
        node = node.func
    if isinstance(node, ast.Attribute):
        return node.attr
    return node.id if isinstance(node, ast.Name) else ""


def compiled_functions(tree: ast.Module) -> list[tuple[str, int, int]]:
    """(name, line, number of positional parameters) of every compiled function defined in ``tree``."""
    return [(n.name, n.lineno, len(n.args.posonlyargs) + len(n.args.args)) for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef) and any(_decorator_name(d) in COMPILING_DECORATORS
                                                     for d in n.decorator_list)]


def test_compiled_function_finder_sees_decorators():
    tree = ast.parse("@njit(cache=True)\ndef a(x, y): pass\n@compiled\ndef b(x): pass\ndef c(x, y, z): pass\n")
    assert compiled_functions(tree) == [("a", 2, 2), ("b", 4, 1)]


def test_compiled_kernels_take_few_positional_arguments():
    mods = _modules()
    seen = 0
    long = []
    for mod, tree in mods.items():
        if mod.split(".")[1:2] and mod.split(".")[1] in RECORD_PACKAGES:
            for name, line, n_args in compiled_functions(tree):
                seen += 1
                if n_args > MAX_POSITIONAL:
                    long.append(f"{mod}.{name} (line {line}): {n_args}")
    assert seen > 30, "the finder missed the compiled kernels"
    assert not long, f"compiled functions with more than {MAX_POSITIONAL} positional parameters: {long}"


TESTS = Path(__file__).resolve().parents[1]
#: Named-tuple methods: public API despite the underscore.
NAMEDTUPLE_API = {"_replace", "_asdict", "_fields", "_make", "_field_defaults"}
#: Private attributes tests still touch, with why: (test file, attribute). ``test_private_allow_list_is_still_needed``
#: fails when an entry is no longer used.
ALLOWED_PRIVATE: set[tuple[str, str]] = {
    # agents.callbacks.LyapunovCallback keeps its evaluation environment private
    ("test_lyapunov_callback.py", "_env"),
    # rl-zoo3's ExperimentManager has no public way to turn a read configuration into what it trains with
    ("test_rl_zoo.py", "_preprocess_hyperparams"),
}


def private_uses(tree: ast.Module) -> list[tuple[str, int]]:
    """(attribute, line) of every private attribute read or written on anything but ``self``/``cls``, directly
    or through ``getattr``/``setattr``/``hasattr``/``delattr`` with a literal name."""

    def private(name: str) -> bool:
        return name.startswith("_") and not name.startswith("__") and name not in NAMEDTUPLE_API

    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and private(node.attr):
            if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                found.append((node.attr, node.lineno))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in ("getattr", "setattr", "hasattr", "delattr") and len(node.args) >= 2 \
                and isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str) \
                and private(node.args[1].value):
            found.append((node.args[1].value, node.lineno))
    return found


def _test_trees() -> dict[str, ast.Module]:
    return {p.name: ast.parse(p.read_text(encoding="utf-8"), filename=str(p)) for p in sorted(TESTS.rglob("*.py"))}


def test_private_use_finder_sees_reads_writes_and_getattr():
    tree = ast.parse("env.unwrapped._x[0] = 1\ny = venv._k\nself._z = 2\nz = getattr(env, '_obs')\n"
                     "r = rec._replace(a=1)\nd = obj.__dict__\n")
    assert sorted(private_uses(tree), key=lambda u: u[1]) == [("_x", 1), ("_k", 2), ("_obs", 4)]


def test_tests_use_no_private_attribute():
    trees = _test_trees()
    assert len(trees) > 20 and "test_layers.py" in trees
    bad = sorted(f"{name}:{line} .{attr}" for name, tree in trees.items() for attr, line in private_uses(tree)
                 if (name, attr) not in ALLOWED_PRIVATE)
    assert not bad, ("tests reach into private attributes (use the public analysis interface: buffers, model, "
                     "drive, get_state / set_state, set_time, observe): " + ", ".join(bad))


def test_private_allow_list_is_still_needed():
    trees = _test_trees()
    used = {(name, attr) for name, tree in trees.items() for attr, _ in private_uses(tree)}
    stale = sorted(ALLOWED_PRIVATE - used)
    assert not stale, f"remove {stale} from ALLOWED_PRIVATE: the test no longer touches it"


#: The longest a function of ``pneutele_gym/stability/`` may be, in lines (``def`` to its last line, docstring
#: included; a nested function counts in its parent and on its own).
MAX_FUNCTION_LINES = 80


def long_functions(tree: ast.Module, limit: int) -> list[tuple[str, int, int]]:
    """(name, line, length) of every function or method in ``tree`` longer than ``limit`` lines."""
    return [(n.name, n.lineno, n.end_lineno - n.lineno + 1) for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef) and n.end_lineno is not None
            and n.end_lineno - n.lineno + 1 > limit]


def test_long_function_finder_counts_docstrings_and_nested_functions():
    body = "\n".join(f"    x{i} = {i}" for i in range(5))
    src = f'def a():\n    """doc\n\n    more doc\n    """\n{body}\n\n\nclass C:\n    def m(self):\n' \
          f'        def inner():\n{body.replace("    ", "            ")}\n        return inner\n'
    tree = ast.parse(src)
    assert long_functions(tree, 9) == [("a", 1, 10)]
    assert sorted(long_functions(tree, 5)) == [("a", 1, 10), ("inner", 15, 6), ("m", 14, 8)]


def test_stability_functions_fit_in_80_lines():
    mods = {m: t for m, t in _modules().items() if _in_stability(m)}
    assert len(mods) > 30, "the finder missed the stability modules"
    long = sorted(f"{m}.{name} (line {line}): {n} lines" for m, tree in mods.items()
                  for name, line, n in long_functions(tree, MAX_FUNCTION_LINES))
    assert not long, f"functions of stability/ longer than {MAX_FUNCTION_LINES} lines (split them by job): {long}"


#: The most parameters a public function takes outside its records (``*args``/``**keywords`` count one each, ``self``
#: and ``cls`` none), compiled kernels included: they group what belongs together into tuples and named tuples,
#: which cost nothing once inlined.
MAX_PUBLIC_PARAMETERS = 8
#: The trees whose public functions are checked: the package and the two command trees that use it.
PARAMETER_TREES = (PACKAGE, "agents", "baselines")
#: Public functions that keep more, each with why. ``test_public_functions_take_few_parameters`` fails when one of
#: them no longer needs it.
LONG_SIGNATURES: dict[str, str] = {}


def parameter_count(fn: ast.FunctionDef) -> int:
    a = fn.args
    n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)
    first = (a.posonlyargs + a.args)[:1]
    return n - (1 if first and first[0].arg in ("self", "cls") else 0)


def public_functions(tree: ast.Module) -> list[tuple[str, ast.FunctionDef]]:
    """(dotted name inside the module, node) of the module's public functions (compiled ones included) and public
    classes' methods."""
    found = [(n.name, n) for n in tree.body if isinstance(n, ast.FunctionDef)]
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef) and not n.name.startswith("_")):
        found += [(f"{cls.name}.{m.name}", m) for m in cls.body if isinstance(m, ast.FunctionDef)]
    return [(name, fn) for name, fn in found if not name.rpartition(".")[2].startswith("_")]


def _tree_modules(top: str) -> dict[str, ast.Module]:
    """Dotted module name -> parsed source of every module under the repository's folder ``top``."""
    repo = ROOT.parent
    return {".".join(p.relative_to(repo).with_suffix("").parts): ast.parse(p.read_text(encoding="utf-8"))
            for p in sorted((repo / top).rglob("*.py"))}


def test_parameter_counter_sees_keywords_and_skips_self():
    tree = ast.parse("def f(a, b=1, *c, d, **e): pass\nclass K:\n    def m(self, x): pass\n"
                     "    def _p(self, a, b, c, d, e, f, g, h, i): pass\n@njit(cache=True)\ndef k(a, b, c): pass\n")
    assert [(name, parameter_count(fn)) for name, fn in public_functions(tree)] == [("f", 5), ("k", 3), ("K.m", 1)]


def test_public_functions_take_few_parameters():
    counts = {f"{m}.{name}": parameter_count(fn) for top in PARAMETER_TREES for m, tree in _tree_modules(top).items()
              for name, fn in public_functions(tree)}
    assert sum(m.startswith("pneutele_gym.stability.") for m in counts) > 50, "the finder missed stability/"
    assert any(m.startswith("agents.") for m in counts) and any(m.startswith("baselines.") for m in counts)
    assert "pneutele_gym.physics.integrator.rk4_period" in counts, "the finder missed the compiled kernels"
    long = sorted(f"{name}: {n}" for name, n in counts.items()
                  if n > MAX_PUBLIC_PARAMETERS and name not in LONG_SIGNATURES)
    assert not long, f"public functions with more than {MAX_PUBLIC_PARAMETERS} parameters: {long}"
    stale = sorted(name for name in LONG_SIGNATURES if counts.get(name, 0) <= MAX_PUBLIC_PARAMETERS)
    assert not stale, f"remove {stale} from LONG_SIGNATURES"
    assert all(reason.strip() for reason in LONG_SIGNATURES.values()), "every allowed long signature names a reason"
