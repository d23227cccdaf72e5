"""The structure of the source tree, measured from its imports and its syntax tree.

Run: ``.venv/bin/python scripts/structure.py [--root DIR]`` prints, for the ``dualdob/`` tree
under ``DIR`` (default: this checkout):

* the arrows between packages (every ``dualdob.*`` import, function-level ones counted, relative
  imports resolved), and how many are carried by function-level imports only;
* the function-level imports: how many, of dualdob modules and of others, how many are of the
  heavy optional packages (:data:`HEAVY_IMPORTS`), and how many of the others are declared
  deferred (a ``# deferred:`` comment on the import or directly above it: counted for the
  ``--before`` revisions, whose rule took such a comment as the reason);
* the cycles: between packages (the arrows above) and between modules (module-level imports,
  the ones that run at import time);
* the functions over 80 lines;
* the CLI command functions (``cli/cmd_*.py``, decorated by click) with the most lines and with
  the most parameters;
* string subscripts and ``.get("...")`` calls on design documents outside the record's own
  modules: a subscript whose key is a top-level key of ``design.json`` (the fields of the
  ``DesignRecord`` dataclass in ``designdoc.py``; in a tree without it, the keys of the dict
  literals that ``design_document`` and ``goals_report`` return) on a design document, and any
  subscript chained on one of those, in a module other than ``tuning/designio.py``,
  ``tuning/goalsreport.py`` and ``designfile.py``. A design document is a value read as JSON
  (``json.load``/``json.loads``) or made by ``to_json``, ``design_document`` or ``goals_report``,
  a name bound from one, or a name that says it is one (``doc``, ``document``, ``design_json``,
  ``*_doc``); a dict that merely shares a key (a check's ``detail``, the constraint table, the
  grid's segments) is not. The key set is read from the same tree, so a renamed key is followed.
  ``--list`` prints each counted access with its line.
* the ``raise`` statements outside ``dualdob/cli/`` whose string literals name a command-line flag
  (``--band``, ``--crossover-a``): the domain and app name an option by its field and the CLI
  words it with its flag (:mod:`dualdob.cli.optionnames`);
* the string constants outside ``dualdob/cli/`` (docstrings aside) that name a flag: the same rule
  for warnings and the texts returned as data.

``--docs docs/DESIGN.md --before REV`` writes the figures of ``git archive REV`` and of this
checkout between the ``<!-- structure:begin -->`` and ``<!-- structure:end -->`` markers.

The scanner (:func:`imports_in`, :func:`module_name`, :func:`package_of`) is the one
``tests/test_layers.py`` checks the layers with.
"""

from __future__ import annotations

import argparse
import ast
import functools
import re
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: package -> layer; every package is the folder of the same dotted path (``dualdob.loops`` is ``dualdob/loops/``)
PACKAGES = {"dualdob": "core", "dualdob.data": "core", "dualdob.loops": "domain", "dualdob.sysid": "domain",
            "dualdob.sim": "domain", "dualdob.firmware": "domain", "dualdob.tuning": "domain", "dualdob.excite": "domain",
            "dualdob.app": "app", "dualdob.fleet": "app", "dualdob.cli": "cli"}
#: The modules that write and read design.json: indexing the document there is the record's own business.
RECORD_MODULES = {"dualdob/tuning/designio.py", "dualdob/tuning/goalsreport.py", "dualdob/designfile.py"}
#: ``python -m dualdob`` starts the CLI: the one sanctioned upward import, left out of the cycles.
ENTRY_POINTS = {"dualdob/__main__.py"}
LONG_FUNCTION_LINES = 80
DEFERRED = "# deferred:"
#: The modules a function may import, each with the reason it waits: heavy packages (a tenth of a
#: second or more after what a command has already loaded) that only some runs need, and dualdob's
#: own modules that stand for one of them. Every other import is at module level, the cheap
#: third-party ones too (cvxpy, h5py, scipy.io, pyuff, cmsisdsp: under a tenth of a second after
#: scipy); tests/test_layers.py holds the rule, bench/results/bench_imports.txt every figure.
HEAVY_IMPORTS: dict[str, str] = {
    "dask": "the fleet's cluster, only for `fleet run`",
    "distributed": "the fleet's cluster, only for `fleet run`",
    "numba": "the compiled simulation kernel, only for long simulations",
    "dualdob.sim.compiled": "dualdob's numba kernel",
    "matplotlib": "figures, only for --plot and the report",
    "control": "python-control (with its matplotlib), only for the continuous-time checks",
    "dualdob.loops.closedloop": "python-control's interconnections (as `control`)",
    "dualdob.loops.analysis": "the analysis on python-control (as `control`)",
    "dualdob.app.plan": "the experiment planner on the identification stack (scipy.signal), only for excite --plan "
                        "and --shape-rule d-optimal",
    "scipy.signal": "with the scipy.stats it imports; `dualdob excite` runs without it (its 1 s target: "
                    "bench/results/bench_excite.txt)",
}


def is_heavy(module: str) -> bool:
    """``module`` is one of :data:`HEAVY_IMPORTS` or inside one.

    Examples
    --------
    >>> is_heavy("matplotlib.pyplot"), is_heavy("scipy.linalg")
    (True, False)
    """
    return any(module == h or module.startswith(h + ".") for h in HEAVY_IMPORTS)


@dataclass(frozen=True)
class Import:
    """One imported module of one import statement.

    Attributes
    ----------
    module : str
        Absolute dotted name (relative imports resolved; ``from dualdob import sim`` is ``dualdob.sim``).
    line, end_line : int
        Lines of the statement [1-based].
    local : bool
        Inside a function (runs when the function is called, not when the module is imported).
    deferred : bool
        Declared deferred: ``# deferred:`` on the statement's lines or on the comment lines directly
        above the block of import statements it belongs to.
    """

    module: str
    line: int
    end_line: int
    local: bool
    deferred: bool


def package_of(module: str) -> str:
    """The package (a key of ``PACKAGES``) a ``dualdob.*`` module belongs to
    (``dualdob.loops.algebra`` -> ``dualdob.loops``, ``dualdob.lti`` -> ``dualdob``)."""
    head = ".".join(module.split(".")[:2])
    return head if head in PACKAGES else "dualdob"


def module_name(path: Path, root: Path = ROOT) -> str:
    """The dotted module name of a source file, from its path under ``root``."""
    parts = [p for p in path.relative_to(root).with_suffix("").parts if p != "__init__"]
    return ".".join(parts)


def sources(root: Path = ROOT) -> list[Path]:
    """The source files of the package tree ``root/dualdob``."""
    return sorted((root / "dualdob").rglob("*.py"))


def _stamp(path: Path) -> tuple[str, int, int]:
    """``path`` with its modification time and size: a file edited in place gets a new key."""
    st = path.stat()
    return str(path), st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=1024)
def _parsed(stamp: tuple[str, int, int]) -> tuple[str, ast.Module]:
    # Every figure of measure() and every layer test walks the same ~140 files: parsing each once
    # per process (not once per figure) is most of the scan's time. The tree is shared: read it only.
    path = Path(stamp[0])
    text = path.read_text(encoding="utf-8")
    return text, ast.parse(text, filename=str(path))


def syntax(path: Path) -> tuple[str, ast.Module]:
    """The text of ``path`` and its syntax tree, parsed once per version of the file (do not mutate the tree)."""
    return _parsed(_stamp(path))


def _function_spans(tree: ast.AST) -> list[tuple[int, int]]:
    return [(n.lineno, n.end_lineno or n.lineno) for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))]


def _declared(lines: list[str], node: ast.stmt) -> bool:
    if any(DEFERRED in ln for ln in lines[node.lineno - 1:node.end_lineno]):
        return True
    i = node.lineno - 2                     # walk up over the import block, then its comment lines
    while i >= 0 and lines[i].lstrip().startswith(("from ", "import ", ")")):
        i -= 1
    while i >= 0 and lines[i].lstrip().startswith("#"):
        if DEFERRED in lines[i]:
            return True
        i -= 1
    return False


def imports_in(path: Path, root: Path = ROOT) -> list[Import]:
    """Every module imported anywhere in ``path`` (dualdob's and others)."""
    return list(_imports_in(_stamp(path), str(root)))


@functools.lru_cache(maxsize=1024)
def _imports_in(stamp: tuple[str, int, int], root_name: str) -> tuple[Import, ...]:
    path, root = Path(stamp[0]), Path(root_name)
    text, tree = _parsed(stamp)
    lines = text.splitlines()
    spans = _function_spans(tree)
    me = module_name(path, root)
    base = me.split(".") if path.name == "__init__.py" else me.split(".")[:-1]
    out = []
    for node in ast.walk(tree):
        if not isinstance(node, (ast.Import, ast.ImportFrom)):
            continue
        local = any(a <= node.lineno <= b for a, b in spans)
        dec = _declared(lines, node)
        end = node.end_lineno or node.lineno
        if isinstance(node, ast.Import):
            out += [Import(a.name, node.lineno, end, local, dec) for a in node.names]
            continue
        if node.level:
            anchor = base[: len(base) - (node.level - 1)] if node.level > 1 else base
            mod = ".".join(anchor + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        if mod.split(".")[0] == "dualdob" and (mod == "dualdob" or (not node.module and node.level)):
            # "from dualdob import sim" / "from . import api": the names may be subpackages
            out += [Import(f"{mod}.{a.name}", node.lineno, end, local, dec) for a in node.names]
        else:
            out.append(Import(mod, node.lineno, end, local, dec))
    return tuple(out)


def dualdob_imports(path: Path, root: Path = ROOT) -> list[Import]:
    """The ``dualdob.*`` imports of ``path``."""
    return [i for i in imports_in(path, root) if i.module.split(".")[0] == "dualdob"]


def arrows(root: Path = ROOT, *, entry_points: bool = True) -> dict[tuple[str, str], tuple[int, int]]:
    """(importer package, imported package) -> (imports, of which function-level); without
    ``ENTRY_POINTS`` (``python -m dualdob`` starting the CLI) when ``entry_points`` is false."""
    out: dict[tuple[str, str], tuple[int, int]] = {}
    for path in sources(root):
        if not entry_points and path.relative_to(root).as_posix() in ENTRY_POINTS:
            continue
        src = package_of(module_name(path, root))
        for imp in dualdob_imports(path, root):
            dst = package_of(imp.module)
            if dst != src:
                n, k = out.get((src, dst), (0, 0))
                out[(src, dst)] = (n + 1, k + int(imp.local))
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def package_cycles(root: Path = ROOT) -> list[list[str]]:
    """Cycles between packages (any import, function-level ones included), without ``ENTRY_POINTS``."""
    graph: dict[str, set[str]] = {}
    for (a, b) in arrows(root, entry_points=False):
        graph.setdefault(a, set()).add(b)
    return _cycles(graph)


def module_cycles(root: Path = ROOT) -> list[list[str]]:
    """Cycles of module-level imports between dualdob modules (a package's ``__init__`` included)."""
    names = {module_name(p, root) for p in sources(root)}
    graph: dict[str, set[str]] = {}
    for path in sources(root):
        me = module_name(path, root)
        for imp in dualdob_imports(path, root):
            if imp.local:
                continue
            dst = imp.module
            while dst not in names and "." in dst:      # "from dualdob.x import name": the module x
                dst = dst.rsplit(".", 1)[0]
            if dst != me and dst in names and not (me.startswith(dst + ".")):
                graph.setdefault(me, set()).add(dst)
    return _cycles(graph)


def long_functions(root: Path = ROOT, limit: int = LONG_FUNCTION_LINES) -> list[tuple[str, int]]:
    """``("path:qualified name", lines)`` of the functions longer than ``limit`` lines, longest first."""
    out = []
    for path in sources(root):
        tree = syntax(path)[1]
        rel = path.relative_to(root).as_posix()

        def walk(node: ast.AST, prefix: str) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = (child.end_lineno or child.lineno) - child.lineno + 1
                    if n > limit:
                        out.append((f"{rel}:{prefix}{child.name}", n))
                    walk(child, f"{prefix}{child.name}.")
                elif isinstance(child, ast.ClassDef):
                    walk(child, f"{prefix}{child.name}.")
                else:
                    walk(child, prefix)

        walk(tree, "")
    return sorted(out, key=lambda t: (-t[1], t[0]))


def cli_commands(root: Path = ROOT) -> list[tuple[str, int, int]]:
    """``(path:name, lines, parameters)`` of the click command functions of ``cli/cmd_*.py``."""
    out = []
    for path in sorted((root / "dualdob" / "cli").glob("cmd_*.py")):
        tree = syntax(path)[1]
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and any(
                    "command" in ast.unparse(d) or "group" in ast.unparse(d) for d in node.decorator_list):
                a = node.args
                n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + bool(a.vararg) + bool(a.kwarg)
                out.append((f"{path.relative_to(root).as_posix()}:{node.name}",
                            (node.end_lineno or node.lineno) - node.lineno + 1, n))
    return out


#: Calls whose value is a raw design document (or any JSON document that may be one).
DOC_SOURCES = {"load", "loads", "to_json", "design_document", "goals_report"}
#: Names that say their value is a design document (besides any name ending in ``_doc``).
DOC_NAMES = {"doc", "document", "design_json"}


def record_fields(root: Path = ROOT) -> set[str]:
    """The fields of the ``DesignRecord`` dataclass (dualdob/designdoc.py): design.json's top-level keys."""
    path = root / "dualdob" / "designdoc.py"
    if not path.exists():
        return set()
    for node in ast.walk(syntax(path)[1]):
        if isinstance(node, ast.ClassDef) and node.name == "DesignRecord":
            return {st.target.id for st in node.body if isinstance(st, ast.AnnAssign) and isinstance(st.target, ast.Name)
                    and "ClassVar" not in ast.unparse(st.annotation)}       # class constants are no fields
    return set()


def design_keys(root: Path = ROOT) -> set[str]:
    """Top-level keys of design.json: the ``DesignRecord`` fields (:func:`record_fields`); in a tree
    before that record, those of the dict literals that ``design_document`` (tuning/designio.py)
    returns, and those ``goals_report`` (tuning/goalsreport.py) puts in its ``out``."""
    # "schema"/"version" are every versioned file's; "name" is too common a key to say "design document"
    common = {"schema", "version", "name"}
    fields = record_fields(root)
    if fields:
        return fields - common
    keys: set[str] = set()
    for rel, fn in (("dualdob/tuning/designio.py", "design_document"), ("dualdob/tuning/goalsreport.py", "goals_report")):
        path = root / rel
        if not path.exists():
            continue
        for node in ast.walk(syntax(path)[1]):
            if isinstance(node, ast.FunctionDef) and node.name == fn:
                for r in ast.walk(node):
                    if isinstance(r, ast.Return) and isinstance(r.value, ast.Dict):
                        keys |= {k.value for k in r.value.keys if isinstance(k, ast.Constant) and isinstance(k.value, str)}
                    named = [t for t in getattr(r, "targets", [getattr(r, "target", None)]) if t is not None]
                    if isinstance(r, (ast.Assign, ast.AnnAssign)) and isinstance(r.value, ast.Dict) and any(
                            isinstance(t, ast.Name) and t.id == "out" for t in named):
                        keys |= {k.value for k in r.value.keys if isinstance(k, ast.Constant) and isinstance(k.value, str)}
                    if isinstance(r, ast.Assign):        # out["jitter"] = ...
                        keys |= {t.slice.value for t in r.targets if isinstance(t, ast.Subscript)
                                 and isinstance(t.value, ast.Name) and t.value.id == "out"
                                 and isinstance(t.slice, ast.Constant) and isinstance(t.slice.value, str)}
    return keys - common


def _key_access(n: ast.AST) -> tuple[ast.AST, str] | None:
    """``(receiver, key)`` of ``x["key"]`` or ``x.get("key", ...)``; ``None`` otherwise."""
    if isinstance(n, ast.Subscript) and isinstance(n.slice, ast.Constant) and isinstance(n.slice.value, str):
        return n.value, n.slice.value
    if (isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == "get" and n.args
            and isinstance(n.args[0], ast.Constant) and isinstance(n.args[0].value, str)):
        return n.func.value, n.args[0].value
    return None


def _doc_source(expr: ast.AST) -> bool:
    """``expr`` is a call that gives a raw document (:data:`DOC_SOURCES`)."""
    f = expr.func if isinstance(expr, ast.Call) else None
    return (isinstance(f, ast.Name) and f.id in DOC_SOURCES) or (isinstance(f, ast.Attribute) and f.attr in DOC_SOURCES)


def _doc_named(name: str) -> bool:
    return name in DOC_NAMES or name.endswith("_doc")


def _documents(nodes: list[ast.AST]) -> set[str]:
    """Names among a scope's ``nodes`` that hold a design document: named so, or bound from a
    document source or from another such name (``doc = json.loads(...)``, ``d = doc``)."""
    docs = {x.id for x in nodes if isinstance(x, ast.Name) and _doc_named(x.id)}
    docs |= {a.arg for a in nodes if isinstance(a, ast.arg) and _doc_named(a.arg)}
    assigns = [n for n in nodes if isinstance(n, ast.Assign)]
    changed = True
    while changed:
        changed = False
        for n in assigns:
            if (_doc_source(n.value) or (isinstance(n.value, ast.Name) and n.value.id in docs)):
                new = {t.id for t in n.targets if isinstance(t, ast.Name)} - docs
                docs |= new
                changed |= bool(new)
    return docs


def _is_document(recv: ast.AST, docs: set[str]) -> bool:
    """``recv`` is a design document: a name of ``docs``, an attribute named like one, or a document source."""
    if isinstance(recv, ast.Name):
        return recv.id in docs
    if isinstance(recv, ast.Attribute):
        return _doc_named(recv.attr)
    return _doc_source(recv)


def _scope_hits(scope: ast.AST, keys: set[str]) -> list[ast.AST]:
    """Accesses on design documents in one function (or module body): a key of ``keys`` on a
    document (:func:`_is_document`), or any string key on such an access or on a name bound from
    one (``gr = doc["fallback"]``, ``for k, b in doc["jitter"]["budgets"].items()``)."""
    nodes = list(ast.walk(scope))         # walked once: the fixed points below revisit it
    accesses = [(n, a) for n in nodes if (a := _key_access(n)) is not None]
    docs = _documents(nodes)
    binders = [n for n in nodes if isinstance(n, (ast.Assign, ast.For, ast.comprehension))]
    hits: set[ast.AST] = set()
    aliases: set[str] = set()

    def tainted(expr: ast.AST) -> bool:
        return any(x in hits or (isinstance(x, ast.Name) and x.id in aliases) for x in ast.walk(expr))

    def bind(target: ast.AST) -> bool:
        new = {x.id for x in ast.walk(target) if isinstance(x, ast.Name)} - aliases
        aliases.update(new)
        return bool(new)

    changed = True
    while changed:
        changed = False
        for n, (recv, key) in accesses:
            if n not in hits and ((key in keys and _is_document(recv, docs)) or recv in hits
                                  or (isinstance(recv, ast.Name) and recv.id in aliases)):
                hits.add(n)
                changed = True
        for n in binders:
            if isinstance(n, ast.Assign) and tainted(n.value):
                changed |= any(bind(t) for t in n.targets)
            elif isinstance(n, (ast.For, ast.comprehension)) and tainted(n.iter):
                changed |= bind(n.target)
    return sorted(hits, key=lambda n: (n.lineno, n.col_offset))


def design_subscripts(root: Path = ROOT) -> dict[str, int]:
    """Per module outside ``RECORD_MODULES``: how many string subscripts and ``.get`` calls on
    design documents (module docstring), names bound from them followed within each function."""
    out: dict[str, int] = {}
    for rel, _, _ in design_subscript_sites(root):
        out[rel] = out.get(rel, 0) + 1
    return out


def _outer_functions(tree: ast.AST) -> list[ast.AST]:
    """The functions of ``tree`` not nested in another function (methods included): one walk that
    stops at each function, not a search of every function for every other."""
    out, todo = [], [tree]
    while todo:
        for child in ast.iter_child_nodes(todo.pop()):
            (out if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else todo).append(child)
    return out


def design_subscript_sites(root: Path = ROOT) -> list[tuple[str, int, str]]:
    """Each access :func:`design_subscripts` counts: ``(module path, line, source text)``."""
    keys = design_keys(root)
    out: list[tuple[str, int, str]] = []
    for path in sources(root):
        rel = path.relative_to(root).as_posix()
        if rel in RECORD_MODULES:
            continue
        tree = syntax(path)[1]
        outer = _outer_functions(tree)
        body = ast.Module(body=[s for s in tree.body if not isinstance(s, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                                              ast.ClassDef))], type_ignores=[])
        for scope in [*outer, body]:
            out += [(rel, n.lineno, ast.unparse(n)) for n in _scope_hits(scope, keys)]
    return sorted(out)


#: A command-line flag inside a string: ``--band`` (not ``x--y``, not a ``---`` rule).
FLAG = re.compile(r"(?<![\w-])--[a-z{]")


def flag_raises(root: Path = ROOT) -> dict[str, list[int]]:
    """Per module outside ``dualdob/cli/``: the lines of the ``raise`` statements with a string
    literal (an f-string's text parts included) that names a flag (:data:`FLAG`)."""
    out: dict[str, list[int]] = {}
    for path in sources(root):
        rel = path.relative_to(root).as_posix()
        if rel.startswith("dualdob/cli/"):
            continue
        for node in ast.walk(syntax(path)[1]):
            if isinstance(node, ast.Raise) and node.exc is not None and any(
                    isinstance(c, ast.Constant) and isinstance(c.value, str) and FLAG.search(c.value)
                    for c in ast.walk(node.exc)):
                out.setdefault(rel, []).append(node.lineno)
    return out


def _docstrings(tree: ast.AST) -> set[int]:
    """``id`` of each docstring constant of ``tree``: the first statement of a module, class or function."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                out.add(id(first.value))
    return out


def flag_strings(root: Path = ROOT) -> list[tuple[str, int, str]]:
    """Each string constant outside ``dualdob/cli/`` that names a flag (:data:`FLAG`; an f-string's
    text parts count, docstrings do not): ``(module path, line, text)``, in file order."""
    out: list[tuple[str, int, str]] = []
    for path in sources(root):
        rel = path.relative_to(root).as_posix()
        if rel.startswith("dualdob/cli/"):
            continue
        tree = syntax(path)[1]
        docs = _docstrings(tree)
        hits = [n for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
                and id(n) not in docs and FLAG.search(n.value)]
        out += sorted((rel, n.lineno, n.value) for n in hits)
    return out


def measure(root: Path = ROOT) -> dict:
    """Every figure of the module docstring, as plain data."""
    fl = [(p.relative_to(root).as_posix(), i) for p in sources(root) for i in imports_in(p, root) if i.local]
    others: dict[str, int] = {}
    for rel, i in fl:
        if not is_heavy(i.module):
            others[rel] = others.get(rel, 0) + 1
    arr = arrows(root)
    cmds = cli_commands(root)
    return {"arrows": arr, "function_level": len(fl),
            "function_level_dualdob": sum(i.module.split(".")[0] == "dualdob" for _, i in fl),
            "function_level_deferred": sum(i.deferred and not is_heavy(i.module) for _, i in fl),
            "function_level_heavy": sum(is_heavy(i.module) for _, i in fl),
            "function_level_other": others,
            "package_cycles": package_cycles(root), "module_cycles": module_cycles(root),
            "long_functions": long_functions(root),
            "longest_command": max(cmds, key=lambda c: c[1]) if cmds else None,
            "most_parameters": max(cmds, key=lambda c: c[2]) if cmds else None,
            "design_subscripts": design_subscripts(root), "flag_raises": flag_raises(root),
            "flag_strings": [(rel, line) for rel, line, _ in flag_strings(root)]}


def render(m: dict) -> list[str]:
    """The figures as text lines."""
    arr = m["arrows"]
    only_local = sum(1 for n, k in arr.values() if n == k)
    L = [f"arrows between packages: {len(arr)}, {only_local} of them carried only by function-level imports"]
    L += [f"  {a} -> {b}: {n} import(s)" + (f", {k} function-level" if k else "") for (a, b), (n, k) in sorted(arr.items())]
    und = m["function_level_other"]
    L.append(f"function-level imports: {m['function_level']} ({m['function_level_dualdob']} of dualdob modules): "
             f"{m['function_level_heavy']} of heavy optional packages, {sum(und.values())} others"
             + (f", {m['function_level_deferred']} of them declared '# deferred:'" if m["function_level_deferred"] else "")
             + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(und.items(), key=lambda t: (-t[1], t[0]))[:9])
                + (f", ... {len(und)} modules" if len(und) > 9 else "") + ")" if und else ""))
    pc, mc = m["package_cycles"], m["module_cycles"]
    L.append("cycles between packages (without the entry point dualdob/__main__.py): "
             + ("; ".join(" <-> ".join(c) for c in pc) if pc else "0"))
    L.append("import cycles between modules (module-level imports): "
             + ("; ".join(" <-> ".join(c) for c in mc) if mc else "0"))
    lf = m["long_functions"]
    L.append(f"functions over {LONG_FUNCTION_LINES} lines: {len(lf)}"
             + (": " + ", ".join(f"{n} ({k})" for n, k in lf[:5]) + (", ..." if len(lf) > 5 else "") if lf else ""))
    if m["longest_command"]:
        (n1, l1, p1), (n2, _, p2) = m["longest_command"], m["most_parameters"]
        L.append(f"longest CLI command: {n1}, {l1} lines, {p1} parameters; most parameters: {n2}, {p2}")
    ds = m["design_subscripts"]
    L.append(f"string subscripts on design documents outside the record's modules: {sum(ds.values())}"
             + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(ds.items(), key=lambda t: -t[1])) + ")" if ds else ""))
    fr = m.get("flag_raises", {})
    by_pkg: dict[str, int] = {}
    for rel, lines in fr.items():
        pkg = package_of(module_name(Path(rel), Path(".")))
        by_pkg[pkg] = by_pkg.get(pkg, 0) + len(lines)
    L.append(f"raise statements outside dualdob/cli/ naming a --flag: {sum(by_pkg.values())} in {len(fr)} modules"
             + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(by_pkg.items(), key=lambda t: (-t[1], t[0]))) + ")"
                if by_pkg else ""))
    if "flag_strings" in m:
        fs = m["flag_strings"]
        L.append(f"string constants outside dualdob/cli/ naming a --flag (docstrings aside): {len(fs)} in "
                 f"{len({rel for rel, _ in fs})} modules")
    return L


def _archive(rev: str, dest: Path) -> Path:
    data = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "dualdob"], check=True, capture_output=True).stdout
    tar = dest / "src.tar"
    tar.write_bytes(data)
    with tarfile.open(tar) as t:
        t.extractall(dest, filter="data")
    return dest


def write_docs(path: Path, rev: str) -> None:
    """Write the before (``rev``) and after (this checkout) figures into ``path``'s markers."""
    with tempfile.TemporaryDirectory() as tmp:
        before = render(measure(_archive(rev, Path(tmp))))
    after = render(measure(ROOT))
    short = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], check=True, capture_output=True,
                           text=True).stdout.strip()
    block = ["<!-- structure:begin -->",
             f"Generated by `.venv/bin/python scripts/structure.py --docs docs/DESIGN.md --before {short}` "
             "(do not edit by hand; rerun it).", "",
             f"Before (commit {short}):", "", "```", *before, "```", "", "After (this tree):", "", "```", *after, "```",
             "<!-- structure:end -->"]
    text = path.read_text(encoding="utf-8")
    b, e = "<!-- structure:begin -->", "<!-- structure:end -->"
    if b in text and e in text:
        text = text[:text.index(b)] + "\n".join(block) + text[text.index(e) + len(e):]
    else:
        text = text.rstrip("\n") + "\n\n## Structure, measured\n\n" + "\n".join(block) + "\n"
    path.write_text(text, encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=ROOT, help="tree holding dualdob/ (default: this checkout)")
    ap.add_argument("--docs", type=Path, default=None, help="write before/after into this Markdown file's markers")
    ap.add_argument("--before", default="HEAD", help="with --docs: the revision measured as 'before'")
    ap.add_argument("--list", action="store_true", help="also print each counted design-document access with its line")
    a = ap.parse_args(argv)
    if a.docs:
        write_docs(a.docs, a.before)
        return 0
    root = a.root.resolve()
    print("\n".join(render(measure(root))))
    if a.list:
        print("\n".join(f"  {rel}:{line}: {text}" for rel, line, text in design_subscript_sites(root)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
