"""``dualdob identify`` end to end, and its bad-input behaviour (one line, exit 2, no output)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest

from dualdob.modelfile import load_model
from dualdob.platform import load_platform
from dualdob.sweepfile import SweepFile, read_sweep, write_sweep
from dualdob.sysid import identify
from dualdob.sysid.synthetic import broadband, synthetic_sweep


def run(*args: str) -> subprocess.CompletedProcess:
    """Run ``dualdob identify`` in-process (the console entry point ``main``), capturing output."""
    import contextlib
    import io

    from dualdob.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(["identify", *args])
        except SystemExit as exc:
            code = int(exc.code or 0)
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def run_subprocess(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dualdob", "identify", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def sweep_path(tmp_path_factory) -> Path:
    P = load_platform()
    p = tmp_path_factory.mktemp("sw") / "sweep.h5"
    write_sweep(p, synthetic_sweep(P.Ga, P.Ca, P.Cv, seed=11, ga_freqs_hz=np.geomspace(0.5, 200, 30),
                                   gv_freqs_hz=np.geomspace(1, 100, 15), settle_s=0.8))
    return p


def test_identify_api_truth_and_crosscheck(sweep_path):
    P = load_platform()
    r = identify(read_sweep(sweep_path), platform=P)
    # measured at most 0.14 % off (Ta, here and over seeds 11-14; its CI's sd is about 0.1 %, the
    # others' <= 0.02 %): widened from 0.01 to 0.015, 10x the largest error
    for k in ("Ka", "wn", "xi", "Ta"):
        assert abs(r.truth_check[k]["rel_error"]) < 0.015
    assert sum(bool(r.truth_check[k]["covered"]) for k in r.truth_check) >= 3
    # 0.1 is the cross-check's own acceptance threshold (CrossCheck.tolerance), not this test's:
    # measured 5.5 % here, 5.5-8.8 % over seeds 11-14 (the largest of 15 noisy lines, rms 2.3-3.0 %)
    assert r.cross_check is not None and r.cross_check.ok and r.cross_check.max_rel_error < 0.1
    # the Gp FRF stored for tune is theta/v = (w/v)/(j w) of the measured velocity lines
    vel = r.frf["velocity"]
    gp = r.model.Gp
    k = np.searchsorted(vel.freq_hz, gp.frf.freq_hz)
    assert np.allclose(gp.frf.H, vel.H[k] / (2j * np.pi * vel.freq_hz[k]))
    # the cross-check warns when the platform's controllers are not those of the data
    r2 = identify(read_sweep(sweep_path), platform=P.with_changes(Cv=P.Cv * 0.5))
    assert r2.cross_check is not None and not r2.cross_check.ok
    assert any("cross-check" in w for w in r2.warnings)


def test_cli_sweep_model_json_plot_and_json(sweep_path, tmp_path):
    out, png = tmp_path / "model.json", tmp_path / "fit.png"
    p = run(str(sweep_path), "-o", str(out), "--plot", str(png), "--fit-delay", "--gp-form", "lag2")
    assert p.returncode == 0, p.stderr
    assert "Ga~" in p.stdout and "wn" in p.stdout and png.stat().st_size > 10_000
    m = load_model(out)
    truth = read_sweep(sweep_path).truth
    # measured 2.0e-5 off, its CI's sd 4.2e-5: 0.01 is 200x that
    assert abs(m.Ga.params["wn"].value / truth["wn"] - 1) < 0.01
    assert m.Ga.params["wn"].unit == "rad/s" and m.Ga.params["Ta"].unit == "s"
    assert m.Ga.frf is not None and m.Ga.frf.variance is not None and m.Ga.frf.freq_hz.size == len(m.Ga.lines_used)
    assert m.Gp is not None and "T1" in m.Gp.params and m.Gp.delay_s > 0
    doc = json.loads(out.read_text())
    assert doc["schema"] == "dualdob.model" and doc["version"] == 1
    assert doc["Ga"]["covariance"]["params"] == ["Ka", "wn", "xi", "Ta"]
    assert "bands" in doc["Ga"]["quality"]
    pj = run(str(sweep_path), "-o", str(tmp_path / "m2.json"), "--json")
    assert pj.returncode == 0, pj.stderr
    j = json.loads(pj.stdout)
    assert j["Ga"]["params"]["Ka"]["ci95"][0] < j["Ga"]["params"]["Ka"]["value"] < j["Ga"]["params"]["Ka"]["ci95"][1]


def test_cli_csv_and_frf_text(tmp_path):
    P = load_platform()
    e = broadband(P.Ga, "acceleration", kind="noise", duration_s=10, noise_sd=0.05, seed=5, f_lo_hz=0.5, f_hi_hz=200)
    csv = tmp_path / "data.csv"
    np.savetxt(csv, np.column_stack([e.input, e.output]), delimiter=",", header="u,a", comments="")
    out = tmp_path / "m.json"
    p = run(str(csv), "--fs", "5000", "--input-col", "u", "--output-col", "a", "--experiment", "acceleration",
            "--band-ga", "0.5-200Hz", "--sampling", "zoh", "-o", str(out))
    assert p.returncode == 0, p.stderr
    m = load_model(out)
    # 10 s of noise input: measured 0.16 % off 41.476 rad/s (its five printed digits), the CI's sd
    # 0.30 %; widened from 0.02 to 0.03, 10x that sd
    assert abs(m.Ga.params["wn"].value / 41.476 - 1) < 0.03
    assert "fs_hz" in m.diagnostics["assumptions"]
    # FRF text round trip: the model's own measured FRF, written as freq, re, im, coherence, variance
    fr = m.Ga.frf
    txt = tmp_path / "frf.txt"
    np.savetxt(txt, np.column_stack([fr.freq_hz, fr.H.real, fr.H.imag, fr.coherence, fr.variance]))
    out2 = tmp_path / "m2.json"
    p2 = run(str(txt), "--frf", "--experiment", "acceleration", "--fs", "5000", "--sampling", "zoh", "-o", str(out2))
    assert p2.returncode == 0, p2.stderr
    m2 = load_model(out2)
    # the same lines through 18 printed digits: measured equal; 0.01 only refuses a different fit
    assert abs(m2.Ga.params["wn"].value / m.Ga.params["wn"].value - 1) < 0.01


def _bad_cases(tmp_path: Path, sweep_path: Path) -> list[tuple[list[str], str]]:
    cases = []
    good = read_sweep(sweep_path)
    # NaN in a CSV
    csv = tmp_path / "nan.csv"
    csv.write_text("1,2\n3,nan\n" + "1,2\n" * 40)
    cases.append(([str(csv), "--fs", "100"], "line 2"))
    # missing fs
    ok = tmp_path / "ok.csv"
    ok.write_text("\n".join(f"{np.sin(i)},{np.cos(i)}" for i in range(100)))
    cases.append(([str(ok)], "--fs"))
    # mismatched lengths / wrong schema / version / missing fs in HDF5
    for name, edit, needle in (
        ("len.h5", lambda f: (f["acceleration"].__delitem__("output"),
                              f["acceleration"].create_dataset("output", data=np.zeros(10))), "samples"),
        ("schema.h5", lambda f: f.attrs.__setitem__("schema", "other"), "schema"),
        ("version.h5", lambda f: f.attrs.__setitem__("version", 7), "version"),
        ("fs.h5", lambda f: f["acceleration"].attrs.__delitem__("fs"), "fs"),
        ("inf.h5", lambda f: f["velocity/input"].__setitem__(5, np.inf), "non-finite"),
    ):
        p = tmp_path / name
        p.write_bytes(sweep_path.read_bytes())
        with h5py.File(p, "r+") as f:
            edit(f)
        cases.append(([str(p)], needle))
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(sweep_path.read_bytes()[:3000])
    cases.append(([str(trunc)], "HDF5"))
    nonh5 = tmp_path / "text.h5"
    nonh5.write_text("hello")
    cases.append(([str(nonh5)], "HDF5"))
    # too few usable lines, no resonance in band
    cases.append(([str(sweep_path), "--band-ga", "1-1.5"], "paper needs >= 8 lines in the band"))
    cases.append(([str(sweep_path), "--band-ga", "30-200"], "resonance"))
    cases.append(([str(sweep_path), "--band-ga", "abc"], "--band-ga"))
    # clipped signals: every H1 segment clipped
    P = load_platform()
    e = broadband(P.Ga, "acceleration", kind="noise", duration_s=4, seed=3)
    lim = 0.3 * np.abs(e.input).max()
    clipped = tmp_path / "clip.h5"
    write_sweep(clipped, SweepFile({"acceleration": replace(e, input=np.clip(e.input, -lim, lim))}))
    cases.append(([str(clipped)], "clipped"))
    del good
    return cases


def test_bad_inputs_one_line_exit_2_no_output(sweep_path, tmp_path):
    for args, needle in _bad_cases(tmp_path, sweep_path):
        out = tmp_path / "never.json"
        p = run(*args, "-o", str(out))
        assert p.returncode == 2, (args, p.stdout, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("dualdob: error:"), (args, p.stderr)
        assert needle.lower() in lines[0].lower(), (needle, lines[0])
        assert "Traceback" not in p.stderr and not out.exists()


def test_help_has_example_and_real_entry_point_exit_2(tmp_path):
    p = run_subprocess("--help")
    assert p.returncode == 0 and "Example:" in p.stdout and "--frf" in p.stdout
    bad = tmp_path / "x.h5"
    bad.write_text("not hdf5")
    q = run_subprocess(str(bad), "-o", str(tmp_path / "m.json"))
    assert q.returncode == 2 and q.stderr.count("\n") == 1 and "Traceback" not in q.stderr
