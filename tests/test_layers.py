"""Layers read top-down with no back edge: core < domain < app < cli.

Every module's imports are parsed with ``ast`` (function-local imports included, relative
imports resolved), and each edge between dualdob's packages must go down:

* core (the modules directly in ``dualdob/``: lti, platform, files, discretisation, errors, atomic,
  sniff, plotting's primitives and palette, stages; and ``dualdob/data/``) imports no other package;
* domain: ``dualdob/loops``, ``sysid``, ``sim``, ``firmware``, ``tuning``, ``excite`` import the core, and
  among themselves only the edges of ``DOMAIN_EDGES`` (the loop analysis and the tuner check the exact
  multi-rate stability with ``dualdob.sim``; the tuner optimises over ``dualdob.loops``; ``sim`` plays
  the signals of ``dualdob.excite``; ``sysid``, ``firmware`` and ``excite`` import no other domain package);
* app (``dualdob/app``: API, report, figures, demo; ``dualdob/fleet``) imports core and domain;
* cli (``dualdob/cli``) imports everything below it.

The doctests of the application layer's public functions run here too (numpydoc ``Examples``).
"""

from __future__ import annotations

import ast
import doctest
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: package -> layer; every package is the folder of the same dotted path (``dualdob.loops`` is ``dualdob/loops/``)
PACKAGES = {"dualdob": "core", "dualdob.data": "core", "dualdob.loops": "domain", "dualdob.sysid": "domain",
            "dualdob.sim": "domain", "dualdob.firmware": "domain", "dualdob.tuning": "domain", "dualdob.excite": "domain",
            "dualdob.app": "app", "dualdob.fleet": "app", "dualdob.cli": "cli"}
RANK = {"core": 0, "domain": 1, "app": 2, "cli": 3}
#: Allowed imports between domain packages (importer -> imported).
# loops -> sim: the analysis checks the exact multi-rate stability of a design; tuning -> loops: the tuner
# optimises over the loop algebra; tuning -> sim: the same stability check on each candidate;
# tuning -> firmware: the firmware-realisability goal runs the exporter's own measured check on each candidate;
# sim -> excite: the simulated experiments play the signals the excitation designer makes.
DOMAIN_EDGES = {("dualdob.loops", "dualdob.sim"), ("dualdob.sim", "dualdob.excite"), ("dualdob.tuning", "dualdob.loops"),
                ("dualdob.tuning", "dualdob.sim"), ("dualdob.tuning", "dualdob.firmware")}
#: Allowed imports between application packages: the fleet runs the single-unit pipeline of the API.
APP_EDGES = {("dualdob.fleet", "dualdob.app")}
#: The entry point ``python -m dualdob`` starts the CLI: the one sanctioned upward import.
ENTRY_POINTS = {"dualdob/__main__.py"}


def package_of(module: str) -> str:
    """The package (a key of ``PACKAGES``) a ``dualdob.*`` module belongs to
    (``dualdob.loops.algebra`` -> ``dualdob.loops``, ``dualdob.lti`` -> ``dualdob``)."""
    head = ".".join(module.split(".")[:2])
    return head if head in PACKAGES else "dualdob"


def module_name(path: Path) -> str:
    """The dotted module name of a source file, from its path under ``ROOT``."""
    parts = [p for p in path.relative_to(ROOT).with_suffix("").parts if p != "__init__"]
    return ".".join(parts)


def _function_spans(tree: ast.AST) -> list[tuple[int, int]]:
    return [(n.lineno, n.end_lineno or n.lineno) for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))]


def imports_of(path: Path) -> list[tuple[str, int, bool]]:
    """Absolute ``dualdob`` module names imported anywhere in ``path``: (name, line, inside a function)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    spans = _function_spans(tree)
    me = module_name(path)
    is_pkg = path.name == "__init__.py"
    base = me.split(".") if is_pkg else me.split(".")[:-1]
    out = []
    for node in ast.walk(tree):
        local = any(a <= getattr(node, "lineno", 0) <= b for a, b in spans)
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno, local) for a in node.names if a.name.split(".")[0] == "dualdob"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(anchor + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "dualdob":
                continue
            if mod == "dualdob" or (not node.module and node.level):
                # "from dualdob import sim" / "from . import api": the names may be subpackages
                out += [(f"{mod}.{a.name}", node.lineno, local) for a in node.names]
            else:
                out.append((mod, node.lineno, local))
    return out


def _sources() -> list[Path]:
    return sorted(p for p in (ROOT / "dualdob").rglob("*.py"))


def _edge_allowed(src: str, dst: str) -> bool:
    s, d = PACKAGES[src], PACKAGES[dst]
    if src == dst:
        return True
    if s == "domain" and d == "domain":
        return (src, dst) in DOMAIN_EDGES
    if s == "app" and d == "app":
        return (src, dst) in APP_EDGES
    return RANK[d] < RANK[s]


def back_edges() -> list[str]:
    bad = []
    for path in _sources():
        rel = path.relative_to(ROOT).as_posix()
        if rel in ENTRY_POINTS:
            continue
        src = package_of(module_name(path))
        for mod, line, _ in imports_of(path):
            dst = package_of(mod)
            if not _edge_allowed(src, dst):
                bad.append(f"{rel}:{line}: {PACKAGES[src]} {src} imports {mod} ({PACKAGES[dst]} {dst})")
    return bad


def edges() -> dict[tuple[str, str], bool]:
    """Arrows between packages: (importer, imported) -> whether only function-level imports carry it."""
    out: dict[tuple[str, str], bool] = {}
    for path in _sources():
        src = package_of(module_name(path))
        for mod, _, local in imports_of(path):
            dst = package_of(mod)
            if dst != src:
                out[(src, dst)] = out.get((src, dst), True) and local
    return out


def test_no_back_edge():
    bad = back_edges()
    assert not bad, "lower layer imports an upper one:\n" + "\n".join(bad)


def test_scanner_sees_function_local_and_relative_imports(tmp_path, monkeypatch):
    """The checker itself: a function-local ``from dualdob.app import api`` in a core module and
    a relative ``from ..tuning import x`` in sim are both reported (so the test can fail)."""
    fake_root = tmp_path
    for folder in ("dualdob", "dualdob/sim", "dualdob/tuning", "dualdob/app"):
        (fake_root / folder).mkdir()
        (fake_root / folder / "__init__.py").write_text("")
    (fake_root / "dualdob" / "lti.py").write_text("def f():\n    from dualdob.app import api\n    return api\n")
    (fake_root / "dualdob" / "sim" / "kern.py").write_text("from ..tuning.problem import TuneSpec\n")
    (fake_root / "dualdob" / "tuning" / "x.py").write_text("from dualdob.sim import verify\nfrom . import problem\n")
    monkeypatch.setattr(__import__(__name__, fromlist=["ROOT"]), "ROOT", fake_root)
    bad = back_edges()
    assert any(b.startswith("dualdob/lti.py:2: core dualdob imports dualdob.app") for b in bad), bad
    assert any(b.startswith("dualdob/sim/kern.py:1: domain dualdob.sim imports dualdob.tuning.problem") for b in bad), bad
    assert not any(b.startswith("dualdob/tuning/x.py") for b in bad), bad     # tuning -> sim is an allowed edge
    assert edges()[("dualdob", "dualdob.app")] is True          # carried by a function-level import only


def test_layer_of_every_package_is_declared():
    """Every package folder under ``dualdob/`` has a layer here (a new package must say where it
    sits, or its imports would go unchecked), and pyproject maps no folder to another name."""
    found = {module_name(p.parent / "__init__.py") for p in (ROOT / "dualdob").rglob("__init__.py")}
    assert found == set(PACKAGES), f"packages without a layer: {found - set(PACKAGES)}; stale: {set(PACKAGES) - found}"
    assert "package-dir" not in (ROOT / "pyproject.toml").read_text()


#: Modules whose numpydoc Examples are run (the application layer's public API and its helpers).
DOCTEST_MODULES = ["dualdob.app.api", "dualdob.app.report", "dualdob.app.figures", "dualdob.plotting",
                   "dualdob.stages", "dualdob.sniff"]


@pytest.mark.parametrize("name", DOCTEST_MODULES)
def test_doctests(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert res.attempted > 0, f"{name} has no examples"
    assert res.failed == 0, f"{res.failed} doctest(s) failed in {name}"


def test_public_api_functions_have_examples():
    from dualdob.app import api

    for name in api.__all__:
        obj = getattr(api, name)
        if callable(obj) and not isinstance(obj, type):
            assert "Examples\n    --------" in (obj.__doc__ or ""), f"dualdob.app.api.{name} has no Examples section"
