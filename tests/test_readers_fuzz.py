"""Fuzz the readers (hypothesis): no input makes them raise anything but DualdobInputError."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dualdob.errors import DualdobInputError
from dualdob.sweepfile import Experiment, FRFData, SweepFile, read_sweep, write_sweep
from dualdob.sysid import read_csv_timeseries, read_frf_text

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _valid_bytes(tmp_path) -> bytes:
    p = tmp_path / "ok.h5"
    n = 400
    e = Experiment("acceleration", 1000.0, "stepped-sine", input=np.sin(np.arange(n) * 0.1), output=np.cos(np.arange(n) * 0.1),
                   step_freq=np.array([15.9]), step_start=np.array([10]), step_stop=np.array([390]),
                   frf=FRFData(np.array([1.0, 2.0]), np.array([1 + 1j, 2j]), np.array([0.9, 0.8]), np.array([1e-3, 1e-3])))
    write_sweep(p, SweepFile({"acceleration": e}, truth={"Ka": 1.0, "Ga_num": np.array([1.0, 0, 0])}))
    return p.read_bytes()


def _must_be_input_error(fn, *a, **k) -> None:
    try:
        fn(*a, **k)
    except DualdobInputError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg
    # success is fine too


@SETTINGS
@given(data=st.binary(max_size=3000))
def test_random_bytes_as_sweep(tmp_path, data):
    p = tmp_path / "x.h5"
    p.write_bytes(data)
    _must_be_input_error(read_sweep, p)


@SETTINGS
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=8))
def test_truncated_or_corrupted_sweep(tmp_path, cut, flips):
    raw = bytearray(_valid_bytes(tmp_path))
    for pos, val in flips:
        raw[int(pos * (len(raw) - 1))] = val
    raw = raw[: max(0, int(cut * len(raw)))] if cut < 0.999 else raw
    p = tmp_path / "c.h5"
    p.write_bytes(bytes(raw))
    _must_be_input_error(read_sweep, p)


_attr_values = st.one_of(st.none(), st.text(max_size=8), st.integers(-3, 3), st.floats(allow_nan=True),
                         st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=3), st.binary(max_size=5))


@SETTINGS
@given(schema=_attr_values, version=_attr_values, fs=_attr_values, exc=_attr_values,
       shape=st.sampled_from([(), (0,), (5,), (3, 2), (400,)]), dtype=st.sampled_from(["f8", "i4", "c16", "S3", "bool"]),
       drop=st.sampled_from(["", "input", "output", "step_freq", "step_start", "frf", "frf/H"]), group_is_ds=st.booleans())
def test_mutated_schema(tmp_path, schema, version, fs, exc, shape, dtype, drop, group_is_ds):
    p = tmp_path / "m.h5"
    p.write_bytes(_valid_bytes(tmp_path))
    try:
        _mutate(p, schema, version, fs, exc, shape, dtype, drop, group_is_ds)
    except (ValueError, TypeError):
        assume(False)                 # h5py cannot store this value (e.g. NUL in a string): not a reader case
    _must_be_input_error(read_sweep, p)


def _mutate(p, schema, version, fs, exc, shape, dtype, drop, group_is_ds) -> None:
    with h5py.File(p, "r+") as f:
        for key, val in (("schema", schema), ("version", version)):
            if val is None:
                del f.attrs[key]
            elif not (isinstance(val, str) and val == ""):
                f.attrs[key] = val if not isinstance(val, list) else np.array(val)
        g = f["acceleration"]
        for key, val in (("fs", fs), ("excitation", exc)):
            if val is None:
                del g.attrs[key]
            else:
                g.attrs[key] = val if not isinstance(val, list) else np.array(val)
        if drop:
            del f["acceleration/" + drop]
            if drop in ("input", "step_freq"):
                if dtype != "S3":
                    data = np.zeros(shape, dtype=dtype)
                else:
                    data = np.array([b"a"] * int(np.prod(shape) or 0)).reshape(shape) if shape else np.bytes_(b"a")
                g.create_dataset(drop, data=data)
        if group_is_ds:
            del f["acceleration"]
            f.create_dataset("acceleration", data=np.zeros(3))


_cell = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-5, 5).map(str),
                  st.sampled_from(["", "nan", "inf", "x", "1e400", "1,5", "--1", ".", "1d3", " "]))
_sep = st.sampled_from([",", ";", "\t", " ", "  ", ", "])


@SETTINGS
@given(rows=st.lists(st.lists(_cell, min_size=0, max_size=6), max_size=40), sep=_sep,
       header=st.booleans(), comment=st.booleans(), fs=st.one_of(st.none(), st.floats(allow_nan=True)),
       ic=st.integers(-1, 6), oc=st.integers(-1, 6))
def test_csv_reader(tmp_path, rows, sep, header, comment, fs, ic, oc):
    lines = (["# comment"] if comment else []) + (["u" + sep + "y"] if header else []) + [sep.join(r) for r in rows]
    p = tmp_path / "d.csv"
    p.write_text("\n".join(lines))
    _must_be_input_error(read_csv_timeseries, p, fs, ic, oc, "acceleration")
    _must_be_input_error(read_frf_text, p)


@SETTINGS
@given(text=st.text(max_size=400))
def test_csv_reader_random_text(tmp_path, text):
    p = tmp_path / "t.csv"
    p.write_bytes(text.encode("utf-8", "replace"))
    _must_be_input_error(read_csv_timeseries, p, 100.0, 0, 1, "velocity")
    _must_be_input_error(read_frf_text, p)


def test_csv_missing_file_and_binary(tmp_path):
    with pytest.raises(DualdobInputError, match="not found"):
        read_csv_timeseries(tmp_path / "none.csv", 100.0, 0, 1, "acceleration")
    p = tmp_path / "b.csv"
    p.write_bytes(_valid_bytes(tmp_path))
    with pytest.raises(DualdobInputError, match="binary"):
        read_frf_text(p)


def _rig_files(tmp_path) -> dict[str, bytes]:
    """Valid UFF 58 (ASCII FRF + coherence, binary time records) and MAT v5 / v7.3 files, as bytes."""
    import scipy.io

    from dualdob.sysid.matfile import write_mat73
    from dualdob.sysid.uff import write_uff_frf, write_uff_time

    f = np.geomspace(1, 100, 12)
    write_uff_frf(tmp_path / "a.uff", f, 1 / (1 + 1j * f), coherence=np.full(f.size, 0.9))
    write_uff_time(tmp_path / "b.uff", 100.0, np.sin(np.arange(64.0)), np.cos(np.arange(64.0)), binary=True)
    scipy.io.savemat(tmp_path / "c.mat", {"u": np.sin(np.arange(64.0)), "y": np.cos(np.arange(64.0)), "fs": 100.0})
    write_mat73(tmp_path / "d.mat", {"f": f, "H": 1 / (1 + 1j * f)})
    return {n: (tmp_path / n).read_bytes() for n in ("a.uff", "b.uff", "c.mat", "d.mat")}


@SETTINGS
@given(which=st.sampled_from(["a.uff", "b.uff", "c.mat", "d.mat"]), cut=st.floats(0.0, 1.0),
       flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=6))
def test_truncated_or_corrupted_rig_files(tmp_path, which, cut, flips):
    """UFF 58 and MAT files cut or with bytes changed: read_input raises DualdobInputError or reads."""
    from dualdob.sysid.sources import InputOptions, read_input

    raw = bytearray(_rig_files(tmp_path)[which])
    for pos, val in flips:
        raw[int(pos * (len(raw) - 1))] = val
    raw = raw[: max(0, int(cut * len(raw)))] if cut < 0.999 else raw
    p = tmp_path / ("x" + which[1:])
    p.write_bytes(bytes(raw))
    with np.errstate(all="ignore"):
        _must_be_input_error(read_input, str(p), InputOptions(fs_hz=100.0))
