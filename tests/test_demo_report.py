"""End to end: ``dualdob demo`` writes every file; the HTML report parses, holds every figure
(non-empty PNG) and table, and its numbers match design.json; the Python API returns
python-control transfer functions."""

from __future__ import annotations

import base64
import json
from html.parser import HTMLParser
from pathlib import Path

import control
import numpy as np
import pytest

from .conftest import run_cli_inprocess


class _Collect(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.figures: dict[str, bytes] = {}
        self.tables: dict[str, list[list[str]]] = {}
        self._fig: str | None = None
        self._table: str | None = None
        self._cell: list[str] | None = None
        self._row: list[str] | None = None
        self.stack: list[str] = []

    def handle_starttag(self, tag, attrs):  # noqa: ANN001
        a = dict(attrs)
        if tag not in ("img", "meta", "br", "link"):
            self.stack.append(tag)
        if tag == "figure":
            self._fig = a.get("id", "")
        elif tag == "img" and self._fig is not None:
            src = a.get("src", "")
            assert src.startswith("data:image/png;base64,")
            self.figures[self._fig] = base64.b64decode(src.split(",", 1)[1])
        elif tag == "table":
            self._table = a.get("id", "")
            self.tables[self._table] = []
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):  # noqa: ANN001
        assert self.stack and self.stack[-1] == tag, f"unbalanced </{tag}>"
        self.stack.pop()
        if tag == "figure":
            self._fig = None
        elif tag in ("td", "th") and self._row is not None:
            self._row.append("".join(self._cell or []))
            self._cell = None
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append(self._row or [])
        elif tag == "table":
            self._table = None

    def handle_data(self, data):  # noqa: ANN001
        if self._cell is not None:
            self._cell.append(data)


@pytest.fixture
def demo_dir(demo_output) -> Path:
    """The folder of the session's ``dualdob demo -o DIR --quiet`` run (tests/conftest.py; read only)."""
    r = demo_output.text
    assert "identified Ga~" in r.stdout and "band average" in r.stdout and "wrote:" in r.stdout
    return demo_output.folder


def test_demo_writes_every_file(demo_dir):
    for name in ("sweep.h5", "model.json", "fit.png", "design.json", "verify.json", "errors.png",
                 "dualdob_coeffs.h", "rejection.png", "report.html"):
        p = demo_dir / name
        assert p.is_file() and p.stat().st_size > 500, name
    assert not list(demo_dir.glob(".*"))  # no temporary files left


def test_report_parses_and_holds_every_figure(demo_dir):
    html = (demo_dir / "report.html").read_text()
    parser = _Collect()
    parser.feed(html)
    parser.close()
    for fig in ("fig-fit", "fig-rejection", "fig-acc_dob", "fig-fallback", "fig-jitter", "fig-errors"):
        png = parser.figures[fig]
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000, fig
    for tab in ("tab-params", "tab-predicted_rejection", "tab-constraints", "tab-disk_margins", "tab-fallback",
                "tab-jitter", "tab-table1", "tab-coefficients"):
        assert len(parser.tables[tab]) >= 3, tab


def test_report_numbers_match_design_json(demo_dir):
    parser = _Collect()
    parser.feed((demo_dir / "report.html").read_text())
    doc = json.loads((demo_dir / "design.json").read_text())
    pr = doc["predicted_rejection"]
    rows = parser.tables["tab-predicted_rejection"][1:]
    assert len(rows) == len(pr["freq_hz"])
    # the table prints 2 decimals: half a unit is 0.005 (0.006 for a value on the half)
    for row, f, e0, ed in zip(rows, pr["freq_hz"], pr["E0_db"], pr["Edual_db"]):
        assert float(row[0]) == pytest.approx(f)
        assert float(row[1]) == pytest.approx(e0, abs=0.006)
        assert float(row[3]) == pytest.approx(ed, abs=0.006)
    # the predicted noise line carries design.json's figures
    pn = doc["predicted_noise"]
    html = (demo_dir / "report.html").read_text()
    assert f"{pn['tuned']['rms_urad']:.3g} urad, three loops {pn['three_loops']['rms_urad']:.3g} urad" in html
    # the exported coefficients table is the header's SOS, stage by stage, for every filter
    import re

    hdr = (demo_dir / "dualdob_coeffs.h").read_text()
    table: dict[str, list[list[float]]] = {}
    key = ""
    for row in parser.tables["tab-coefficients"][1:]:
        key = row[0] or key
        table.setdefault(key, []).append([float(v) for v in row[3:9]])
    assert set(table) >= {"CFA", "CFA_GA", "CFP", "CFP_GP"}
    for key, stages in table.items():
        m = re.search(rf"DUALDOB_{key}_SOS\[\d+\] = \{{([^}}]*)\}}", hdr)
        assert m, key
        sos = np.array([float(v) for v in m.group(1).replace("\n", " ").split(",") if v.strip()]).reshape(-1, 6)
        # the table prints 9 significant digits (relative rounding <= 5e-9), the zeros exactly
        np.testing.assert_allclose(np.array(stages), sos, rtol=1e-8, atol=1e-12, err_msg=key)


def test_report_command_from_folder(demo_dir, tmp_path):
    out = tmp_path / "r.html"
    r = run_cli_inprocess("report", "--dir", str(demo_dir), "-o", str(out))
    assert r.returncode == 0, r.stderr
    parser = _Collect()
    parser.feed(out.read_text())
    assert {"fig-fit", "fig-rejection", "fig-acc_dob", "fig-errors"} <= set(parser.figures)
    # the time-domain table is rebuilt from verify.json's settings: same seed, same numbers
    ver = json.loads((demo_dir / "verify.json").read_text())
    rows = parser.tables["tab-table1"][1:]
    for row, vr in zip(rows, ver["rows"]):
        assert float(row[0]) == pytest.approx(vr["freq_hz"])
        # the table prints 4 significant digits: relative rounding <= 5e-4 (measured 4.9e-5)
        assert float(row[3]) == pytest.approx(vr["rms"]["dual_dob"] * 1e6, rel=1e-3)


def test_report_missing_explicit_file(tmp_path):
    r = run_cli_inprocess("report", "--design", str(tmp_path / "nope.json"), "-o", str(tmp_path / "r.html"))
    assert r.returncode == 2 and "no such file" in r.stderr
    assert not (tmp_path / "r.html").exists()


def test_api_transfer_functions(demo_dir, platform):
    """Every block as a python-control TransferFunction, equal to the design's own rationals."""
    import dualdob.app.api as dd
    from dualdob.designfile import load_design
    from dualdob.loops.algebra import LoopBlocks

    design = load_design(demo_dir / "design.json")
    tfs = dd.transfer_functions(design, platform)
    blocks = LoopBlocks.from_platform(platform, design)
    s = 2j * np.pi * np.array([0.5, 1.0, 5.0, 20.0, 300.0])
    assert set(tfs) == {"Ga", "Ga_model", "Gp_model", "Ca", "Cv", "Cp", "Cfa", "Cfp"}
    for name, g in tfs.items():
        assert isinstance(g, control.TransferFunction)
        # python-control holds the same coefficients: measured equal; 1e-10 allows its evaluation order
        np.testing.assert_allclose(np.asarray(g(s)).ravel(), getattr(blocks, name)(s), rtol=1e-10, err_msg=name)
    a = dd.analyze(design, platform=platform, freqs_hz=[1, 10])
    assert a.stability.stable


def test_demo_on_another_platform(tmp_path):
    """Nothing may hold only for the bundled reference: another plant (Ka x1.3, wn 8 Hz,
    xi 0.2, Ta 0.5 ms), other rates (4 kHz / 200 Hz) and latency (1 frame) run end to end; the
    identification covers the truth and the tuned design meets the in-band bound."""
    from dualdob.platform import reference_platform_path

    Ka, wn, xi, Ta = 3.439 / 1720 * 1.3, 2 * np.pi * 8, 0.2, 5e-4
    den = np.polymul([1 / wn**2, 2 * xi / wn, 1.0], [Ta, 1.0])
    text = reference_platform_path().read_text()
    old = "num = [3.439, 0.0, 0.0]\nden = [0.00035, 1.01, 29.63, 1720.0]"
    assert text.count(old) == 2
    text = text.replace(old, f"num = [{Ka!r}, 0.0, 0.0]\nden = [{', '.join(repr(float(v)) for v in den)}]")
    for a, b in (("fast_hz = 5000.0", "fast_hz = 4000.0"), ("ccd_hz = 100.0", "ccd_hz = 200.0"),
                 ("ccd_latency_frames = 2", "ccd_latency_frames = 1"), ("delay_frames = 2", "delay_frames = 1")):
        assert a in text
        text = text.replace(a, b, 1)
    plat = tmp_path / "other.toml"
    plat.write_text(text)
    r = run_cli_inprocess("demo", "--platform", str(plat), "-o", str(tmp_path / "out"), "--quiet", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for k, truth in (("Ka", Ka), ("wn", wn), ("xi", xi), ("Ta", Ta)):
        lo, hi = out["identified"][k]["ci95"]
        # a 95 % interval misses the truth one time in 20; then the estimate must still be within
        # 2e-3: measured errors at most 3.7e-4 relative, half-widths 2.7e-4 to 1.3e-3 (1.96 sd), so
        # 2e-3 is at least 3 sd of the widest
        assert lo <= truth <= hi or abs(out["identified"][k]["value"] / truth - 1) < 2e-3, k
    imp = out["improvement_db"]
    assert imp["tuned_worst_in_band"] <= 0.5 + 0.05 and imp["tuned_band_average"] < imp["paper_band_average"]
    assert out["verify"]["settings"]["fast_hz"] == 4000.0


def test_report_renders_in_headless_chromium(demo_dir, tmp_path_factory):
    """The report as a browser shows it: it loads with no console error or exception, and every
    figure is decoded and laid out visibly (non-zero size, displayed, inside the page). The
    full-page screenshot is kept at <pytest basetemp>/report_screenshot.png (printed below)."""
    from .browser import chromium_path, load_page

    if chromium_path() is None:
        pytest.skip("chromium not installed (.ci/run installs Debian's chromium package)")
    shot = tmp_path_factory.getbasetemp() / "report_screenshot.png"
    page = load_page(demo_dir / "report.html", shot)
    print(f"screenshot: {shot}")
    assert page.errors == [], page.errors
    assert page.title == "dualdob report"
    figs = {im["id"]: im for im in page.images}
    assert set(figs) >= {"fig-fit", "fig-rejection", "fig-acc_dob", "fig-fallback", "fig-jitter", "fig-errors"}
    for name, im in figs.items():
        assert im["complete"] and im["naturalWidth"] > 300 and im["naturalHeight"] > 200, (name, im)
        assert im["width"] > 300 and im["height"] > 200, (name, im)
        assert im["display"] != "none" and im["visibility"] == "visible" and im["opacity"] > 0.9, (name, im)
        assert 0 <= im["left"] and im["left"] + im["width"] <= page.width + 1 and im["top"] + im["height"] <= page.height + 1
    # the screenshot holds the whole page and is not blank where the figures are
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)
    assert abs(img.shape[0] - page.height) <= 2 and img.shape[1] >= 900
    for name, im in figs.items():
        top, left = int(im["top"]), int(im["left"])
        region = img[top: top + int(im["height"]), left: left + int(im["width"]), :3]
        assert region.std() > 0.05, f"{name} looks blank in the screenshot"


def _section(html: str, title: str) -> str:
    start = html.index(f"<h2>{title}</h2>")
    end = html.find("<h2>", start + 4)
    return html[start: end if end > 0 else None]


def test_report_opens_with_a_verdict(demo_dir):
    html = (demo_dir / "report.html").read_text()
    first = html.index("<h2>")
    assert html[first:].startswith("<h2>Verdict</h2>")
    parser = _Collect()
    parser.feed(html)
    rows = {r[0]: r for r in parser.tables["tab-verdict"][1:]}
    doc = json.loads((demo_dir / "design.json").read_text())
    assert rows["closed loop stable (true plant of the platform file)"][1] == "yes"
    n = sum(1 for v in doc["constraints"].values() if v["margin"] is not None)
    assert rows["every constraint met (tuning grid)"][1] == "yes" and f"{n} of {n} met" in rows["every constraint met (tuning grid)"][2]
    band = next(v for k, v in rows.items() if k.startswith("band figures"))
    assert f"band average {doc['objective']['band_average_db']:+.2f} dB" in band[2]
    jit = next(v for k, v in rows.items() if k.startswith("predicted jitter"))
    assert f"{doc['predicted_noise']['tuned']['rms_urad']:.2f} urad" in jit[2]
    assert any(k.startswith("disk margins") for k in rows) or any(k.startswith("classical margins") and "GM" in v[2]
                                                                   for k, v in rows.items())
    # the identified Gp carries two fit warnings: the verdict says so, its banner is not green (a row reads
    # NO), and the fit section lists them beside the figure
    assert rows["identified models without fit warnings"][1] == "NO"
    verdict = _section(html, "Verdict")
    assert "every constraint met" in verdict and 'class="callout ok"' not in verdict and 'class="callout warn"' in verdict
    assert "2 fit warning(s)" in verdict
    models = _section(html, "Identified models")
    assert models.index('id="note-fit_warnings"') < models.index('id="fig-fit"')
    assert "chi2/dof = 22" in models and "T1 = T2" in models
    assert "simulated on platform" in models and "identified from: -" not in models


def test_demo_says_the_cmsis_arrays_left_out_in_one_line(demo_dir, demo_output):
    """The demo's header leaves CMSIS arrays out (the default target runs the _REF arrays): one
    stderr line names them all, each as the header marks it (_OMITTED)."""
    r = demo_output.text
    lines = [ln for ln in r.stderr.splitlines() if "left out" in ln]
    hdr = (demo_dir / "dualdob_coeffs.h").read_text()
    import re

    omitted = re.findall(r"#define DUALDOB_(\w+)_CMSIS_(F32|Q31|Q15)_OMITTED 1", hdr)
    assert omitted and len(lines) == 1, r.stderr
    for key, fmt in omitted:
        assert re.search(rf"\b{key} [^;]*\b{fmt.lower()} ", lines[0]), (key, fmt, lines[0])


def test_report_verdict_fails_on_a_violated_constraint(demo_dir, platform):
    """The same design with one constraint's recorded margin negative: the headline says so."""
    from dualdob.app.report import ReportInputs, _analysis, verdict
    from dualdob.designfile import load_design

    doc = json.loads((demo_dir / "design.json").read_text())
    key = next(iter(doc["constraints"]))
    doc["constraints"][key]["margin"] = -0.5
    inp = ReportInputs(platform=platform, design=load_design(demo_dir / "design.json"), design_doc=doc)
    headline, ok, checks = verdict(inp, _analysis(inp))
    assert not ok and "constraints NOT met" in headline
    assert any(c.ok is False and key in c.figure for c in checks)


def test_report_text_brackets_settings_table(demo_dir):
    html = (demo_dir / "report.html").read_text()
    design = _section(html, "Design")
    assert "Cfa = (" in design and ") / (" in design
    ver = _section(html, "Time-domain verification (Table 1, Fig. 11 style)")
    assert "settings {" not in ver and 'id="tab-settings"' in ver
    parser = _Collect()
    parser.feed(html)
    settings = {r[0]: r[1] for r in parser.tables["tab-settings"][1:]}
    v = json.loads((demo_dir / "verify.json").read_text())["settings"]
    assert settings["seed"] == str(v["seed"]) and float(settings["duration_s"]) == v["duration_s"]


def test_fit_phase_is_unwrapped(demo_dir):
    """Gp's phase passes -180 deg near 60 Hz: fit.png and the report draw it continuous."""
    from dualdob.modelfile import load_model
    from dualdob.sysid.plot import fit_figure

    fig = fit_figure(load_model(demo_dir / "model.json"))
    phase_axes = [a for a in fig.axes if a.get_ylabel() == "phase [deg]"]
    assert len(phase_axes) == 2
    gp = phase_axes[1]
    fit_line = gp.get_lines()[-1]
    y = fit_line.get_ydata()
    assert y.min() < -180 and np.abs(np.diff(y)).max() < 30    # past -180 deg without a 360 deg jump
    # the measured points sit on the fit's branch
    pts = [ln for ln in gp.get_lines() if ln.get_linestyle() == "None" or ln.get_marker() == "."]
    data_y = np.concatenate([ln.get_ydata() for ln in pts]) if pts else np.array([])
    assert data_y.size and data_y.min() < -180 and data_y.max() < 0


def test_same_colours_for_paper_and_tuned_everywhere(platform, demo_dir):
    """tune --plot, demo, analyze --plot and the report draw a design with one style, whatever
    the order the designs come in."""
    from dualdob.app.figures import ShownDesign, rejection_figure
    from dualdob.designfile import load_design
    from dualdob.plotting import DESIGN_STYLES, STRUCTURE_COLORS

    tuned = load_design(demo_dir / "design.json")
    for order in ((("tuned", tuned), ("paper", platform.design("paper"))),
                  (("paper", platform.design("paper")), ("tuned", tuned))):
        fig = rejection_figure(platform, [ShownDesign(r, r, d) for r, d in order])
        top, bottom = fig.axes
        for ln in bottom.get_lines():
            if ln.get_label() in DESIGN_STYLES:
                from matplotlib.colors import to_hex

                assert to_hex(ln.get_color()) == to_hex(DESIGN_STYLES[ln.get_label()]["color"])
                assert ln.get_linestyle() == DESIGN_STYLES[ln.get_label()]["ls"]
        for ln in top.get_lines():
            lab = ln.get_label()
            if lab.startswith("Dual-DOB"):
                from matplotlib.colors import to_hex

                assert to_hex(ln.get_color()) == to_hex(STRUCTURE_COLORS["dual_dob"])
                assert ln.get_linestyle() == DESIGN_STYLES["paper" if "paper" in lab else "tuned"]["ls"]


def test_header_comment_pole_radius_is_computed(demo_dir):
    import re

    hdr = (demo_dir / "dualdob_coeffs.h").read_text()
    m = re.search(r"near the unit circle \(here pole radius (\w+) ([0-9.]+)", hdr)
    assert m, "comment missing"
    from dualdob.app import api
    from dualdob.designfile import load_design

    exp = api.export(load_design(demo_dir / "design.json"))
    worst = max(exp.filters, key=lambda ef: ef.worst_radius["f64"])
    # the header prints the radius with 5 decimals: half a unit is 5e-6
    assert m.group(1) == worst.key and float(m.group(2)) == pytest.approx(worst.worst_radius["f64"], abs=6e-6)
    paper = max(api.export("paper").filters, key=lambda ef: ef.worst_radius["f64"])
    assert abs(worst.worst_radius["f64"] - paper.worst_radius["f64"]) > 1e-5   # this design's, not fixed text


# ------------------------------------------------------------------ margin, fallback, firmware, jitter goals in the report
def _tables(html: str) -> dict[str, list[list[str]]]:
    parser = _Collect()
    parser.feed(html)
    return parser.tables


def test_report_goal_verdicts_match_design_json(demo_dir):
    """One verdict line per goal, its figures design.json's: the tightest disk-margin point
    (smallest alpha over its goal), the ACC-only worst excess against the limit, Cfa = 0, the
    firmware check's worst realisation (largest error over bound)."""
    doc = json.loads((demo_dir / "design.json").read_text())
    rows = {r[0]: r for r in _tables((demo_dir / "report.html").read_text())["tab-verdict"][1:]}
    dm = doc["disk_margins"]
    tight = min(("u", "r_a", "v"), key=lambda p: dm["design"][p]["alpha"] / dm["goal"][p]["alpha"])
    d, g = dm["design"][tight], dm["goal"][tight]
    row = rows["disk margins met at u, r_a, v (balanced disks)"]
    assert row[1] == ("yes" if dm["met"] else "NO")
    assert (f"tightest at {tight}: GM {d['gain_margin_db']:.2f} dB / PM {d['phase_margin_deg']:.1f} deg at "
            f"{d['freq_hz']:.3g} Hz against the goal GM {g['gain_margin_db']:.2f} dB / PM {g['phase_margin_deg']:.1f} deg") in row[2]
    assert not any(k.startswith("classical margins") for k in rows)      # disk margins replace them
    ao = doc["fallback"]["acc_only"]
    row = rows["fallback ACC-DOB alone (Cfp = 0) within its limit"]
    assert row[1] == ("yes" if ao["design"]["worst_db"] <= ao["limit_db"] else "NO")
    assert (f"worst in band {ao['design']['worst_db']:+.2f} dB over three loops at {ao['design']['freq_hz']:.3g} Hz "
            f"against the limit {ao['limit_db']:+.2f} dB; paper's design {ao['paper']['worst_db']:+.2f} dB") in row[2]
    co = doc["fallback"]["cfa_off"]
    row = rows["fallback Cfa = 0 (Cfp on) stable"]
    assert row[1] == ("yes" if co["stable"] else "NO") and f"{co['spectral_radius']:.6f}" in row[2]
    fw = doc["firmware"]
    worst = max(fw["checks"], key=lambda c: c["error"] / c["bound"])
    row = rows[f"firmware format check ({fw['format']}) passed"]
    assert row[1] == ("yes" if fw["ok"] else "NO")
    assert f"worst {worst['filter']} ({worst['realisation']}) {worst['error']:.3g} of the output peak" in row[2]
    n_ok = sum(c["ok"] for c in fw["checks"])
    assert f"{n_ok} of {len(fw['checks'])} realisations within the bound" in row[2]


def test_report_goal_verdict_fails_when_a_goal_is_missed(demo_dir, platform):
    """The recorded ACC-only excess above its limit, and Cfa = 0 unstable: both lines say NO,
    the headline names them, the verdict is not ok."""
    from dualdob.app.report import ReportInputs, _analysis, verdict
    from dualdob.designfile import load_design

    doc = json.loads((demo_dir / "design.json").read_text())
    doc["fallback"]["acc_only"]["design"]["worst_db"] = doc["fallback"]["acc_only"]["limit_db"] + 0.4
    doc["fallback"]["cfa_off"]["stable"] = False
    inp = ReportInputs(platform=platform, design=load_design(demo_dir / "design.json"), design_doc=doc)
    headline, ok, checks = verdict(inp, _analysis(inp))
    assert not ok and "goal NOT met: fallback ACC-DOB alone, fallback Cfa = 0" in headline
    assert [c.ok for c in checks if c.what.startswith("fallback")] == [False, False]


def test_report_disk_margin_table_matches_design_json(demo_dir):
    doc = json.loads((demo_dir / "design.json").read_text())
    dm = doc["disk_margins"]
    tab = _tables((demo_dir / "report.html").read_text())["tab-disk_margins"]
    assert tab[0] == ["", "three loops", "paper's design", "tuned design", "goal", "tuned design"]   # column groups
    assert tab[1][1:5] == ["GM [dB]", "PM [deg]"] * 2
    assert [r[0].split(" ")[0] for r in tab[2:]] == ["u", "r_a", "v"]
    for row, p in zip(tab[2:], ("u", "r_a", "v")):
        # GM printed with 2 decimals, PM with 1 (half a unit: 0.005 dB, 0.05 deg), the frequency with
        # 3 significant digits (relative rounding <= 5e-3); each tolerance a little above
        for j, col in enumerate(("three_loops", "paper", "design", "goal")):
            assert float(row[1 + 2 * j]) == pytest.approx(dm[col][p]["gain_margin_db"], abs=0.006), (p, col)
            assert float(row[2 + 2 * j]) == pytest.approx(dm[col][p]["phase_margin_deg"], abs=0.06), (p, col)
        assert float(row[9]) == pytest.approx(dm["design"][p]["freq_hz"], rel=6e-3)
        assert row[10] == ("yes" if dm["design"][p]["alpha"] >= dm["goal"][p]["alpha"] * (1 - 1e-6) else "NO")


def test_fallback_figure_is_design_json_acc_only(demo_dir, platform):
    """The fallback figure's curves, in band, peak at design.json's ACC-only worst excess (the
    tuned and the paper's design), the limit line is the goal's; the figure spans a decade either
    side of the band."""
    from dualdob.app.figures import fallback_figure, shown_designs
    from dualdob.designfile import load_design

    doc = json.loads((demo_dir / "design.json").read_text())
    ao = doc["fallback"]["acc_only"]
    band = tuple(doc["inputs"]["options"]["band_hz"])
    fig = fallback_figure(platform, shown_designs(platform, load_design(demo_dir / "design.json")), band,
                          limit_db=ao["limit_db"])
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    for label, key in ((doc["name"], "design"), ("paper", "paper")):
        f, y = lines[label].get_xdata(), lines[label].get_ydata()
        assert f[0] == pytest.approx(band[0] / 10) and f[-1] == pytest.approx(band[1] * 10)
        inband = (f >= band[0]) & (f <= band[1])
        # the figure's 600-point grid against the goal's own: measured 0.0036 dB apart; 0.04 is 10x
        assert y[inband].max() == pytest.approx(ao[key]["worst_db"], abs=0.04), label
        marker = next(c for c in fig.axes[0].collections if c.get_label().startswith(f"{label}: worst in band"))
        assert marker.get_offsets()[0][1] == pytest.approx(ao[key]["worst_db"], abs=0.04)
    lim = lines[f"limit {ao['limit_db']:+g} dB"]
    assert list(lim.get_ydata()) == [ao["limit_db"]] * 2 and list(lim.get_xdata()) == list(band)
    import matplotlib.pyplot as plt

    plt.close(fig)


def _jitter_rows(tab: list[list[str]]) -> dict[str, dict[str, float]]:
    hdr = tab[0]
    return {r[0]: {h: float(v) for h, v in zip(hdr[1:], r[1:]) if v != "-"} for r in tab[1:]}


def test_report_jitter_budget_from_predicted_noise(demo_dir):
    """Without a disturbance PSD the budget is design.json's predicted_noise (white noise),
    and the section says so; each row's parts add in quadrature to its total."""
    html = (demo_dir / "report.html").read_text()
    sec = _section(html, "Jitter budget")
    assert "Source: predicted_noise" in sec and 'id="fig-jitter"' in sec
    rows = _jitter_rows(_tables(html)["tab-jitter"])
    pn = json.loads((demo_dir / "design.json").read_text())["predicted_noise"]
    name = json.loads((demo_dir / "design.json").read_text())["name"]
    # the table prints 2 decimals: half a unit is 0.005 (0.006 for a value on the half); the quadrature sum of
    # parts each rounded by <= 0.005 is off by <= 0.005 sqrt(n_parts) + 0.005 < 0.02
    for label, key in (("three loops", "three_loops"), ("paper", "paper_design"), (name, "tuned")):
        r = rows[label]
        assert r["total"] == pytest.approx(pn[key]["rms_urad"], abs=0.006)
        for part, v in pn[key]["by_source_urad"].items():
            assert r[part] == pytest.approx(v, abs=0.006)
        assert np.sqrt(sum(v ** 2 for k, v in r.items() if k != "total")) == pytest.approx(r["total"], abs=0.02)


def test_report_jitter_budget_with_a_disturbance_psd(demo_dir, platform):
    """With design.json's ``jitter`` (what tune --disturbance-psd writes; here made by
    jitter_budget on the bundled PSD file) the section shows its budgets, disturbance first;
    the stacked bars reach each total and each segment is the part's share of the variance."""

    from dualdob.app.figures import Budget, budget_segments, jitter_figure
    from dualdob.app.htmlreport import render
    from dualdob.app.report import ReportInputs, _jitter_section, goal_verdicts
    from dualdob.designfile import load_design
    from dualdob.loops.jitter import jitter_budget
    from dualdob.psdfile import example_psd_path, read_psd

    psd = read_psd(example_psd_path())
    design = load_design(demo_dir / "design.json")
    doc = json.loads((demo_dir / "design.json").read_text())
    doc["jitter"] = {"psd": psd.to_dict(), "objective": "band", "budgets": {
        k: jitter_budget(platform, d, psd, label=k).to_dict()
        for k, d in (("three loops", None), ("paper", platform.design("paper")), (design.name, design))}}
    sec = _jitter_section(ReportInputs(platform=platform, design=design, design_doc=doc))
    html = render("t", [sec])
    assert "Source: jitter (design.json): base disturbance PSD base_rate_flat_1-20Hz.csv" in html
    tab = _tables(html)["tab-jitter"]
    assert tab[0] == ["design", "total", "disturbance", "accel white", "gyro white", "ccd"]
    rows = _jitter_rows(tab)
    # printed digits as in test_report_jitter_budget_from_predicted_noise (0.006; 0.02 in quadrature)
    for k, b in doc["jitter"]["budgets"].items():
        assert rows[k]["total"] == pytest.approx(b["total_urad"], abs=0.006)
        assert rows[k]["disturbance"] == pytest.approx(b["parts_urad"]["disturbance"], abs=0.006)
        assert np.sqrt(sum(v ** 2 for kk, v in rows[k].items() if kk != "total")) == pytest.approx(rows[k]["total"], abs=0.02)
    # the verdict's jitter line: the tuned total against the others
    jit = next(c for c in goal_verdicts(doc) if c.what.startswith("predicted jitter"))
    tot = {k: b["total_urad"] for k, b in doc["jitter"]["budgets"].items()}
    assert jit.figure.startswith(f"{tot[design.name]:.2f} urad RMS against {tot['three loops']:.2f} urad for three loops")
    # the bars: one stack per design reaching its total, segments the shares of the variance
    budgets = [Budget(k, "tuned", b["total_urad"], b["parts_urad"]) for k, b in doc["jitter"]["budgets"].items()]
    fig = jitter_figure(budgets)
    ax = fig.axes[0]
    heights: dict[float, float] = {}
    for patch in ax.patches:
        heights[round(patch.get_x(), 6)] = heights.get(round(patch.get_x(), 6), 0.0) + patch.get_height()
    # the segments' heights sum to the total: measured 2.1e-16 relative; 1e-9 allows the summation only
    assert sorted(heights.values()) == pytest.approx(sorted(tot.values()), rel=1e-9)
    seg = budget_segments(budgets[0])
    share = {k: v ** 2 / budgets[0].total_urad ** 2 for k, v in budgets[0].parts_urad.items()}
    assert {k: v / budgets[0].total_urad for k, v in seg.items()} == pytest.approx(share)
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_report_renders_an_older_design_json(demo_dir, platform):
    """A design.json without the goal fields (no disk_margins, fallback, firmware, jitter,
    predicted_noise): the report renders with the classical margins in the verdict and neither
    the robustness nor the jitter section."""
    from dualdob.app.report import ReportInputs, build_report
    from dualdob.designfile import load_design

    doc = json.loads((demo_dir / "design.json").read_text())
    for k in ("disk_margins", "fallback", "firmware", "notch_box_hz", "jitter", "predicted_noise"):
        doc.pop(k, None)
    html = build_report(ReportInputs(platform=platform, design=load_design(demo_dir / "design.json"), design_doc=doc,
                                     verify_settings={"duration_s": 2.0, "transient_s": 1.0, "freqs_hz": [2.0]}))
    rows = {r[0]: r for r in _tables(html)["tab-verdict"][1:]}
    classical = rows["classical margins, dual-DOB loops (disk margins: not in this design.json)"]
    assert "GM" in classical[2] and "PM" in classical[2]
    assert not any(k.startswith(("disk margins", "fallback", "firmware", "predicted jitter")) for k in rows)
    assert "<h2>Robustness and fallback modes</h2>" not in html and "<h2>Jitter budget</h2>" not in html
    assert "every constraint met" in _section(html, "Verdict") and "goal" not in rows


def test_figure_examples():
    """The Examples of the report's figures (fallback, jitter bars, segment heights) run."""
    import doctest
    import importlib

    mod = importlib.import_module("dualdob.app.figures")
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert res.attempted >= 5 and res.failed == 0
