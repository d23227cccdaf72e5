"""``dualdob excite`` end to end: files, bad input, the designed lines read back by ``identify``
after ``simulate sweep --excitation``, and the nonlinear-distortion report on a saturating rig."""

from __future__ import annotations

import json
import os
import re
import warnings

import numpy as np
import pytest

from dualdob.modelfile import FittedModel, ModelFile, Param, load_model, write_model
from dualdob.sweepfile import read_sweep

from .conftest import ga_form, run_cli_inprocess


def _ga_model(path, Ka: float = 3.439 / 1720) -> None:  # noqa: ANN001
    tf = ga_form(Ka, 41.47, 0.35, 0.00035)
    params = {"Ka": Param(Ka, "rad/s^2/V", (0.9 * Ka, 1.1 * Ka)), "wn": Param(41.47, "rad/s", (41.0, 42.0)),
              "xi": Param(0.35, "1", (0.34, 0.36)), "Ta": Param(0.00035, "s", (0.00034, 0.00036))}
    write_model(path, ModelFile(Ga=FittedModel("Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))", params, tf,
                                               quality={"fit_band_hz": [1.0, 1000.0], "sampling_hz": 5000.0}), Gp=None))


def test_writes_the_four_files_and_reports(cli, tmp_path) -> None:  # noqa: ANN001
    r = cli("excite", "--band", "5-1000Hz", "--period", "0.2s", "--lines", "lin", "--amplitude", "2",
            "-o", str(tmp_path / "ms"), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    # 1.40: the crest-factor requirement the design must meet (measured 1.343), not a tolerance
    assert doc["excitation"]["n_lines"] == 200 and doc["excitation"]["crest_factor"] <= 1.40
    assert sorted(os.listdir(tmp_path)) == ["ms.csv", "ms.h", "ms.h5", "ms.mat"]
    assert read_sweep(tmp_path / "ms.h5").experiments["acceleration"].excited_bins.size == 200


@pytest.mark.parametrize("args, needle", [
    (["--band", "1-3000Hz"], "Nyquist"),
    (["--band", "1-10Hz", "--period", "1s", "--lines", "log:20"], "holds only 10"),
    (["--band", "0.5-100Hz", "--period", "1s"], "does not hold the lowest line"),
    (["--amplitude", "0"], "--amplitude"),
    (["--shape", "{other}"], "another platform"),
    (["stepped-sine", "--lines", "lin"], "applies to multisines"),
])
def test_bad_input_one_line_exit_2_nothing_written(cli, tmp_path, args, needle) -> None:  # noqa: ANN001
    other = tmp_path / "m" / "other.json"
    other.parent.mkdir()
    _ga_model(other, Ka=1.0)                 # 500x the platform's gain: a model of another rig
    out = tmp_path / "o"
    out.mkdir()
    r = cli("excite", *[a.format(other=other) for a in args], "-o", str(out / "x"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dualdob: error: ") and needle in lines[0], r.stderr
    assert os.listdir(out) == []


def test_designed_lines_come_back_from_identify(cli, tmp_path) -> None:  # noqa: ANN001
    p = str(tmp_path / "ms")
    assert cli("excite", "--band", "2-400Hz", "--df", "1Hz", "--lines", "log:60", "--periods", "4", "-o", p,
               "--formats", "h5").returncode == 0
    bins = read_sweep(p + ".h5").experiments["acceleration"].excited_bins
    r = cli("identify", p + ".h5", "-o", str(tmp_path / "bare.json"))
    assert r.returncode == 2 and "skeleton" in r.stderr and "simulate sweep --excitation" in r.stderr
    assert cli("simulate", "sweep", "--excitation", p + ".h5", "-o", str(tmp_path / "rig.h5"), "--quiet",
               "--seed", "3").returncode == 0
    r = cli("identify", str(tmp_path / "rig.h5"), "-o", str(tmp_path / "model.json"))
    assert r.returncode == 0, r.stderr
    m = load_model(tmp_path / "model.json")
    assert np.allclose(m.Ga.lines_used, bins * 1.0)            # df = 1 Hz: the designed lines, no other
    assert "as designed" in " ".join(m.diagnostics["frf"]["acceleration"]["notes"])
    wn = m.Ga.params["wn"]
    assert wn.ci95[0] <= 41.47 <= wn.ci95[1] or abs(wn.value / 41.47 - 1) < 0.01


@pytest.fixture(scope="module")
def odd_odd(tmp_path_factory):  # noqa: ANN001, ANN201
    """An odd-odd multisine (12 V peak, 6 periods) played on the linear and on the saturating
    (10 V) actuator: the folder holding ``oo.h5``, ``lin.h5`` and ``sat.h5``."""
    d = tmp_path_factory.mktemp("odd_odd")
    assert run_cli_inprocess("excite", "odd-odd", "--band", "2-400Hz", "--df", "1Hz", "--periods", "6",
                             "--amplitude", "12", "-o", str(d / "oo"), "--formats", "h5").returncode == 0
    for name, extra in (("lin", []), ("sat", ["--saturation"])):
        assert run_cli_inprocess("simulate", "sweep", "--excitation", str(d / "oo.h5"), "-o", str(d / f"{name}.h5"),
                                 "--quiet", *extra).returncode == 0
    return d


def test_saturating_actuator_shows_odd_distortion_only(cli, odd_odd) -> None:  # noqa: ANN001
    # a symmetric clip is an odd nonlinearity: with an odd-odd design it lifts the empty odd lines,
    # not the even ones; the linear rig leaves both at the noise
    got = {}
    for name in ("lin", "sat"):
        r = cli("identify", str(odd_odd / f"{name}.h5"), "-o", str(odd_odd / f"{name}.json"), "--json")
        assert r.returncode == 0, r.stderr
        doc = json.loads(r.stdout)
        got[name] = (doc["diagnostics"]["frf"]["acceleration"]["distortion"], doc["warnings"])
    lin, sat = got["lin"][0]["kinds"], got["sat"][0]["kinds"]
    # no distortion: the ratio is 1 (0 dB) within ~1/sqrt(lines) = 0.5 dB for 98 odd lines
    assert abs(lin["odd"]["ratio_db"]) < 1.5 and abs(lin["even"]["ratio_db"]) < 1.5
    assert not got["lin"][0]["dominates"] and not any("distortion" in w for w in got["lin"][1])
    assert sat["odd"]["dominates"] and sat["odd"]["ratio_db"] > 5 and abs(sat["even"]["ratio_db"]) < 1.5
    assert any("nonlinear distortion dominates" in w for w in got["sat"][1])


def _empty_line_ratios_db(record, skeleton, band_hz) -> dict[str, float]:  # noqa: ANN001
    """Oracle: odd and even empty-bin power over the noise of the period mean, straight from the
    record's samples (numpy's DFT and sample variance, not dualdob's estimator)."""
    e = read_sweep(record).experiments["acceleration"]
    sk = read_sweep(skeleton).experiments["acceleration"]
    N, k = sk.period_samples, sk.excited_bins
    P = e.output.size // N
    Y = np.fft.rfft(e.output[:P * N].reshape(P, N), axis=1)
    power = np.abs(Y.mean(axis=0)) ** 2
    noise = np.var(Y, axis=0, ddof=1) / P
    j = np.arange(k[0], k[-1] + 1)
    f = j * e.fs_hz / N
    j = j[~np.isin(j, k) & (f >= band_hz[0]) & (f <= band_hz[1])]
    return {kind: 10 * np.log10(power[j[j % 2 == r]].mean() / noise[j[j % 2 == r]].mean())
            for kind, r in (("odd", 1), ("even", 0))}


_DIST_LINE = re.compile(r"^    empty lines vs noise in ([\d.]+)-([\d.]+) Hz \((\d+) periods\): odd ([-+][\d.]+) dB "
                        r"\((\d+) lines\), even ([-+][\d.]+) dB \((\d+) lines\) -> (distortion|noise) dominates$")


@pytest.mark.parametrize("name, verdict", [("lin", "noise"), ("sat", "distortion")])
def test_identify_prints_the_empty_line_levels(cli, odd_odd, name, verdict) -> None:  # noqa: ANN001
    # printed saturated or not: a level at the noise is the evidence that the record is linear
    r = cli("identify", str(odd_odd / f"{name}.h5"), "-o", str(odd_odd / f"{name}_text.json"))
    assert r.returncode == 0, r.stderr
    m = next((_DIST_LINE.match(ln) for ln in r.stdout.splitlines() if _DIST_LINE.match(ln)), None)
    assert m is not None, r.stdout
    lo, hi = float(m[1]), float(m[2])
    assert (lo, hi, int(m[3]), m[8]) == (5.0, 397.0, 6, verdict)   # the fit's band: bins 5..397 of the design
    assert (int(m[5]), int(m[7])) == (98, 196)                     # 4m+3 and even bins between 5 and 397
    want = _empty_line_ratios_db(odd_odd / f"{name}.h5", odd_odd / "oo.h5", (lo, hi))
    # printed to 0.1 dB: half a unit of the last digit, plus 0.001 dB for the float sums
    assert abs(float(m[4]) - want["odd"]) <= 0.051 and abs(float(m[6]) - want["even"]) <= 0.051


@pytest.mark.parametrize("name", ["lin", "sat"])
def test_identify_of_an_odd_odd_record_emits_no_runtime_warning(cli, odd_odd, name) -> None:  # noqa: ANN001
    # the linear start of the Ga fit can land on real poles of opposite signs on these records:
    # that start must be refused by its test, not by a NaN from a square root
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        r = cli("identify", str(odd_odd / f"{name}.h5"), "-o", str(odd_odd / f"{name}_w.json"))
    assert r.returncode == 0, r.stderr
    assert "RuntimeWarning" not in r.stderr, r.stderr


def test_plan_periods_for_target(cli, tmp_path) -> None:  # noqa: ANN001
    _ga_model(tmp_path / "prior.json")

    def plan(*extra: str) -> dict:
        r = cli("excite", "--band", "1-1000Hz", "--df", "1Hz", "--plan", str(tmp_path / "prior.json"), "--noise", "2e-3",
                "--formats", "h5", "-o", str(tmp_path / "p"), "--json", *extra)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)["plan"]

    p = plan("--target", "wn=0.01%", "--target", "xi=1%")
    for name, target in (("wn", 1e-4), ("xi", 1e-2)):
        need = p["params"][name]["periods_for_target"]
        # the answer is the fewest periods whose predicted sd (its weights' degrees of freedom grow
        # with the periods too) reaches the target: the plan of that many periods says so, one fewer does not
        assert plan("--periods", str(need))["params"][name]["rel_sd"] <= target * (1 + 1e-9)
        if need > 2:
            assert plan("--periods", str(need - 1))["params"][name]["rel_sd"] > target
        q = p["params"][name]
        assert q["crb_sd"] <= q["sd"]             # noisy weights never beat the bound


def test_d_optimal_weights_meet_the_equivalence_theorem(tmp_path) -> None:  # noqa: ANN001
    # Kiefer-Wolfowitz: a design is D-optimal iff max_k trace(J_k F^-1 J_k^T) equals the number of
    # parameters over every candidate line; and its det F beats the flat design's
    from dualdob.app.plan import d_optimal_weights
    from dualdob.sysid.forms import GA_PARAMS, ga_jacobian

    _ga_model(tmp_path / "prior.json")
    m = load_model(tmp_path / "prior.json")
    f = np.geomspace(1.0, 1000.0, 200)
    w = d_optimal_weights(m, f)
    th = np.array([m.Ga.params[n].value for n in GA_PARAMS])
    J = ga_jacobian(th, 2 * np.pi * f) * th
    Jr = np.stack([J.real, J.imag], axis=1)

    def info(wt: np.ndarray) -> np.ndarray:
        return np.einsum("k,kij,kil->jl", wt, Jr, Jr)

    d = np.einsum("kij,jl,kil->k", Jr, np.linalg.inv(info(w)), Jr)
    # the convex program's optimum, to the solver's tolerance, and after the 1 % drop (weights off the
    # support are below 1e-4 of the largest): measured 4.00007, so 4.001 is a 15x margin on the excess
    # (the multiplicative algorithm's 3000 steps gave 4.02)
    assert 4.0 - 1e-9 <= d.max() < 4.001
    assert np.linalg.det(info(w)) > 10 * np.linalg.det(info(np.full(f.size, 1 / f.size)))


def test_a_rigs_csv_with_the_skeletons_lines(cli, tmp_path) -> None:  # noqa: ANN001
    # a rig logs u and a to CSV; identify takes the period and the designed lines from the skeleton
    p = str(tmp_path / "ms")
    assert cli("excite", "--band", "2-400Hz", "--df", "2Hz", "--lines", "log:40", "--periods", "4", "-o", p,
               "--formats", "h5").returncode == 0
    assert cli("simulate", "sweep", "--excitation", p + ".h5", "-o", str(tmp_path / "rig.h5"), "--quiet").returncode == 0
    e = read_sweep(tmp_path / "rig.h5").experiments["acceleration"]
    np.savetxt(tmp_path / "rig.csv", np.column_stack([e.input, e.output]), delimiter=",", header="u,a", comments="")
    r = cli("identify", str(tmp_path / "rig.csv"), "--fs", "5000", "--lines-from", p + ".h5", "-o",
            str(tmp_path / "m.json"))
    assert r.returncode == 0, r.stderr
    # bins times df = 2 Hz, through the model file's decimal text: measured equal
    assert np.allclose(load_model(tmp_path / "m.json").Ga.lines_used, e.excited_bins * 2.0)
    r = cli("identify", str(tmp_path / "rig.csv"), "--fs", "4000", "--lines-from", p + ".h5", "-o",
            str(tmp_path / "m2.json"))
    assert r.returncode == 2 and "designed at 5000 Hz" in r.stderr and not (tmp_path / "m2.json").exists()


def test_d_optimal_refuses_lines_that_cannot_tell_the_parameters_apart(tmp_path) -> None:  # noqa: ANN001
    # one line gives 2 real equations for Ga's 4 parameters: no design on it has a regular information
    from dualdob.app.plan import d_optimal_weights
    from dualdob.errors import SpecificationError

    _ga_model(tmp_path / "prior.json")
    with pytest.raises(SpecificationError, match="cannot all be told apart on these lines"):
        d_optimal_weights(load_model(tmp_path / "prior.json"), np.array([10.0]))
