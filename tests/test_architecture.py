"""The package's architecture, checked on its source text (``ast`` and ``tokenize``).

The layers of ``winchocp`` (DEVELOPERS.md, "Layers"):

- *utilities*: the top-level modules ``errors``, ``checks``, ``caching``, ``fileio``;
- ``numerics``: calling CasADi from numpy; imports only the utilities;
- ``models``: imports only the utilities and ``numerics``;
- the solvers ``simulation``, ``thresholds``, ``ocp``: no ``studies``, ``cli``, ``plotting``;
- ``results``: no solver;
- ``validation`` (first-principles checks: the chain of case 2), at the solvers' level:
  models, numerics, simulation, results and the utilities; imported by no one but ``cli``,
  ``plotting`` (and the tests);
- ``studies`` (many runs: outcome maps), above the solvers: no ``cli``, no ``plotting``;
- ``plotting`` and ``cli`` on top, free to import everything.

A subpackage is used from outside only through its ``__init__`` (its public face), no
private name (``_x``) crosses from one layer into another, and the import graph between
layers is acyclic.  Imports inside functions count as much as those at the top of a module.
Every test lists all its violations as ``file:line: what``.

That ``import winchocp`` loads neither matplotlib nor scipy is checked in
``tests/test_api.py`` (``test_import_does_not_load_matplotlib_or_scipy``).
"""
from __future__ import annotations

import ast
import io
import re
import tokenize
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "winchocp"

SUBPACKAGES = ("models", "numerics", "simulation", "thresholds", "ocp", "results", "validation", "studies", "plotting",
               "cli")
UTILITIES = ("errors", "checks", "caching", "fileio", "interrupts")
SOLVERS = ("simulation", "thresholds", "ocp")
ROOT_LAYER, MAIN_LAYER = "package root", "__main__"
LAYERS = ("utilities",) + SUBPACKAGES + (ROOT_LAYER, MAIN_LAYER)

#: layer -> the layers it must not import (beyond these, the graph must stay acyclic)
FORBIDDEN = {
    "utilities": set(LAYERS) - {"utilities"},
    "numerics": set(LAYERS) - {"numerics", "utilities"},
    "models": set(LAYERS) - {"models", "utilities", "numerics"},
    "results": set(SOLVERS) | {"studies", "validation"},
    **{solver: {"studies", "cli", "plotting", "validation"} for solver in SOLVERS},
    # first-principles checks (the chain of case 2): at the solvers' level, used by the
    # interfaces and the tests only
    "validation": set(LAYERS) - {"validation", "utilities", "numerics", "models", "simulation", "results"},
    "studies": {"cli", "plotting", "validation"},
    "plotting": set(),
    "cli": set(),
    ROOT_LAYER: {"validation"},
    MAIN_LAYER: {"validation"},
}

#: (importing module, imported module) -> why it may bypass the imported subpackage's __init__
PUBLIC_FACE_EXCEPTIONS: dict[tuple[str, str], str] = {}

#: the one module allowed to compare method names ("idas", "cvodes")
METHODS_MODULE = "winchocp/numerics/methods.py"
METHOD_NAMES = {"idas", "cvodes"}

MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80


# -- the package's modules and their imports ---------------------------------------------
@dataclass
class Module:
    path: Path
    name: str  # dotted, e.g. winchocp.simulation.driver
    is_package: bool
    source: str
    tree: ast.Module = field(repr=False)

    @property
    def rel(self) -> str:
        return self.path.relative_to(ROOT).as_posix()

    @property
    def layer(self) -> str:
        return layer_of(self.name)


@dataclass
class Import:
    module: Module  # the importing module
    line: int
    target: str  # the imported module, dotted
    name: str | None  # the imported name (None: the module itself)
    text: str  # the import as written

    @property
    def where(self) -> str:
        return f"{self.module.rel}:{self.line}"

    @property
    def statement(self) -> str:
        return " ".join(self.text.split())


def layer_of(dotted: str) -> str:
    parts = dotted.split(".")
    if len(parts) == 1:
        return ROOT_LAYER
    if parts[1] in SUBPACKAGES:
        return parts[1]
    if parts[1] in UTILITIES:
        return "utilities"
    if parts[1] == "__main__":
        return MAIN_LAYER
    return f"no layer ({parts[1]})"


def load_modules() -> dict[str, Module]:
    modules = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts = parts[:-1]
        source = path.read_text(encoding="utf-8")
        name = ".".join(parts)
        modules[name] = Module(path, name, is_package, source, ast.parse(source, filename=str(path)))
    return modules


MODULES = load_modules()


def _imports_of(module: Module) -> list[Import]:
    """Every import of a winchocp module in ``module`` (top level and inside functions)."""
    package = module.name if module.is_package else module.name.rpartition(".")[0]
    found = []
    for node in ast.walk(module.tree):
        text = ast.get_source_segment(module.source, node) if isinstance(node, (ast.Import, ast.ImportFrom)) else ""
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "winchocp":
                    found.append(Import(module, node.lineno, alias.name, None, text))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + (node.module.split(".") if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "winchocp":
                continue
            for alias in node.names:
                submodule = f"{target}.{alias.name}"
                if submodule in MODULES:  # `from . import driver`: the module itself
                    found.append(Import(module, node.lineno, submodule, None, text))
                else:
                    found.append(Import(module, node.lineno, target, alias.name, text))
        elif (isinstance(node, ast.Call) and isinstance(node.func, (ast.Name, ast.Attribute))
              and getattr(node.func, "id", getattr(node.func, "attr", "")) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            target = _dynamic_target(module, package, node)
            if target and target.split(".")[0] == "winchocp":
                found.append(Import(module, node.lineno, target, None, ast.get_source_segment(module.source, node)))
    return found


def _dynamic_target(module: Module, package: str, call: ast.Call) -> str | None:
    """The module of ``import_module("winchocp.x")`` or ``import_module(".x", __name__)``
    (importlib takes the anchor as a package); None where it is not written out."""
    name = call.args[0].value
    if not name.startswith("."):
        return name
    anchor = call.args[1] if len(call.args) > 1 else None
    if not isinstance(anchor, ast.Name) or anchor.id not in ("__name__", "__package__"):
        return None
    base = (module.name if anchor.id == "__name__" else package).split(".")
    dots = len(name) - len(name.lstrip("."))
    base = base[: len(base) - (dots - 1)]
    return ".".join(base + [name.lstrip(".")]) if name.lstrip(".") else ".".join(base)


IMPORTS = [imp for module in MODULES.values() for imp in _imports_of(module)]


def _report(title: str, violations: list[str]) -> str:
    return f"{len(violations)} {title}:\n  " + "\n  ".join(violations)


def test_the_package_is_found():
    assert len(MODULES) > 30 and "winchocp.simulation" in MODULES, sorted(MODULES)
    assert IMPORTS, "no import of a winchocp module was recognised"


# -- (a) private names stay in their layer -----------------------------------------------
def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_private_name_crosses_a_layer():
    """No module imports a name ``_x`` (or reads ``module._x``) from another layer."""
    bad = []
    for imp in IMPORTS:
        if imp.name and _is_private(imp.name) and layer_of(imp.target) != imp.module.layer:
            bad.append(f"{imp.where}: {imp.module.layer} imports {imp.name} from {imp.target}")
    for module in MODULES.values():  # `from ..thresholds import solve` ... `solve._Solve`
        bound = {}
        for imp in (i for i in IMPORTS if i.module is module and i.name is None):
            bound[imp.target.rpartition(".")[2]] = imp.target
        for node in ast.walk(module.tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in bound and _is_private(node.attr)
                    and layer_of(bound[node.value.id]) != module.layer):
                bad.append(f"{module.rel}:{node.lineno}: {module.layer} uses "
                           f"{bound[node.value.id]}.{node.attr}")
    assert not bad, _report("private names used across layers", sorted(set(bad)))


# -- (b) a subpackage is used through its public face ------------------------------------
def test_subpackages_are_used_through_their_init():
    """From outside a subpackage only ``from ..sub import name`` (its ``__init__``)."""
    past: dict[tuple[str, str], list[str]] = {}  # (file:line, module) -> names imported from it
    for imp in IMPORTS:
        layer = layer_of(imp.target)
        if layer not in SUBPACKAGES or layer == imp.module.layer or imp.target == f"winchocp.{layer}":
            continue
        if (imp.module.name, imp.target) in PUBLIC_FACE_EXCEPTIONS:
            continue
        past.setdefault((imp.where, imp.target), []).append(imp.name or "")
    bad = []
    for (where, target), names in past.items():
        what = ", ".join(n for n in names if n) + f" from {target}" if any(names) else f"the module {target}"
        bad.append(f"{where}: imports {what} (not through winchocp.{layer_of(target)})")
    assert not bad, _report("imports past a subpackage's __init__", bad)


# -- (c) the layer order ------------------------------------------------------------------
def _layer_edges() -> dict[tuple[str, str], list[Import]]:
    edges: dict[tuple[str, str], list[Import]] = {}
    for imp in IMPORTS:
        a, b = imp.module.layer, layer_of(imp.target)
        if a != b:
            edges.setdefault((a, b), []).append(imp)
    return edges


def test_every_module_belongs_to_a_layer():
    bad = [f"{m.rel}:1: {m.layer}" for m in MODULES.values() if m.layer not in LAYERS]
    assert not bad, _report("modules outside the layers", bad)


def test_layers_import_only_what_is_below_them():
    bad = []
    for (a, b), imports in sorted(_layer_edges().items()):
        if b in FORBIDDEN.get(a, set()):
            bad += [f"{imp.where}: {a} imports {b}: {imp.statement}" for imp in imports]
    assert not bad, _report("imports against the layer order", bad)


def _strongly_connected(nodes, edges) -> list[list[str]]:
    """Tarjan's components of the directed graph ``edges`` (pairs), largest first."""
    succ = {n: sorted({b for a, b in edges if a == n}) for n in nodes}
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in succ[v]:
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
            out.append(sorted(comp))

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return sorted(out, key=len, reverse=True)


def test_the_layer_graph_is_acyclic():
    edges = _layer_edges()
    nodes = {n for edge in edges for n in edge}
    cycles = [c for c in _strongly_connected(nodes, edges) if len(c) > 1]
    bad = []
    for comp in cycles:
        for (a, b), imports in sorted(edges.items()):
            if a in comp and b in comp:
                bad += [f"{imp.where}: {a} -> {b} (cycle {' / '.join(comp)}): {imp.statement}" for imp in imports]
    assert not bad, _report("imports on a cycle of layers", bad)


# -- (d) sizes ------------------------------------------------------------------------------
def test_modules_and_functions_are_short():
    bad = []
    for module in MODULES.values():
        lines = len(module.source.splitlines())
        if lines > MAX_MODULE_LINES:
            bad.append(f"{module.rel}:1: module of {lines} lines (at most {MAX_MODULE_LINES})")
        for node in ast.walk(module.tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1  # the def line to the last line
                if length > MAX_FUNCTION_LINES:
                    bad.append(f"{module.rel}:{node.lineno}: def {node.name} of {length} lines "
                               f"(at most {MAX_FUNCTION_LINES})")
    assert not bad, _report("modules or functions too long", bad)


# -- (e) method names are compared in one place -----------------------------------------
def _method_constant(node) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.lower() in METHOD_NAMES:
        return node.value
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        for element in node.elts:
            if _method_constant(element):
                return _method_constant(element)
    return None


def test_method_names_are_compared_only_in_numerics_methods():
    bad = []
    for module in MODULES.values():
        if module.rel == METHODS_MODULE:
            continue
        for node in ast.walk(module.tree):
            if isinstance(node, ast.Compare):
                operands = [node.left, *node.comparators]
                if any(_method_constant(o) for o in operands):
                    bad.append(f"{module.rel}:{node.lineno}: {ast.get_source_segment(module.source, node)}")
            elif isinstance(node, ast.MatchValue) and _method_constant(node.value):
                bad.append(f"{module.rel}:{node.lineno}: case {node.value.value!r}")
    assert not bad, _report(f"comparisons of a method name outside {METHODS_MODULE}", bad)


# -- (f) comments and docstrings explain the code, not its history ---------------------------
#: narration of how the code came about; technical uses ("found by Newton", "is used to")
#: are left alone
HISTORY = [
    re.compile(r"\baudit", re.I),
    re.compile(r"\ba\s+review", re.I),
    re.compile(r"\breviewer", re.I),
    re.compile(r"\bw(?:as|ere)\s+seen\b", re.I),
    re.compile(r"\bsessions?\b", re.I),
    re.compile(r"\bfound\s+by\s+(?:an?\s+)?(?:audit|review|fuzz|independent|inspection|test|user|chance)", re.I),
    re.compile(r"\bfuzz", re.I),
    re.compile(r"\bbefore\s+this\s+change", re.I),
]
USED_TO = re.compile(r"\b(\w+)\s+used\s+to\s", re.I)
#: "... is used to compute" is technical; "it used to report" is history
PASSIVE = {"is", "are", "was", "were", "be", "been", "being", "get", "gets", "got", "getting", "not"}


def _history_matches(text: str):
    """Start offsets of the narrative phrases in ``text``."""
    for pattern in HISTORY:
        for match in pattern.finditer(text):
            yield match.start()
    for match in USED_TO.finditer(text):
        if match.group(1).lower() not in PASSIVE:
            yield match.start(1)


def _documentation(module: Module):
    """(first line, text) of every comment and docstring (a string standing as a statement)."""
    for token in tokenize.generate_tokens(io.StringIO(module.source).readline):
        if token.type == tokenize.COMMENT:
            yield token.start[0], token.string
    for node in ast.walk(module.tree):
        if (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)):
            yield node.value.lineno, node.value.value


def test_comments_and_docstrings_tell_no_history():
    bad = []
    for module in MODULES.values():
        lines = module.source.splitlines()
        for first, text in _documentation(module):
            for start in sorted(set(_history_matches(text))):
                line = first + text[:start].count("\n")
                bad.append(f"{module.rel}:{line}: {lines[line - 1].strip()}")
    assert not bad, _report("comments or docstrings telling the code's history", sorted(set(bad)))


# -- (g) no references outside the repository ---------------------------------------------
SCANNED = ["winchocp", "tests", "benchmarks", "docs", "cases", "README.md", "DEVELOPERS.md", "pyproject.toml"]
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".json", ".c", ".h", ".cfg", ".ini", ".rst", ".csv",
                 ".yml", ".yaml", ".sh", ".tex", ".html", ".css", ".js"}
SKIPPED_DIRS = {"__pycache__", "_build", ".ipynb_checkpoints"}
# split so that this file does not match itself
OUTSIDE = [re.compile(re.escape(s)) for s in ("physics" + ".md", ".." + "/shared", "/wo" + "rk/", "seed" + "/")]


def _scanned_files():
    for entry in SCANNED:
        path = ROOT / entry
        if path.is_file():
            yield path
        elif path.is_dir():
            for file in sorted(path.rglob("*")):
                if (file.is_file() and file.suffix in TEXT_SUFFIXES
                        and not SKIPPED_DIRS.intersection(file.relative_to(ROOT).parts)):
                    yield file


def test_nothing_refers_outside_the_repository():
    bad = []
    for file in _scanned_files():
        try:
            text = file.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            for pattern in OUTSIDE:
                if pattern.search(line):
                    bad.append(f"{file.relative_to(ROOT).as_posix()}:{number}: {line.strip()[:160]}")
                    break
    assert not bad, _report("references to files outside the repository", bad)


@pytest.mark.parametrize("rule", ["utilities", "numerics", "models", "results", "validation", "studies",
                                  *SOLVERS])
def test_forbidden_layers_are_known_layers(rule):
    """The table above names only real layers (a typo would silently allow an import)."""
    assert FORBIDDEN[rule] <= set(LAYERS)
