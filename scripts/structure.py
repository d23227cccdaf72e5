"""Structure figures of the source tree, from its syntax trees (no import of the package).

    python scripts/structure.py [ROOT] [--list]

ROOT is a checkout (default: this one). Printed:

* design-document subscripts: ``x["key"]`` and ``x.get("key")`` with ``key`` a field name of a
  design.json record (:mod:`dualdob.designdoc`'s classes; read from that module's tree), per
  module outside the record's own module. In the renderers of design.json (the tune printout,
  the report, the fleet summary and unit) each such access indexes a design document (or a
  part of one copied into a unit record); ``--list`` prints each with its line to check;
* the longest CLI commands: lines and parameters of each ``command`` in ``dualdob/cli/cmd_*.py``;
* functions over 80 lines in ``dualdob/``.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

#: The modules that render design documents (where a design-document key is one).
RENDERERS = ("dualdob/cli/cmd_tune.py", "dualdob/cli/tune_summary.py", "dualdob/app/report.py",
             "dualdob/fleet/summary.py", "dualdob/fleet/unit.py")
#: The design.json keys before the typed record existed (the top-level and nested keys that the
#: renderers index), used when the tree has no dualdob/designdoc.py.
LEGACY_KEYS = {
    "schema", "version", "name", "family", "Cfa", "Cfp", "num", "den", "models", "predicted_rejection", "freq_hz",
    "E0_db", "Eacc_db", "Edual_db", "improvement_dual_db", "objective", "definition", "band_average_db",
    "worst_inband_db", "worst_inband_freq_hz", "minimised", "minimised_db", "paper_design", "feasible_under_spec",
    "violated", "predicted_noise", "record_s", "three_loops", "tuned", "increase_db", "rms_urad", "by_source_urad",
    "constraints", "value", "limit", "margin", "dense_check", "points", "values", "exceeded", "tolerance",
    "active_constraints", "constraint", "max_dual", "kkt_multiplier", "optimality", "first_order_ok", "at_bounds",
    "coord", "bound", "option", "stability", "stable", "spectral_radius", "n_states", "continuous", "max_real_part",
    "disk_margins", "goal", "design", "paper", "met", "rule", "alpha", "gain_margin_db", "phase_margin_deg",
    "fallback", "acc_only", "cfa_off", "worst_db", "limit_db", "firmware", "format", "ok", "checks", "filter",
    "realisation", "error", "refuse_above", "notch_box_hz", "jitter", "budgets", "total_urad", "parts_urad",
    "structure", "psd", "source", "quantity", "range_hz", "inputs", "options", "band_hz", "u", "r_a", "v",
}


def record_keys(root: Path) -> set[str]:
    """Field names of every record class in ``dualdob/designdoc.py`` (or :data:`LEGACY_KEYS`)."""
    path = root / "dualdob" / "designdoc.py"
    if not path.exists():
        return set(LEGACY_KEYS)
    keys = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ClassDef):
            for st in node.body:
                if isinstance(st, ast.AnnAssign) and isinstance(st.target, ast.Name) and st.target.id.islower() \
                        and st.target.id not in ("extra", "keys"):
                    keys.add(st.target.id)
    return keys | {"u", "r_a", "v"}


def string_accesses(tree: ast.AST, keys: set[str]) -> list[tuple[int, str]]:
    """``(line, key)`` of every ``x["key"]`` and ``x.get("key", ...)`` with ``key`` in ``keys``."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, str):
            if node.slice.value in keys:
                out.append((node.lineno, node.slice.value))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            if node.args[0].value in keys:
                out.append((node.lineno, node.args[0].value))
    return sorted(out)


def functions(tree: ast.AST) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def n_params(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    a = fn.args
    return len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default=str(Path(__file__).resolve().parents[1]))
    ap.add_argument("--list", action="store_true", help="print every design-document access with its line")
    a = ap.parse_args(argv)
    root = Path(a.root)
    keys = record_keys(root)
    print("design-document subscripts (x['key'], x.get('key')) outside dualdob/designdoc.py:")
    total = 0
    for rel in RENDERERS:
        p = root / rel
        if not p.exists():
            continue
        hits = string_accesses(ast.parse(p.read_text()), keys)
        total += len(hits)
        print(f"  {rel:32s} {len(hits):4d}")
        if a.list:
            for line, key in hits:
                print(f"      {rel}:{line}: {key!r}")
    print(f"  {'total':32s} {total:4d}")
    print("CLI commands (lines, parameters), longest first:")
    cmds = []
    for p in sorted((root / "dualdob" / "cli").glob("cmd_*.py")):
        for fn in functions(ast.parse(p.read_text())):
            if fn.name == "command":
                cmds.append((fn.end_lineno - fn.lineno + 1, n_params(fn), p.name))
    for lines, params, name in sorted(cmds, reverse=True)[:4] + [c for c in cmds if c[2] == "cmd_tune.py"]:
        print(f"  {name:32s} {lines:4d} lines {params:3d} parameters")
    long_fns = []
    for p in sorted((root / "dualdob").rglob("*.py")):
        for fn in functions(ast.parse(p.read_text())):
            n = fn.end_lineno - fn.lineno + 1
            if n > 80:
                long_fns.append((n, f"{p.relative_to(root)}:{fn.name}"))
    print(f"functions over 80 lines in dualdob/: {len(long_fns)}")
    if a.list:
        for n, where in sorted(long_fns, reverse=True):
            print(f"  {n:4d} {where}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
