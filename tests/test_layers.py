"""Layers read top-down with no back edge: core < domain < app < cli.

Every module's imports are parsed with ``ast`` (function-local imports included, relative
imports resolved), and each edge between dualdob's packages must go down:

* core (``dualdob/``: lti, platform, files, discretisation, errors, atomic, sniff, plotting's
  primitives and palette, stages) imports no other dualdob package;
* domain: ``sysid``, ``sim``, ``firmware``, ``tuning`` import the core, and among themselves only
  the edges of ``DOMAIN_EDGES`` (today's code: the tuner checks the exact multi-rate stability of
  its designs with ``dualdob.sim``; ``sysid``, ``sim`` and ``firmware`` import no other domain
  package);
* app (``app/`` = ``dualdob.app``: API, report, figures, demo) imports core and domain;
* cli (``cli/`` = ``dualdob.cli``) imports everything below it.

The doctests of the application layer's public functions run here too (numpydoc ``Examples``).
"""

from __future__ import annotations

import ast
import doctest
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: folder -> (package, layer)
FOLDERS = {"dualdob": ("dualdob", "core"), "sysid": ("dualdob.sysid", "domain"), "sim": ("dualdob.sim", "domain"),
           "firmware": ("dualdob.firmware", "domain"), "tuning": ("dualdob.tuning", "domain"),
           "app": ("dualdob.app", "app"), "fleet": ("dualdob.fleet", "app"), "cli": ("dualdob.cli", "cli"),
           "data": ("dualdob.data", "core")}
RANK = {"core": 0, "domain": 1, "app": 2, "cli": 3}
#: Allowed imports between domain packages (importer -> imported).
# tuning -> sim: the exact multi-rate stability check; tuning -> firmware: the firmware-realisability goal
# runs the exporter's own measured check on each candidate.
DOMAIN_EDGES = {("tuning", "sim"), ("tuning", "firmware")}
#: Allowed imports between application packages: the fleet runs the single-unit pipeline of the API.
APP_EDGES = {("fleet", "app")}
#: The entry point ``python -m dualdob`` starts the CLI: the one sanctioned upward import.
ENTRY_POINTS = {"dualdob/__main__.py"}


def _subpackage(module: str) -> str:
    """The folder of a ``dualdob.*`` module name (``dualdob.tuning.loops`` -> ``tuning``)."""
    parts = module.split(".")
    if len(parts) >= 2:
        for folder, (pkg, _) in FOLDERS.items():
            if pkg.count(".") == 1 and parts[1] == pkg.split(".")[1]:
                return folder
    return "dualdob"


def module_name(path: Path) -> str:
    folder = path.relative_to(ROOT).parts[0]
    pkg = FOLDERS[folder][0]
    rel = path.relative_to(ROOT / folder).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join([pkg, *parts])


def imports_of(path: Path) -> list[tuple[str, int]]:
    """Absolute ``dualdob`` module names imported anywhere in ``path`` (with line numbers)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    me = module_name(path)
    is_pkg = path.name == "__init__.py"
    base = me.split(".") if is_pkg else me.split(".")[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == "dualdob"]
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
                out += [(f"{mod}.{a.name}", node.lineno) for a in node.names]
            else:
                out.append((mod, node.lineno))
    return out


def _sources() -> list[Path]:
    return sorted(p for folder in FOLDERS for p in (ROOT / folder).rglob("*.py") if ".venv" not in p.parts)


def _edge_allowed(src_folder: str, dst_folder: str) -> bool:
    s, d = FOLDERS[src_folder][1], FOLDERS[dst_folder][1]
    if src_folder == dst_folder:
        return True
    if s == "domain" and d == "domain":
        return (src_folder, dst_folder) in DOMAIN_EDGES
    if s == "app" and d == "app":
        return (src_folder, dst_folder) in APP_EDGES
    return RANK[d] < RANK[s]


def back_edges() -> list[str]:
    bad = []
    for path in _sources():
        rel = path.relative_to(ROOT).as_posix()
        if rel in ENTRY_POINTS:
            continue
        src = path.relative_to(ROOT).parts[0]
        for mod, line in imports_of(path):
            dst = _subpackage(mod)
            if mod in ("dualdob", "dualdob.__version__") or mod.startswith("dualdob.") and dst == "dualdob":
                dst = "dualdob"
            if not _edge_allowed(src, dst):
                bad.append(f"{rel}:{line}: {FOLDERS[src][1]} {src} imports {mod} ({FOLDERS[dst][1]} {dst})")
    return bad


def test_no_back_edge():
    bad = back_edges()
    assert not bad, "lower layer imports an upper one:\n" + "\n".join(bad)


def test_scanner_sees_function_local_and_relative_imports(tmp_path, monkeypatch):
    """The checker itself: a function-local ``from dualdob.app import api`` in a core module and
    a relative ``from ..tuning import x`` in sim are both reported (so the test can fail)."""
    fake_root = tmp_path
    for folder in ("dualdob", "sim", "tuning", "app"):
        (fake_root / folder).mkdir()
        (fake_root / folder / "__init__.py").write_text("")
    (fake_root / "dualdob" / "lti.py").write_text("def f():\n    from dualdob.app import api\n    return api\n")
    (fake_root / "sim" / "kern.py").write_text("from dualdob.tuning.loops import LoopBlocks\n")
    (fake_root / "tuning" / "x.py").write_text("from dualdob.sim import verify\nfrom . import loops\n")
    monkeypatch.setattr(__import__(__name__, fromlist=["ROOT"]), "ROOT", fake_root)
    monkeypatch.setattr(__import__(__name__, fromlist=["FOLDERS"]), "FOLDERS",
                        {k: v for k, v in FOLDERS.items() if k in ("dualdob", "sim", "tuning", "app")})
    bad = back_edges()
    assert any(b.startswith("dualdob/lti.py:2: core dualdob imports dualdob.app") for b in bad), bad
    assert any(b.startswith("sim/kern.py:1: domain sim imports dualdob.tuning.loops") for b in bad), bad
    assert not any(b.startswith("tuning/x.py") for b in bad), bad     # tuning -> sim is an allowed edge


def test_layer_of_every_package_is_declared():
    """Every folder of pyproject's [tool.setuptools.package-dir] has a layer here (a new package
    must say where it sits, or its imports would go unchecked)."""
    import re

    text = (ROOT / "pyproject.toml").read_text()
    table = text.split("[tool.setuptools.package-dir]", 1)[1].split("\n[", 1)[0]
    mapped = dict(re.findall(r'^"([\w.]+)"\s*=\s*"([\w/]+)"', table, flags=re.M))
    assert mapped, "no package-dir table found"
    for pkg, folder in mapped.items():
        assert folder in FOLDERS and FOLDERS[folder][0] == pkg, f"{pkg} ({folder}/) has no layer in tests/test_layers.py"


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
