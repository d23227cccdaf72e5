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
