"""The domain names an option by its field; the command line words it with its flag.

Oracles: the flags are read from the click commands themselves (``--help`` shows the same
``opts``), and the field names from the API's signatures (:func:`inspect.signature`), so neither
side of a round trip is the table under test.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import click
import pytest

from dualdob.app import api
from dualdob.cli.optionnames import RENAMED, option_namer
from dualdob.errors import DualdobInputError, OptionError, SpecificationError
from dualdob.fleet.lot import LotSpreads

from .structurescript import load_structure

ROOT = Path(__file__).resolve().parents[1]


def test_no_raise_outside_the_cli_names_a_flag():
    found = load_structure().flag_raises(ROOT)
    assert found == {}, f"raises naming a --flag (name the field with DualdobInputError.on): {found}"


def test_the_scanner_sees_a_flag_in_an_f_string_raise(tmp_path):
    # the scan is only as good as its regex: one raise it must see, two it must not
    pkg = tmp_path / "dualdob" / "tuning"
    pkg.mkdir(parents=True)
    (pkg / "x.py").write_text('def f(v):\n    raise ValueError(f"--band: {v} is empty")\n'
                              'def g():\n    raise ValueError("a---b and x--y are not flags")\n'
                              'def h():\n    raise ValueError("{band_hz} is empty")\n')
    assert load_structure().flag_raises(tmp_path) == {"dualdob/tuning/x.py": [2]}


def test_api_gets_the_field_and_the_cli_the_flag(cli, tmp_path):
    assert "duration_s" in inspect.signature(api.verify).parameters
    with pytest.raises(SpecificationError) as ei:
        api.verify("paper", duration_s=0.0)
    assert str(ei.value) == "duration_s must be a positive number of seconds, got 0.0"
    assert ei.value.fields == ("duration_s",)

    png = tmp_path / "verify.png"
    r = cli("verify", "--paper", "--duration", "0", "--plot", str(png))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["dualdob: error: --duration must be a positive number of seconds, got 0.0"]
    assert not png.exists()


def test_a_field_named_otherwise_than_its_flag_is_worded_from_the_table(cli, tmp_path):
    # the field is LotSpreads.Ka, the flag --spread-ka (RENAMED); the API reads the field
    with pytest.raises(SpecificationError, match=r"^Ka: 0.9 must lie in \[0, 0.5\]"):
        LotSpreads(Ka=0.9).validate()
    r = cli("simulate", "fleet", "--units", "2", "--spread-ka", "0.9", "-o", str(tmp_path / "sweeps"))
    assert r.returncode == 2
    assert r.stderr.strip() == "dualdob: error: --spread-ka: 0.9 must lie in [0, 0.5] (a relative spread)"
    assert not (tmp_path / "sweeps").exists()


def test_a_field_spelled_like_its_flag_needs_no_table():
    assert option_namer(("export",))("firmware_format") == "--firmware-format"   # parameter 'target'
    assert option_namer(("platform", "init"))("Ca") == "--ca"                      # parameter 'ca_text'
    assert option_namer(("platform", "init"))("model_path") == "--from"            # parameter 'model_path'
    assert option_namer(("verify",))("no_such_field") is None


def _command(path: tuple[str, ...]) -> click.Command:
    from dualdob.cli.main import cli

    cmd: click.Command = cli
    for word in path:
        assert isinstance(cmd, click.Group), path
        cmd = cmd.get_command(click.Context(cli), word)
        assert cmd is not None, path
    return cmd


@pytest.mark.parametrize("path", sorted(RENAMED))
def test_every_renamed_flag_is_one_of_its_commands(path):
    cmd = _command(path)
    flags = {o for p in cmd.params if isinstance(p, click.Option) for o in p.opts}
    for field, flag in RENAMED[path].items():
        if flag.endswith("-*"):          # a family of flags: --robust-* is --robust-margin, --robust-ka, ...
            assert any(f.startswith(flag[:-1]) for f in flags), (path, field, flag)
        else:
            assert flag in flags, (path, field, flag)


def test_another_commands_field_is_its_flag_there_and_its_last_part_for_the_api():
    e = SpecificationError.on("model", "identify with {identify.ga_form} paper")
    assert str(e) == "model: identify with ga_form paper"
    assert e.render(option_namer(("excite",))) == "--plan: identify with --ga-form paper"


def test_a_plain_message_keeps_its_braces_and_is_not_reworded():
    e = SpecificationError("unknown noise entries {'x'} and {band_hz}")
    e.name_options(lambda f: "--band")
    assert str(e) == "unknown noise entries {'x'} and {band_hz}" and e.fields == ()


def test_option_error_is_the_same_template():
    a, b = OptionError("order", "{order} is outside 2..6"), SpecificationError.on("order", "{order} is outside 2..6")
    assert str(a) == str(b) == "order: order is outside 2..6"
    assert isinstance(OptionError.on("order", "x"), OptionError)
    assert isinstance(b, DualdobInputError) and not isinstance(b, OptionError)


def test_a_message_quoting_another_keeps_its_fields():
    inner = SpecificationError.on("band_hz", "{band_hz} is empty")
    outer = SpecificationError.on(None, f"{inner.template}; widen it")
    assert str(outer) == "band_hz: band_hz is empty; widen it"
    assert outer.render({"band_hz": "--band"}.get) == "--band: --band is empty; widen it"


def test_a_default_option_of_the_domain_is_its_field(platform):
    # check_freqs is given no flag by the API: it names the field, which analyze words as --freqs
    from dualdob.loops.analysis import check_freqs

    with pytest.raises(SpecificationError) as ei:
        check_freqs([], platform)
    assert str(ei.value) == "freqs_hz: no frequencies given; pass e.g. freqs_hz 1,2,3,10"
    assert ei.value.render(option_namer(("analyze",))) == "--freqs: no frequencies given; pass e.g. --freqs 1,2,3,10"


def test_identify_words_a_reader_error_with_its_flags(cli, tmp_path):
    # read_csv_timeseries names the field of its keyword; identify's own flag is --input-col
    from dualdob.sysid import read_csv_timeseries

    p = tmp_path / "u.csv"
    p.write_text("1,2\n" * 30)
    assert "input_col" in inspect.signature(read_csv_timeseries).parameters
    with pytest.raises(DualdobInputError) as ei:
        read_csv_timeseries(p, 10.0, 7, 1, "acceleration")
    assert str(ei.value) == f"{p}: input_col 7 out of range; the file has columns 0-1"
    out = tmp_path / "model.json"
    r = cli("identify", str(p), "--fs", "10", "--input-col", "7", "-o", str(out))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"dualdob: error: {p}: --input-col 7 out of range; the file has columns 0-1"]
    assert not out.exists()


def test_excite_words_a_line_grid_error_with_its_flags():
    # line_grid's keywords are period_s and fs_hz; excite spells them --period and --fs (RENAMED)
    from dualdob.excite.lines import line_grid

    assert {"period_s", "fs_hz"} <= set(inspect.signature(line_grid).parameters)
    with pytest.raises(SpecificationError) as ei:
        line_grid((0.5, 10.0), 100.0, period_s=1.0)
    assert str(ei.value).startswith("period_s: one period of 1 s (df = 1 Hz) does not hold the lowest line 0.5 Hz")
    assert ei.value.render(option_namer(("excite",))).startswith("--period: one period of 1 s")


def test_a_file_kind_hint_names_another_commands_flag(cli, tmp_path):
    # sniff's hints are templates of other commands' fields: --plot even under report, which has none
    from dualdob.sniff import expect

    png = tmp_path / "fig.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    with pytest.raises(DualdobInputError) as ei:
        expect(png, {"model"}, "report")
    assert str(ei.value) == f"{png} is an image, not an input of report; it is an output (plot_path); pass the data file instead"
    out = tmp_path / "report.html"
    r = cli("report", "--model", str(png), "-o", str(out))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"dualdob: error: {png} is an image, not an input of report --model; it is an output (--plot); pass the data file instead"]
    assert not out.exists()


# ------------------------------------------------------------------- warnings and texts returned as data
#: Flag text that stays spelled out whoever reads it: (module, a piece of the string) -> why.
FLAG_TEXT_KEPT = {
    ("dualdob/app/report.py", "dualdob tune --model model.json -o design.json"):
        "a command line the reader copies to make the design the report lacks",
    ("dualdob/firmware/creference.py", "exported with --controllers"):
        "a comment of the generated C header, read by a firmware engineer beside the command that wrote it",
    ("dualdob/firmware/export.py", "'dualdob verify --discrete' simulates"):
        "a comment of the generated C header: the command whose simulation the calling sequence matches",
    ("dualdob/app/platforminit.py", "(platform init --design-loops)"):
        "a comment of the generated platform file: the command line that designed the block",
    ("dualdob/app/platforminit.py", "designed by --design-loops"):
        "a comment of the generated platform file: the command line that designed the controllers",
    ("dualdob/app/platforminit.py", "(--ca, --cv, --cp)"):
        "a comment of the generated platform file: the command line that gave the controllers",
}


def flag_strings_not_kept() -> list[str]:
    """``file:line: text`` of each string constant outside the CLI (docstrings aside) that names a
    flag and is not in :data:`FLAG_TEXT_KEPT`."""
    return [f"{rel}:{line}: {text[:90]!r}" for rel, line, text in load_structure().flag_strings(ROOT)
            if not any(rel == mod and piece in text for mod, piece in FLAG_TEXT_KEPT)]


def test_no_string_outside_the_cli_names_a_flag():
    bad = flag_strings_not_kept()
    assert not bad, ("strings naming a --flag outside dualdob/cli/ (name the field: Worded, DualdobWarning.on):\n"
                     + "\n".join(bad))
    found = load_structure().flag_strings(ROOT)
    stale = [k for k in FLAG_TEXT_KEPT if not any(rel == k[0] and k[1] in text for rel, _, text in found)]
    assert not stale, f"FLAG_TEXT_KEPT entries that match no string any more: {stale}"


def test_the_string_rule_fails_on_a_planted_flag(tmp_path, monkeypatch):
    """The rule itself: a constant and an f-string's text naming a flag are reported, with their
    lines; docstrings, a template's ``{field}``, ``x--y`` and the CLI's own strings are not."""
    pkg = tmp_path / "dualdob" / "sysid"
    pkg.mkdir(parents=True)
    (tmp_path / "dualdob" / "cli").mkdir()
    (tmp_path / "dualdob" / "cli" / "cmd_x.py").write_text('HELP = "pass --force"\n')
    (pkg / "x.py").write_text(
        '"""Module doc: --sampling auto."""\n'
        'NOTE = "written because of --force"\n'
        'def f(v):\n'
        '    """Doc: --fix-ta."""\n'
        '    return f"{v} Hz, given with --fs", "{sampling} zoh", "a---b and x--y"\n'
        'class C:\n'
        '    """--gp-form."""\n')
    monkeypatch.setattr(__import__(__name__, fromlist=["ROOT"]), "ROOT", tmp_path)
    assert [b.split(": ", 1)[0] for b in flag_strings_not_kept()] == ["dualdob/sysid/x.py:2", "dualdob/sysid/x.py:5"]


def test_a_worded_text_is_the_field_for_the_api_and_the_flag_on_the_cli():
    from dualdob.errors import Worded, reworded, template_of

    w = Worded("{identify.sampling} auto: fitted as continuous; pass {identify.fix_ta_s}")
    assert w == "sampling auto: fitted as continuous; pass fix_ta_s" and isinstance(w, str)
    assert w.fields == ("identify.sampling", "identify.fix_ta_s")
    # another command's fields are its flags under any command (here tune's)
    assert w.render(option_namer(("tune",))) == "--sampling auto: fitted as continuous; pass --fix-ta"
    quoted = Worded(f"{template_of(w)} (written anyway)")
    assert reworded({"w": [quoted, 1]}, option_namer(("identify",))) == {
        "w": ["--sampling auto: fitted as continuous; pass --fix-ta (written anyway)", 1]}


def test_a_warning_prints_the_running_commands_flags(capsys):
    # a DualdobWarning raised under a command, shown by main's showwarning: its field in the flag
    import importlib
    import warnings

    from dualdob.cli.optionnames import named_errors, running_names
    from dualdob.errors import DualdobWarning

    @click.command()
    @click.option("--duration", "duration_s", type=float)
    def cmd(duration_s):
        warnings.warn(DualdobWarning.on(None, "a record of {duration_s} s holds one period"), stacklevel=1)

    named_errors(cmd, ("verify",))
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = importlib.import_module("dualdob.cli.main")._show_warning
        cmd.main(["--duration", "1"], standalone_mode=False)
    assert capsys.readouterr().err == "dualdob: warning: a record of --duration s holds one period\n"
    assert running_names()("duration_s") is None        # outside the command: the field again
    assert str(DualdobWarning.on(None, "a record of {duration_s} s")) == "a record of duration_s s"


@pytest.fixture(scope="module")
def accel_as_velocity_csv(tmp_path_factory) -> Path:
    """Acceleration data (a chirp through the platform's Ga) to be declared velocity data."""
    import numpy as np

    from dualdob.platform import load_platform
    from dualdob.sysid.synthetic import broadband

    e = broadband(load_platform().Ga, "acceleration", kind="chirp", fs_hz=5000, duration_s=4, noise_sd=0.01, seed=1)
    p = tmp_path_factory.mktemp("words") / "accel.csv"
    np.savetxt(p, np.column_stack([e.input, e.output]), delimiter=",", fmt="%.10g")
    return p


def test_forced_fit_warns_with_its_flags_on_the_cli_and_its_fields_in_the_api(accel_as_velocity_csv, cli, tmp_path):
    # acceleration data declared velocity, forced: the note names --force, the likely cause the
    # reader's flags; the rate given names --fs (printed, and in the model.json identify writes)
    import json
    import warnings

    from dualdob.sysid import identify
    from dualdob.sysid.sources import InputOptions, read_input

    out = tmp_path / "m.json"
    r = cli("identify", str(accel_as_velocity_csv), "--fs", "5000", "--experiment", "velocity", "--gp-form", "lag2",
            "--force", "-o", str(out))
    assert r.returncode == 0, r.stderr
    cause = ("(written because of --force; likely cause: data of the other experiment (--experiment), wrong or swapped "
             "columns (--input-col/--output-col, --record, --var) or other units (mV, deg/s, g))")
    assert cause + "\n" in r.stdout
    diag = json.loads(out.read_text())["diagnostics"]
    assert any(w.endswith(cause) for w in diag["warnings"]), diag["warnings"]
    assert diag["assumptions"]["fs_hz"] == "5000 Hz, given with --fs (a text file carries no sample rate)"

    src = read_input(str(accel_as_velocity_csv), InputOptions(experiment="velocity", fs_hz=5000.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = identify(src.sweep, assumptions=src.info, hold_known=False, gp_form="lag2", force=True)
    api_cause = ("(written because of force; likely cause: data of the other experiment (experiment), wrong or swapped "
                 "columns (input_col/output_col, record, var) or other units (mV, deg/s, g))")
    assert any(w.endswith(api_cause) for w in res.warnings), res.warnings
    assert res.model.diagnostics["assumptions"]["fs_hz"] == "5000 Hz, given with fs_hz (a text file carries no sample rate)"


def test_the_sampling_rule_prints_its_flag_and_reads_its_field_in_the_api(accel_as_velocity_csv, cli, tmp_path):
    # the same record as acceleration data: `auto` says why it fits through the hold, naming --sampling
    import json
    import warnings

    from dualdob.sysid import identify
    from dualdob.sysid.sampling import resolve_sampling
    from dualdob.sysid.sources import InputOptions, read_input

    out = tmp_path / "m.json"
    r = cli("identify", str(accel_as_velocity_csv), "--fs", "5000", "-o", str(out))
    assert r.returncode == 0, r.stderr
    why = ("--sampling auto: the fit band reaches 273.4 Hz, above a tenth of the Nyquist rate (250 Hz at fs = 5000 Hz), "
           "so it is fitted through a zero-order hold (a continuous fit would misplace its resonances); --sampling none "
           "fits it as continuous")
    assert f"sampling: {why}\n" in r.stdout
    assert json.loads(out.read_text())["diagnostics"]["sampling"]["why"] == why
    src = read_input(str(accel_as_velocity_csv), InputOptions(fs_hz=5000.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = identify(src.sweep, assumptions=src.info, hold_known=False)
    assert res.model.diagnostics["sampling"]["why"] == why.replace("--sampling", "sampling")
    _, held = resolve_sampling("auto", from_ts=True, hold_known=True, fs_hz=4000.0, band_top_hz=100.0)
    assert held.startswith("sampling auto: a sweep file's time series")
    assert held.render(option_namer(("identify",))).startswith("--sampling auto: a sweep file's time series")


def test_the_realisability_refusal_names_tune_and_export_flags(cli, platform, tmp_path):
    from dualdob.designfile import DESIGN_SCHEMA, DESIGN_VERSION, write_design
    from dualdob.firmware import InexactRealisationError, export_header

    from .test_realisability import EDGE

    with pytest.raises(InexactRealisationError) as ei:
        export_header(platform, EDGE, formats="f32", target="cmsis-f32")
    assert str(ei.value).endswith("retune with 'dualdob tune firmware_format cmsis-f32', export with firmware_format "
                                  "delta-f32, or pass on_inexact to write it anyway")
    dj, out = tmp_path / "design.json", tmp_path / "c.h"
    tf = lambda g: {"num": g.num.tolist(), "den": g.den.tolist()}  # noqa: E731
    write_design(dj, {"schema": DESIGN_SCHEMA, "version": DESIGN_VERSION, "name": "edge", "Cfa": tf(EDGE.Cfa),
                      "Cfp": tf(EDGE.Cfp), "models": {"Ga": tf(platform.Ga_model), "Gp": tf(platform.Gp_model),
                                                      "delay_s": platform.model_delay_s}})
    r = cli("export", str(dj), "-o", str(out), "--firmware-format", "cmsis-f32")
    assert r.returncode == 2 and r.stderr.strip().endswith(
        "retune with 'dualdob tune --firmware-format cmsis-f32', export with --firmware-format delta-f32, "
        "or pass --allow-inexact to write it anyway")
    # written anyway, the refusal is a warning that names the same flags
    r = cli("export", str(dj), "-o", str(out), "--allow-inexact", "--firmware-format", "cmsis-f32")
    assert r.returncode == 0 and "or pass --allow-inexact to write it anyway\n" in r.stderr


def test_a_report_label_names_the_reports_flag_and_the_api_its_field(tmp_path, platform):
    # the report's input labels are templates: load_report_inputs' keyword for the API, the flag under
    # `dualdob report` (the CLI's wording: test_a_file_kind_hint_names_another_commands_flag)
    from dualdob.app.htmlreport import Section, render
    from dualdob.app.report import load_report_inputs
    from dualdob.errors import Worded

    png = tmp_path / "fig.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    with pytest.raises(DualdobInputError) as ei:
        load_report_inputs(platform, tmp_path, model_path=str(png))
    assert "not an input of report model_path;" in str(ei.value)
    assert "not an input of report --model;" in ei.value.render(option_namer(("report",)))
    # and a line of the report that names another command's option, as the HTML shows it
    sec = [Section("s", (Worded("no format asked for ({tune.firmware_format} none)"),))]
    assert "<p>no format asked for (firmware_format none)</p>" in render("t", sec)
    assert "<p>no format asked for (--firmware-format none)</p>" in render("t", sec, name=option_namer(("report",)))
