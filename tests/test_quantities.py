"""The one band/quantity parser of the command line (dualdob/cli/quantities.py)."""

import pytest

from dualdob.cli.quantities import parse_band, parse_freqs, parse_quantity
from dualdob.errors import SpecificationError


@pytest.mark.parametrize("text, expected", [
    ("1-20Hz", (1.0, 20.0)), ("1Hz-20Hz", (1.0, 20.0)), ("0.5-2kHz", (500.0, 2000.0)),
    ("500Hz-2kHz", (500.0, 2000.0)), ("1..20", (1.0, 20.0)), ("1 to 20 Hz", (1.0, 20.0)),
    ("100mHz-1Hz", (0.1, 1.0)), ("1e0-2e1", (1.0, 20.0)),
])
def test_band_spellings(text, expected):
    # units applied in decimal (cli/quantities.py): measured exact; 1e-15 is ~5 eps, one rounding
    assert parse_band(text, "--band") == pytest.approx(expected, rel=1e-15)


@pytest.mark.parametrize("text, kind, expected", [
    ("0.35ms", "time", 0.00035), ("350us", "time", 0.00035), ("0.00035", "time", 0.00035),
    ("1s", "time", 1.0), ("20Hz", "frequency", 20.0), ("0.5kHz", "frequency", 500.0), ("2MHz", "frequency", 2e6),
])
def test_quantity_spellings(text, kind, expected):
    assert parse_quantity(text, kind, "--x") == expected


@pytest.mark.parametrize("text", ["20-1Hz", "0-20Hz", "1-20furlongs", "1-", "abc", "1-20Hz-30Hz", "inf-20"])
def test_bad_bands_name_the_option(text):
    with pytest.raises(SpecificationError, match="--band"):
        parse_band(text, "--band")


@pytest.mark.parametrize("text", ["-1ms", "0", "1parsec", "nan", ""])
def test_bad_times_name_the_option(text):
    with pytest.raises(SpecificationError, match="--fix-ta"):
        parse_quantity(text, "time", "--fix-ta")


def test_zero_time_when_allowed():
    assert parse_quantity("0ms", "time", "--fix-ta", allow_zero=True) == 0.0


def test_freq_list_unit_applies_to_all():
    assert parse_freqs("0.5,1kHz").tolist() == [500.0, 1000.0]
    assert parse_freqs("1,2,3,10").tolist() == [1.0, 2.0, 3.0, 10.0]


def test_commands_share_the_parser(cli):
    # A reversed band with units is refused by the shared parser, in one stderr line, before any work.
    for args in (["tune", "--band", "20Hz-1Hz", "--model", "platform"],
                 ["identify", "x.h5", "--band-ga", "20Hz-1Hz"],
                 ["simulate", "sweep", "--accel-range", "20Hz-1Hz"]):
        r = cli(*args)
        assert r.returncode == 2, args
        assert "reversed" in r.stderr and r.stderr.count("\n") == 1, (args, r.stderr)


def test_identify_fix_ta_takes_si_time(cli):
    r = cli("identify", "x.h5", "--fix-ta", "0.35furlongs")
    assert r.returncode == 2 and "--fix-ta" in r.stderr and "unknown unit" in r.stderr
