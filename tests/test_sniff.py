"""dualdob/sniff.py: a wrong file is named as what it is, with the command that takes it."""

import doctest

import h5py
import numpy as np
import pytest
import scipy.io

import dualdob.sniff
from dualdob.cli.optionnames import option_namer
from dualdob.errors import DualdobInputError
from dualdob.sniff import expect, sniff


def test_doctests():
    assert doctest.testmod(dualdob.sniff, optionflags=doctest.ELLIPSIS).failed == 0


@pytest.fixture
def files(tmp_path):
    out = {}
    scipy.io.savemat(tmp_path / "a.mat", {"x": np.arange(3.0)})
    out["mat5"] = tmp_path / "a.mat"
    with h5py.File(tmp_path / "o.h5", "w") as f:
        f.attrs["schema"] = "acme.frf"
    out["hdf5"] = tmp_path / "o.h5"
    (tmp_path / "e.csv").write_text("# exported by nothing\nfreq,H\n")
    out["empty"] = tmp_path / "e.csv"
    (tmp_path / "t.csv").write_text("1,2\n3,4\n")
    out["table"] = tmp_path / "t.csv"
    (tmp_path / "u.unv").write_text("    -1\n    58\nNONE\n")
    out["uff"] = tmp_path / "u.unv"
    (tmp_path / "m.json").write_text('{"schema": "dualdob.model", "version": 1}')
    out["model"] = tmp_path / "m.json"
    (tmp_path / "f.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(20))
    out["image"] = tmp_path / "f.png"
    (tmp_path / "z.csv").write_bytes(b"")
    out["zero"] = tmp_path / "z.csv"
    return out


def test_kinds(files):
    got = {name: sniff(p).kind for name, p in files.items()}
    assert got == {"mat5": "mat5", "hdf5": "hdf5", "empty": "empty", "table": "table", "uff": "uff",
                   "model": "model", "image": "image", "zero": "empty"}
    assert sniff(files["hdf5"]).detail == "schema 'acme.frf'"


def test_expect_names_the_file_and_the_command(files):
    # the hint names tune's field; any command words it as tune's flag
    with pytest.raises(DualdobInputError, match=r"dualdob model .*not an input of identify; `dualdob tune model`") as ei:
        expect(files["model"], {"sweep", "table"}, "identify")
    assert "`dualdob tune --model` and `dualdob report` take it" in ei.value.render(option_namer(("identify",)))
    with pytest.raises(DualdobInputError, match=r"no such file"):
        expect(files["model"].parent / "nope.h5", {"sweep"}, "identify")
    assert expect(files["table"], {"table"}, "identify").kind == "table"


def test_binary_name_without_its_header_is_named_so(tmp_path, cli):
    bad = tmp_path / "b.mat"
    bad.write_bytes(b"x")
    r = cli("identify", str(bad))
    assert r.returncode == 2 and "not a MAT-file" in r.stderr and r.stderr.count("\n") == 1


def test_options_of_another_format_are_refused(tmp_path, cli):
    t = tmp_path / "t.csv"
    t.write_text("".join(f"{i},{(-1) ** i}\n" for i in range(64)))
    for args, what in ((["--record", "5"], "--record"), (["--var", "input=u_volts"], "--var")):
        r = cli("identify", str(t), "--fs", "100", *args, "-o", str(tmp_path / "m.json"))
        assert r.returncode == 2 and what in r.stderr and "drop" in r.stderr, r.stderr
        assert not (tmp_path / "m.json").exists()
