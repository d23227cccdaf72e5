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

import doctest
import importlib
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from .structurescript import load_structure

ROOT = Path(__file__).resolve().parents[1]


#: The import scanner is scripts/structure.py's (the figures in docs/DESIGN.md come from it).
structure = load_structure()
PACKAGES = structure.PACKAGES
ENTRY_POINTS = structure.ENTRY_POINTS
RANK = {"core": 0, "domain": 1, "app": 2, "cli": 3}
#: Allowed imports between domain packages (importer -> imported).
# loops -> sim: the analysis checks the exact multi-rate stability of a design; tuning -> loops: the tuner
# optimises over the loop algebra; tuning -> sim: the same stability check on each candidate;
# tuning -> firmware: the firmware-realisability goal runs the exporter's own measured check on each candidate;
# sim -> excite: the simulated experiments play the signals the excitation designer makes; tuning -> sysid: the
# confidence region rebuilds each plant of Ga~'s covariance by the identified structure's own parameter map.
DOMAIN_EDGES = {("dualdob.loops", "dualdob.sim"), ("dualdob.sim", "dualdob.excite"), ("dualdob.tuning", "dualdob.loops"),
                ("dualdob.tuning", "dualdob.sim"), ("dualdob.tuning", "dualdob.firmware"), ("dualdob.tuning", "dualdob.sysid")}
#: Allowed imports between application packages: the fleet runs the single-unit pipeline of the API.
APP_EDGES = {("dualdob.fleet", "dualdob.app")}


def package_of(module: str) -> str:
    return structure.package_of(module)


def module_name(path: Path) -> str:
    return structure.module_name(path, ROOT)


def imports_of(path: Path) -> list[tuple[str, int, bool]]:
    """Absolute ``dualdob`` module names imported anywhere in ``path``: (name, line, inside a function)."""
    return [(i.module, i.line, i.local) for i in structure.dualdob_imports(path, ROOT)]


def _sources() -> list[Path]:
    return structure.sources(ROOT)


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


def function_level_imports_not_heavy() -> list[str]:
    """Function-level imports of anything but the heavy optional packages (``structure.HEAVY_IMPORTS``,
    each with the reason it waits), whatever comment stands beside it."""
    bad = []
    for path in _sources():
        rel = path.relative_to(ROOT).as_posix()
        for i in structure.imports_in(path, ROOT):
            if i.local and not structure.is_heavy(i.module):
                bad.append(f"{rel}:{i.line}: {i.module} imported inside a function: import it at module level "
                           "(or, for a heavy optional package, add it with its reason to HEAVY_IMPORTS in scripts/structure.py)")
    return bad


def test_function_level_imports_are_of_heavy_optional_packages():
    bad = function_level_imports_not_heavy()
    assert not bad, "\n".join(bad)


def test_function_level_rule_fails_on_a_new_import(tmp_path, monkeypatch):
    """The rule itself: an import in a function is reported, declared deferred or not; a heavy one
    and a module-level one are not."""
    (tmp_path / "dualdob").mkdir()
    (tmp_path / "dualdob" / "__init__.py").write_text("")
    (tmp_path / "dualdob" / "x.py").write_text(
        "import json\n\n\ndef f():\n    from dualdob import lti\n    import numba\n"
        "    # deferred: --help must not load scipy\n    import scipy.linalg\n    import matplotlib.pyplot\n"
        "    import numpy as np  # deferred: a reason\n    return lti, numba, np, json\n")
    monkeypatch.setattr(__import__(__name__, fromlist=["ROOT"]), "ROOT", tmp_path)
    bad = function_level_imports_not_heavy()
    assert [b.split(":")[:3] for b in bad] == [
        ["dualdob/x.py", "5", " dualdob.lti imported inside a function"],
        ["dualdob/x.py", "8", " scipy.linalg imported inside a function"],
        ["dualdob/x.py", "10", " numpy imported inside a function"]], bad




def test_no_import_cycle():
    """No cycle of module-level imports between modules, none between packages (the entry point
    ``python -m dualdob`` aside); the check finds one when there is one."""
    assert structure.module_cycles(ROOT) == []
    assert structure.package_cycles(ROOT) == []


def test_cycle_finder_sees_a_cycle(tmp_path):
    (tmp_path / "dualdob").mkdir()
    (tmp_path / "dualdob" / "__init__.py").write_text("")
    (tmp_path / "dualdob" / "a.py").write_text("from dualdob.b import g\n")
    (tmp_path / "dualdob" / "b.py").write_text("from .a import f\n\n\ndef h():\n    from dualdob import c\n")
    (tmp_path / "dualdob" / "c.py").write_text("import dualdob.b\n")
    assert structure.module_cycles(tmp_path) == [["dualdob.a", "dualdob.b"]]   # b -> c is function-level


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


def test_design_document_metric_counts_documents_only(tmp_path):
    """The house metric of scripts/structure.py: design.json's keys are the ``DesignRecord``
    fields (read from the tree, oracle: ``dataclasses.fields``), and a design key counts on a
    design document (read as JSON, made by ``to_json``, or named so) and on what is chained on
    it, not on a dict that merely shares the key."""
    import dataclasses

    from dualdob.designdoc import DesignRecord

    own = {f.name for f in dataclasses.fields(DesignRecord)} - {"extra", "keys"}    # JsonRecord's bookkeeping
    assert structure.design_keys(ROOT) == own - {"schema", "version", "name"}
    (tmp_path / "dualdob").mkdir()
    (tmp_path / "dualdob" / "designdoc.py").write_text((ROOT / "dualdob" / "designdoc.py").read_text())
    (tmp_path / "dualdob" / "x.py").write_text(
        "import json\nfrom dualdob.constraints import CONSTRAINTS as C\n\n\n"
        "def f(path, detail, seg, record_doc, obj):\n"
        "    doc = json.loads(path.read_text())\n"
        "    a = doc['fallback']['acc_only']\n"          # line 7: two (the key, and one chained on it)
        "    b = a['worst_db']\n"                          # 8: on a name bound from one
        "    detail['firmware'] = 1\n"                     # a check's detail
        "    c = C['jitter'], seg['jitter']\n"             # the constraint table, the grid's segments
        "    e = record_doc.get('jitter')\n"               # 11: a name that says it is one
        "    g = obj.to_json()['stability']\n"             # 12: made by to_json
        "    return a, b, c, e, g\n")
    sites = structure.design_subscript_sites(tmp_path)
    assert [(rel, line) for rel, line, _ in sites] == [("dualdob/x.py", n) for n in (7, 7, 8, 11, 12)], sites
    assert structure.design_subscripts(tmp_path) == {"dualdob/x.py": 5}


def test_layer_of_every_package_is_declared():
    """Every package folder under ``dualdob/`` has a layer here (a new package must say where it
    sits, or its imports would go unchecked), and pyproject maps no folder to another name."""
    found = {module_name(p.parent / "__init__.py") for p in (ROOT / "dualdob").rglob("__init__.py")}
    assert found == set(PACKAGES), f"packages without a layer: {found - set(PACKAGES)}; stale: {set(PACKAGES) - found}"
    assert "package-dir" not in (ROOT / "pyproject.toml").read_text()


#: Modules whose numpydoc Examples are run (the application layer's public API and its helpers).
DOCTEST_MODULES = ["dualdob.app.api", "dualdob.app.report", "dualdob.app.figures", "dualdob.plotting",
                   "dualdob.stages", "dualdob.sniff", "dualdob.gaform", "dualdob.velocity", "dualdob.lti",
                   "dualdob.lazy", "dualdob.errors", "dualdob.cli.optionnames", "dualdob.tuning.designio",
                   "dualdob.sysid.gaform", "dualdob.app.plan", "dualdob.cli.commands"]


@pytest.mark.parametrize("name", DOCTEST_MODULES)
def test_doctests(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert res.attempted > 0, f"{name} has no examples"
    assert res.failed == 0, f"{res.failed} doctest(s) failed in {name}"


def test_structure_script_doctests():
    res = doctest.testmod(structure, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert res.attempted > 0 and res.failed == 0, res


def test_public_api_functions_have_examples():
    from dualdob.app import api

    for name in api.__all__:
        obj = getattr(api, name)
        if callable(obj) and not isinstance(obj, type):
            assert "Examples\n    --------" in (obj.__doc__ or ""), f"dualdob.app.api.{name} has no Examples section"


#: The package's public names, as the package imported them eagerly before they became lazy.
_PUBLIC = ["__version__", "Rational", "Platform", "Design", "load_platform", "reference_platform_path",
           "load_design", "resolve_design", "DualdobInputError", "PlatformFileError", "DesignFileError",
           "ModelFileError", "SweepFileError", "SpecificationError", "UnstableDesignError", "DualdobWarning"]


def test_package_names_are_all_there_and_load_lazily():
    # a fresh interpreter: this one has imported the submodules already
    code = ("import sys, dualdob; eager = sorted(m for m in sys.modules if m.startswith('dualdob.')); "
            "from dualdob import *; "
            "print(eager); print(sorted(dualdob.__all__)); "
            "print(all(getattr(dualdob, n) is getattr(__import__('dualdob.' + m, fromlist=[n]), n) "
            "for n, m in dualdob._EXPORTS.items())); print(set(dualdob.__all__) <= set(dir(dualdob)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT).stdout.splitlines()
    assert out[0] == str(["dualdob.errors", "dualdob.lazy"])
    assert out[1] == str(sorted(_PUBLIC))
    assert out[2:] == ["True", "True"]
