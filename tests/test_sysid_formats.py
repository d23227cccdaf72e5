"""Readers of a rig's files (UFF 58, MAT v5/v7.3, stepped-sine CSV) give the sweep file's parameters;
their bad input is one line, exit 2, no model.json.

The plant is not the reference platform's: Ka = 0.05, wn = 2 pi 25 rad/s, xi = 0.2, Ta = 0.8 ms,
sampled at 2 kHz through a zero-order hold.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from dualdob.lti import Rational
from dualdob.sweepfile import SweepFile, read_sweep, write_sweep
from dualdob.sysid import crb_ga
from dualdob.sysid.frf import estimate_frf
from dualdob.sysid.matfile import write_mat73
from dualdob.sysid.synthetic import stepped_sine
from dualdob.sysid.uff import write_uff_frf, write_uff_time

from .test_sysid_cli import run

KA, WN, XI, TA = 0.05, 2 * np.pi * 25, 0.2, 0.8e-3
FS = 2000.0
NOISE = 20.0
NPER_AVG = 16
PARAMS = ("Ka", "wn", "xi", "Ta")


@pytest.fixture(scope="module")
def rig(tmp_path_factory) -> dict[str, object]:
    d = tmp_path_factory.mktemp("rig")
    Ga = Rational(np.array([KA, 0, 0.0]), np.polymul([1 / WN**2, 2 * XI / WN, 1], [TA, 1]))
    e = stepped_sine(Ga, "acceleration", np.geomspace(2, 300, 24), fs_hz=FS, noise_sd=NOISE, seed=3, method="zoh",
                     settle_s=0.3)
    write_sweep(d / "sweep.h5", SweepFile({"acceleration": e}, truth={"Ka": KA, "wn": WN, "xi": XI, "Ta": TA}))
    np.savetxt(d / "ts.csv", np.column_stack([e.input, e.output]), delimiter=",", header="u,a", comments="",
               fmt="%.17g")
    steps = np.column_stack([e.step_freq, e.step_start, e.step_stop])
    np.savetxt(d / "steps.csv", steps, delimiter=",", header="freq_hz,start,stop", comments="", fmt="%.17g")
    scipy.io.savemat(d / "ts5.mat", {"u_V": e.input[:, None], "acc": e.output[:, None], "Fs": FS, "steps": steps})
    write_mat73(d / "ts73.mat", {"u": e.input[:, None], "y": e.output[:, None], "fs": np.array([[FS]]),
                                 "steps": steps})
    write_uff_time(d / "ts_ascii.uff", FS, e.input, e.output, binary=False)
    write_uff_time(d / "ts_bin.uff", FS, e.input, e.output, binary=True)
    E = estimate_frf(e)
    # an analyser's FRF export: H and its coherence; gamma^2 = |H|^2 / (|H|^2 + n var) inverts
    # var = |H|^2 (1 - gamma^2) / (gamma^2 n)
    coh = np.abs(E.H) ** 2 / (np.abs(E.H) ** 2 + NPER_AVG * E.variance)
    write_uff_frf(d / "frf_coh.uff", E.freq_hz, E.H, binary=False, coherence=coh)
    write_uff_frf(d / "frf_bin.uff", E.freq_hz, E.H, binary=True)
    scipy.io.savemat(d / "frf.mat", {"f": E.freq_hz, "H": E.H, "Hvar": E.variance})
    # the CRB of the true per-line variance 4 s^2 / (N |U|^2) (unit input amplitude, N window samples)
    N = np.asarray(e.step_stop) - np.asarray(e.step_start)
    crb = crb_ga([KA, WN, XI, TA], e.step_freq, 4 * NOISE**2 / N)
    return {"dir": d, "crb_sd": np.sqrt(np.diag(crb))}


def fit(rig, *args: str) -> dict:
    out = Path(rig["dir"]) / "m.json"
    out.unlink(missing_ok=True)
    p = run(*[a.replace("@", str(rig["dir"]) + "/") for a in args], "-o", str(out))
    assert p.returncode == 0, p.stderr
    return json.loads(out.read_text())


STEP = ("--excitation", "stepped-sine", "--sampling", "zoh")
READERS = {
    "csv": ("@ts.csv", "--fs", "2kHz", "--input-col", "u", "--output-col", "a", "--steps", "@steps.csv", *STEP),
    "mat5": ("@ts5.mat", "--var", "input=u_V", "--var", "output=acc", "--var", "fs=Fs", *STEP),
    "mat73": ("@ts73.mat", *STEP),
    "uff-ascii-time": ("@ts_ascii.uff", "--steps", "@steps.csv", *STEP),
    "uff-binary-time": ("@ts_bin.uff", "--record", "0,1", "--steps", "@steps.csv", *STEP),
    "uff-frf-coherence": ("@frf_coh.uff", "--averages", str(NPER_AVG), "--sampling", "zoh", "--fs", "2000"),
    "mat-frf": ("@frf.mat", "--sampling", "zoh", "--fs", "2000"),
}


def test_every_reader_gives_the_sweep_files_parameters_at_the_crb(rig):
    ref = fit(rig, "@sweep.h5")["Ga"]["params"]
    truth = {"Ka": KA, "wn": WN, "xi": XI, "Ta": TA}
    for i, k in enumerate(PARAMS):
        lo, hi = ref[k]["ci95"]
        sd = (hi - lo) / (2 * 1.96)
        # a truth outside its 95 % CI (1 in 20) must still be within 3 sd (measured: all four inside)
        assert lo <= truth[k] <= hi or abs(ref[k]["value"] - truth[k]) < 3 * sd, k
        # the sweep file's own interval is the Cramer-Rao bound's (estimated variances: within 30 %)
        assert 0.7 < sd / rig["crb_sd"][i] < 1.3, (k, sd / rig["crb_sd"][i])
    for name, args in READERS.items():
        got = fit(rig, *args)["Ga"]["params"]
        for i, k in enumerate(PARAMS):
            v, (lo, hi) = got[k]["value"], got[k]["ci95"]
            sd = (hi - lo) / (2 * 1.96)
            if "frf" in name:
                # the same lines and variances, without the (K-1)/(K-3) weight correction of a known K
                assert abs(v - ref[k]["value"]) < 0.5 * sd, (name, k)
                assert 0.7 < sd / rig["crb_sd"][i] < 1.3, (name, k, sd / rig["crb_sd"][i])
            else:
                # the same time series: the same estimate (CSV keeps 17 digits, UFF ASCII 13)
                assert v == pytest.approx(ref[k]["value"], rel=1e-7), (name, k)
                assert (lo, hi) == pytest.approx(tuple(ref[k]["ci95"]), rel=1e-6), (name, k)


def test_uff_frf_without_variance_weights_relatively(rig):
    m = fit(rig, "@frf_bin.uff", "--sampling", "zoh", "--fs", "2000")
    assert m["Ga"]["quality"]["variance_known"] is False and m["Ga"]["quality"]["covariance_scaled"] is True
    assert "none" in m["diagnostics"]["assumptions"]["variance"]
    # relative weights instead of the variances cost efficiency, not consistency: measured 1.4e-4
    # off; 0.01 is 70x that
    assert abs(m["Ga"]["params"]["wn"]["value"] / WN - 1) < 0.01


def test_sniff_tells_every_rig_format(rig):
    from dualdob.sniff import sniff

    d = Path(rig["dir"])
    kinds = {n: sniff(d / n).kind for n in ("ts_bin.uff", "ts_ascii.uff", "frf_coh.uff", "frf_bin.uff", "ts5.mat",
                                             "ts73.mat", "ts.csv", "sweep.h5")}
    assert kinds == {"ts_bin.uff": "uff", "ts_ascii.uff": "uff", "frf_coh.uff": "uff", "frf_bin.uff": "uff",
                     "ts5.mat": "mat5", "ts73.mat": "mat73", "ts.csv": "table", "sweep.h5": "sweep"}


def test_list_says_what_each_file_holds(rig):
    d = str(rig["dir"])
    p = run("--list", f"{d}/ts_bin.uff", f"{d}/frf_coh.uff", f"{d}/ts73.mat", f"{d}/ts5.mat", f"{d}/steps.csv",
            f"{d}/sweep.h5")
    assert p.returncode == 0, p.stderr
    assert "UFF (binary), 2 dataset-58 record(s)" in p.stdout and "time response" in p.stdout
    assert "[1] coherence" in p.stdout and "[0] FRF" in p.stdout and "2-300 Hz" in p.stdout
    assert "MATLAB v7.3" in p.stdout and "MATLAB v5" in p.stdout and "u_V" in p.stdout
    assert "24 rows x 3 columns" in p.stdout and "/acceleration: V -> rad/s^2; stepped-sine" in p.stdout
    assert not (Path(d) / "model.json").exists()


def bad(rig, *args: str, expect: str) -> None:
    out = Path(rig["dir"]) / "bad.json"
    p = run(*[a.replace("@", str(rig["dir"]) + "/") for a in args], "-o", str(out))
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], p.stderr
    assert "Traceback" not in p.stderr and not out.exists()


def test_bad_rig_files(rig):
    import pyuff

    d = Path(rig["dir"])
    bad(rig, "@frf_coh.uff", "--record", "7", expect="--record 7 out of range; the file has dataset-58 records 0-1")
    bad(rig, "@frf_coh.uff", "--record", "1", expect="record 1 is a coherence record, not FRF")
    bad(rig, "@frf_coh.uff", "--experiment", "velocity", expect="pass --experiment acceleration")
    bad(rig, "@frf_bin.uff", "--averages", "8", expect="--averages needs a coherence record")
    # no dataset 58: a UFF file of units (dataset 164) only
    u164 = d / "units.uff"
    u164.unlink(missing_ok=True)
    pyuff.UFF(str(u164)).write_sets(pyuff.prepare_164(units_code=1, units_description="SI", temp_mode=2,
                                                      length=1.0, force=1.0, temp=1.0, temp_offset=273.15), mode="add")
    bad(rig, "@units.uff", expect="no dataset 58")
    # an FRF over rad/s
    f = np.linspace(1, 100, 20)
    dset = pyuff.prepare_58(func_type=4, rsp_node=1, rsp_dir=3, ref_node=1, ref_dir=3, data=1 / (1 + 1j * f), x=f * 2 * np.pi,
                            abscissa_spacing=0, abscissa_spec_data_type=0, abscissa_axis_units_lab="rad/s",
                            ordinate_spec_data_type=0, orddenom_spec_data_type=0, z_axis_spec_data_type=0)
    (d / "rads.uff").unlink(missing_ok=True)
    pyuff.UFF(str(d / "rads.uff")).write_sets(dset, mode="add")
    bad(rig, "@rads.uff", expect="abscissa is 'rad/s', not Hz")
    bad(rig, "@ts_bin.uff", "--record", "0,1", "--excitation", "stepped-sine", expect="needs the step table (--steps")
    bad(rig, "@ts5.mat", "--var", "fs=Fs",
        expect="no variable 'u' (input); the file holds: u_V, acc, Fs, steps; name it with --var input=NAME")
    scipy.io.savemat(d / "cplx.mat", {"u": np.ones(100) * (1 + 1j), "y": np.ones(100), "fs": 100.0})
    bad(rig, "@cplx.mat", expect="variable 'u' (input) is complex where a real one is needed")
    bad(rig, "@ts.csv", "--fs", "2kHz", "--excitation", "stepped-sine", expect="needs the step table: pass --steps")
    bad(rig, "@ts.csv", "--fs", "2kHz", "--input-col", "u", "--output-col", "a", "--excitation", "stepped-sine",
        "--steps", "@ts.csv", expect="step table has 2 columns")


def test_uff_record_chosen_by_dof(rig):
    """Two FRF records (two response points): refused without a choice, read by --rsp/--ref or --record;
    time records by the reference (input) and response (output) DOFs."""
    import pyuff

    d = Path(rig["dir"])
    E = estimate_frf(read_sweep(d / "sweep.h5").experiments["acceleration"])
    sets = []
    for node, scale in ((1, 1.0), (7, 2.0)):
        sets.append(pyuff.prepare_58(func_type=4, rsp_node=node, rsp_dir=3, ref_node=1, ref_dir=3, data=scale * E.H,
                                     x=E.freq_hz, abscissa_spacing=0, abscissa_spec_data_type=18,
                                     abscissa_axis_units_lab="Hz", ordinate_spec_data_type=0, orddenom_spec_data_type=0,
                                     z_axis_spec_data_type=0, id1=f"point {node}"))
    two = d / "two.uff"
    two.unlink(missing_ok=True)
    pyuff.UFF(str(two)).write_sets(sets, mode="add")
    bad(rig, "@two.uff", expect="2 FRF records (indices 0, 1); choose one with --record N or --rsp NODE:DIR")
    bad(rig, "@two.uff", "--rsp", "3:3", expect="no FRF record with rsp 3:3")
    bad(rig, "@two.uff", "--rsp", "1-3", expect="--rsp: '1-3' is not NODE:DIR")
    ka1 = fit(rig, "@two.uff", "--rsp", "1:3", "--ref", "1:3", "--sampling", "zoh", "--fs", "2kHz")["Ga"]["params"]["Ka"]
    ka7 = fit(rig, "@two.uff", "--record", "1", "--sampling", "zoh", "--fs", "2kHz")["Ga"]["params"]["Ka"]
    # the records differ by an exact factor of 2: measured 2.4e-10 apart (the fits' stopping and
    # the file's digits); 1e-4 is far above that and far below the wrong record's factor 2
    assert ka7["value"] == pytest.approx(2 * ka1["value"], rel=1e-4)
    m = fit(rig, "@ts_bin.uff", "--ref", "1:3", "--rsp", "2:3", *STEP[:2], "--steps", "@steps.csv", *STEP[2:])
    assert m["diagnostics"]["assumptions"]["input_record"] == 0 and m["diagnostics"]["assumptions"]["output_record"] == 1
