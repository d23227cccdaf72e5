"""Text readers: delimiters, headers, comments, columns by name; FRF tables; errors name the item."""

from __future__ import annotations

import numpy as np
import pytest

from dualdob.cli.optionnames import option_namer
from dualdob.errors import SweepFileError
from dualdob.sysid import read_csv_timeseries, read_frf_text


@pytest.mark.parametrize("sep", [",", ";", "\t", "   "])
def test_delimiters_comments_header(tmp_path, sep):
    u = np.linspace(-1, 1, 50)
    y = u**2 - 0.25
    lines = ["# exported by a scope", "% another comment", f"time{sep}u{sep}acc"]
    lines += [f"{i / 1000:.6g}{sep}{a:.17g}{sep}{b:.17g}" for i, (a, b) in enumerate(zip(u, y))]
    p = tmp_path / "d.csv"
    p.write_text("\n".join(lines) + "\n")
    e = read_csv_timeseries(p, 1000.0, "u", "acc", "velocity", excitation="chirp")
    assert np.array_equal(e.input, u) and np.array_equal(e.output, y)
    assert e.name == "velocity" and e.fs_hz == 1000.0 and e.excitation == "chirp" and e.input_units == "rad/s"
    e2 = read_csv_timeseries(p, 1000.0, 1, 2, "acceleration")
    assert np.array_equal(e2.output, y)


def test_csv_errors_name_line_and_column(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("1,2\n3,4\n5,abc\n" + "1,2\n" * 20)
    with pytest.raises(SweepFileError, match=r"bad.csv: line 3, column 1: 'abc'"):
        read_csv_timeseries(p, 10.0, 0, 1, "acceleration")
    p.write_text("1,2\n3,4,5\n")
    with pytest.raises(SweepFileError, match="line 2: 3 fields"):
        read_csv_timeseries(p, 10.0, 0, 1, "acceleration")
    p.write_text("1,2\n" * 30)
    # the API reads the fields; identify words them with its flags (read from its click parameters)
    with pytest.raises(SweepFileError, match="output_col 5 out of range") as ei:
        read_csv_timeseries(p, 10.0, 0, 5, "acceleration")
    assert "--output-col 5 out of range" in ei.value.render(option_namer(("identify",)))
    with pytest.raises(SweepFileError, match="pass fs_hz HZ") as ei:
        read_csv_timeseries(p, None, 0, 1, "acceleration")
    assert "pass --fs HZ" in ei.value.render(option_namer(("identify",)))
    with pytest.raises(SweepFileError, match="stepped-sine needs the step table"):
        read_csv_timeseries(p, 10.0, 0, 1, "acceleration", excitation="stepped-sine")


def test_frf_text(tmp_path):
    f = np.array([1.0, 2.0, 5.0])
    H = np.array([1 + 1j, 0.5 - 2j, -3 + 0j])
    p = tmp_path / "frf.txt"
    np.savetxt(p, np.column_stack([f, H.real, H.imag, [0.9, 0.95, 1.0]]), header="f re im coh")
    d = read_frf_text(p)
    # savetxt's 18 digits round-trip a float64 exactly (measured equal); allclose's defaults
    assert np.array_equal(d.freq_hz, f) and np.allclose(d.H, H) and d.variance is None and d.coherence[2] == 1.0
    np.savetxt(p, np.column_stack([f[::-1], H.real, H.imag]))
    with pytest.raises(SweepFileError, match="strictly increasing"):
        read_frf_text(p)
    np.savetxt(p, np.column_stack([f, H.real, H.imag, [0.9, 1.5, 1.0]]))
    with pytest.raises(SweepFileError, match="coherence"):
        read_frf_text(p)
