"""Describing a rig: the transfer-function parser, the platform writer, the loop design,
``platform init`` / ``platform check``, and the model file's platform record.

Oracles: python-control's transfer-function algebra for the parser; python-control
``interconnect`` of the broken diagram (tests/test_diskmargin.py) with ``control.disk_margins``
for the designed loops' margins and crossovers; the loader itself for the writer (round trip).
"""

from __future__ import annotations

import json
import math
import warnings

import control
import numpy as np
import pytest

from dualdob.errors import DualdobWarning, ModelFileError
from dualdob.loops.algebra import LoopBlocks, hz_to_rad
from dualdob.loops.analysis import dense_grid_hz
from dualdob.loops.diskmargin import BREAK_POINTS, alpha_for_margins, disk_margins
from dualdob.loops.loopdesign import LOOPS, loop_summary
from dualdob.lti import Rational, parse_expression, parse_rational
from dualdob.modelfile import load_model, platform_stamp, write_model
from dualdob.platform import controllers_hash, load_platform, reference_platform_path
from dualdob.platformtoml import platform_toml

from .conftest import run_cli_inprocess as run_cli
from .test_diskmargin import _broken_loop

GIMBAL = reference_platform_path().with_name("gimbal_platform.toml")
#: Expressions beside the same transfer function written in python-control's algebra.
EXPRESSIONS = [
    ("107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))", lambda s: 107 * (0.0003 * s + 1) / ((0.67 * s + 1) * (0.00019 * s + 1))),
    ("2000*0.5(0.2 s+1)/(s+1)", lambda s: 2000 * 0.5 * (0.2 * s + 1) / (s + 1)),
    ("1/(s (0.0006 s + 1)(0.003 s + 1))", lambda s: 1 / (s * (0.0006 * s + 1) * (0.003 * s + 1))),
    ("-3.4 s^2/(s^2 + 2 s + 1) + 0.5/(s + 3)", lambda s: -3.4 * s**2 / (s**2 + 2 * s + 1) + 0.5 / (s + 3)),
    ("(s/10 + 1)^2 / (s/100 + 1)^3 - 2e-3", lambda s: (s / 10 + 1) ** 2 / (s / 100 + 1) ** 3 - 2e-3),
    ("[0.0321, 107] / [0.0001273, 0.67019, 1]", lambda s: control.tf([0.0321, 107], [0.0001273, 0.67019, 1])),
]


@pytest.mark.parametrize("text,built", EXPRESSIONS, ids=[e[0] for e in EXPRESSIONS])
def test_expression_matches_python_control(text, built):
    g = parse_rational(text, where="--x")
    ref = built(control.tf("s"))
    w = np.logspace(-2, 4, 40)
    # both evaluate low-order polynomials of the same coefficients: rounding only (1e-10 is a
    # thousand times the 1e-13 spread of the two evaluations measured here)
    np.testing.assert_allclose(g.freqresp(w), ref(1j * w), rtol=1e-10)


def test_expression_and_table_are_one_parser(platform):
    ca = parse_rational("107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))", where="Ca")
    # the numerator is one product of two decimals (exact to 1 ulp: measured equal), the denominator a
    # product of two factors (measured 1.7e-16 relative); 1e-15 and 1e-12 hold those roundings
    np.testing.assert_allclose(ca.num, platform.Ca.num, rtol=1e-15)
    np.testing.assert_allclose(ca.den, platform.Ca.den, rtol=1e-12)
    assert parse_expression("s^2", where="x").relative_degree == -2     # the expression itself may be improper
    with pytest.raises(ValueError, match="improper"):
        parse_rational("s^2", where="x")                                 # a block may not


@pytest.mark.parametrize("text,needle", [
    ("107 (0.0003 s + 1", "expected ')' at character 18"),
    ("foo", "cannot read 'foo' at character 1"),
    ("1/0", "division by zero"),
    ("", "expected a transfer function"),
    ("2 ^ s", "whole power"),
    ("[1, ] / [1]", "expected a number"),
    ("s/(s - s)", "division by zero"),
])
def test_expression_errors_name_the_place(text, needle):
    with pytest.raises(ValueError, match="--ca") as exc:
        parse_rational(text, where="--ca")
    assert needle in str(exc.value)


@pytest.mark.parametrize("path", [None, GIMBAL])
def test_platform_toml_reads_back_to_the_same_platform(tmp_path, path):
    p = load_platform(path)
    out = tmp_path / "p.toml"
    out.write_text(platform_toml(p))
    q = load_platform(out)
    for b in ("Ga", "Ga_model", "Gp_model", "Ca", "Cv", "Cp"):
        np.testing.assert_array_equal(getattr(p, b).num, getattr(q, b).num, err_msg=b)   # repr floats: exact
        np.testing.assert_array_equal(getattr(p, b).den, getattr(q, b).den, err_msg=b)
    assert (p.rates, p.noise, p.actuator, p.model_delay_frames, p.name) == (q.rates, q.noise, q.actuator,
                                                                            q.model_delay_frames, q.name)
    assert set(p.designs) == set(q.designs)


def test_platform_file_takes_expressions(tmp_path, platform):
    text = reference_platform_path().read_text().replace(
        "[controllers.Cp]          # 5 (3.8 s + 1)/(s + 1), Eq. 37\nnum = [19.0, 5.0]\nden = [1.0, 1.0]",
        "[controllers]\nCp = \"5 (3.8 s + 1)/(s + 1)\"")
    assert 'Cp = "5' in text
    (tmp_path / "p.toml").write_text(text)
    q = load_platform(tmp_path / "p.toml")
    np.testing.assert_array_equal(q.Cp.num, platform.Cp.num)
    assert controllers_hash(q) == controllers_hash(platform)


def test_controllers_hash_is_the_controllers(platform):
    same = platform.with_changes(Cv=Rational(platform.Cv.num * 3.0, platform.Cv.den * 3.0))
    other = platform.with_changes(Cp=platform.Cp * 1.01)
    assert controllers_hash(same) == controllers_hash(platform) != controllers_hash(other)
    plant = platform.with_changes(Ga=platform.Ga * 2.0)             # the plant is not a controller
    assert controllers_hash(plant) == controllers_hash(platform)


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")   # the oracle's realisation of the blocks
def test_design_loops_reaches_targets_and_margins_by_python_control(tmp_path):
    # the gimbal's two-mass plant, an acceleration crossover between its anti-resonance (54 Hz)
    # and resonance (76 Hz), where Re Ga < 0: the design must keep the plant's overall sign
    g = load_platform(GIMBAL)
    ga = "[" + ", ".join(repr(float(x)) for x in g.Ga.num) + "] / [" + ", ".join(repr(float(x)) for x in g.Ga.den) + "]"
    out = tmp_path / "rig.toml"
    targets = {"acceleration": 60.0, "velocity": 20.0, "position": 1.5}
    r = run_cli("platform", "init", "--ga", ga, "--fast-hz", "2kHz", "--ccd-hz", "50", "--ccd-latency-frames", "1",
                "--design-loops", "--crossover-a", "60", "--crossover-v", "20Hz", "--crossover-p", "1.5", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert "velocity                20" in r.stdout and "multi-rate loop: stable" in r.stdout
    assert "Gp~ derived from Ga~" in r.stdout
    d = load_platform(out)
    b = LoopBlocks.from_platform(d, None)
    # each loop, inside out, from the broken diagram with the outer loops open (Cv = Cp = 0 for
    # the acceleration loop at u, Cp = 0 for the velocity loop at r_a, all closed at v)
    zero = Rational.constant(0.0)
    loops = {"acceleration": (b.with_(Cv=zero, Cp=zero), "u"), "velocity": (b.with_(Cp=zero), "r_a"),
             "position": (b, "v")}
    for loop, (bb, pt) in loops.items():
        L = _broken_loop(bb, pt, 6)
        w = float(hz_to_rad(targets[loop]))
        # |L| = 1 at the target; Pade-6 of delays <= 30 ms at <= 60 Hz: error far below 1e-6
        assert abs(L(1j * w)) == pytest.approx(1.0, rel=1e-6), loop
    f = dense_grid_hz(d, 1500)
    ours = disk_margins(b, f, pade_order=6, refine=False)
    for pt in BREAK_POINTS:
        dm, _, _ = control.disk_margins(_broken_loop(b, pt, 6), hz_to_rad(f), skew=0.0)
        # same grid and Pade order: measured 1.1e-15 relative; 1e-6 as in tests/test_diskmargin.py
        assert ours[pt].alpha == pytest.approx(dm, rel=1e-6), pt
        assert dm >= alpha_for_margins(6.0, 30.0), pt


def test_bundled_gimbal_is_a_two_mass_plant_with_good_loops():
    g = load_platform(GIMBAL)
    z, p = g.Ga.zeros(), g.Ga.poles()
    fz = sorted(abs(z[np.abs(z.imag) > 0]) / (2 * np.pi))
    fp = sorted(abs(p[np.abs(p.imag) > 0]) / (2 * np.pi))
    assert len(fz) == 2 and len(fp) == 2 and fz[0] < fp[0]          # anti-resonance below the resonance
    assert g.Ga.dc_gain() > 0 and (g.rates.fast_hz, g.rates.ccd_hz) == (2000.0, 50.0)
    s = loop_summary(g)
    assert s.stable and s.meets(6.0, 30.0)
    for loop in LOOPS:
        assert math.isfinite(s.crossovers_hz[loop])


def test_three_loops_unstable_names_the_controllers(platform):
    from dualdob.tuning.optimize import three_loops_unstable

    assert three_loops_unstable(platform) == ""
    hot = platform.with_changes(Cp=platform.Cp * 20.0)
    assert "platform's controllers Ca, Cv, Cp" in three_loops_unstable(hot)


# ----------------------------------------------------------------------------- command line
@pytest.fixture
def model_json(tmp_path, platform):
    from dataclasses import replace

    from dualdob.tuning.designio import synthetic_model_file

    mf = replace(synthetic_model_file(platform), platform=platform_stamp(platform))
    path = tmp_path / "model.json"
    write_model(path, mf)
    return path


REF_LOOPS = ["--ca", "107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))", "--cv", "[200, 1000] / [1, 1]",
             "--cp", "5 (3.8 s + 1)/(s + 1)"]
RATES = ["--fast-hz", "5kHz", "--ccd-hz", "100", "--ccd-latency-frames", "2"]


def test_init_with_the_rigs_controllers_then_check(tmp_path, model_json, platform):
    out = tmp_path / "rig.toml"
    r = run_cli("platform", "init", "--from", str(model_json), *RATES, *REF_LOOPS, "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    q = load_platform(out)
    assert controllers_hash(q) == controllers_hash(platform)       # same controllers: the model stays valid
    np.testing.assert_allclose(q.Gp_model.den, load_model(model_json).Gp.tf.den)
    text = out.read_text()
    assert text.count("# DEFAULT") == 5 and "[(rad/s^2)/sqrt(Hz)]" in text
    c = run_cli("platform", "check", str(out), "--json")
    assert c.returncode == 0, c.stderr
    doc = json.loads(c.stdout)
    ref = loop_summary(platform.with_changes(Ga=q.Ga))
    # the command evaluates the same summary of the same plant: measured equal; 1e-9 allows JSON's
    # shortest round-trip repr only (exact for a float64)
    assert doc["stable"] and doc["disk_margins"]["v"]["alpha"] == pytest.approx(ref.margins["v"].alpha, rel=1e-9)


@pytest.mark.parametrize("args,needle", [
    (["--ca", "107 (0.0003 s + 1", "--cv", "10/s", "--cp", "5"], "--ca: expected ')'"),
    (["--ca", "s^2/(s + 1)", "--cv", "10/s", "--cp", "5"], "--ca: improper"),
    (["--ca", "10/(s + 1)", "--cv", "10/(s - 2)", "--cp", "5"], "--cv: unstable"),
    (["--ca", "10/(s + 1)", "--cv", "10/s^2", "--cp", "5"], "--cv: more than one pole at s = 0"),
    (["--ca", "10/(s + 1)", "--cv", "10/s"], "missing --cp"),
])
def test_init_bad_controllers(tmp_path, model_json, args, needle):
    out = tmp_path / "bad.toml"
    r = run_cli("platform", "init", "--from", str(model_json), *RATES, *args, "-o", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dualdob: error: ") and needle in lines[0], r.stderr
    assert not out.exists() and list(tmp_path.glob(".bad.toml*")) == []


@pytest.mark.parametrize("args,needle", [
    (["--fast-hz", "1kHz", "--ccd-hz", "60", "--ccd-latency-frames", "1", "--design-loops"], "must be a whole number"),
    (["--fast-hz", "1kHz", "--ccd-hz", "50", "--ccd-latency-frames", "8", "--design-loops"], "--ccd-latency-frames"),
    (["--fast-hz", "1kHz", "--ccd-hz", "50", "--ccd-latency-frames", "1", "--design-loops", "--crossover-p", "8Hz"],
     "--crossover-p: 8 Hz is above a tenth of the 50 Hz"),
    (["--fast-hz", "1kHz", "--ccd-hz", "50", "--ccd-latency-frames", "1", "--design-loops", "--crossover-a", "150"],
     "--crossover-a: 150 Hz is above a tenth"),
    (["--fast-hz", "1kHz", "--ccd-hz", "50", "--ccd-latency-frames", "1", "--design-loops", "--crossover-v", "50",
      "--crossover-a", "40"], "increase inwards"),
    (["--fast-hz", "1kHz", "--ccd-hz", "50", "--ccd-latency-frames", "1", "--crossover-v", "20"], "add --design-loops"),
    (["--fast-hz", "1kHz", "--ccd-hz", "50", "--ccd-latency-frames", "1", "--design-loops", "--ca", "1/(s+1)"],
     "do not also give --ca"),
])
def test_init_bad_rates_latency_crossovers(tmp_path, model_json, args, needle):
    out = tmp_path / "bad.toml"
    r = run_cli("platform", "init", "--from", str(model_json), *args, "-o", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dualdob: error: ") and needle in lines[0], r.stderr
    assert not out.exists()


def test_init_unstable_plant_and_unstable_given_loops(tmp_path):
    out = tmp_path / "bad.toml"
    r = run_cli("platform", "init", "--ga", "2/(s^2 - 3 s + 100)", *RATES, "--design-loops", "-o", str(out))
    assert r.returncode == 2 and "--ga: Ga~: unstable" in r.stderr and not out.exists()
    hot = ["--ca", "107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))", "--cv", "[200, 1000] / [1, 1]",
           "--cp", "100 (3.8 s + 1)/(s + 1)"]
    ref = load_platform()
    ga = "[" + ", ".join(repr(float(x)) for x in ref.Ga.num) + "] / [" + ", ".join(repr(float(x)) for x in ref.Ga.den) + "]"
    r = run_cli("platform", "init", "--ga", ga, *RATES, *hot, "-o", str(out))
    assert r.returncode == 2 and "unstable in the multi-rate loop" in r.stderr and not out.exists(), r.stderr


def test_check_refuses_unstable_loops(tmp_path):
    text = reference_platform_path().read_text().replace("num = [19.0, 5.0]", "num = [380.0, 100.0]")
    (tmp_path / "hot.toml").write_text(text)
    r = run_cli("platform", "check", str(tmp_path / "hot.toml"))
    assert r.returncode == 2 and "unstable in the multi-rate loop" in r.stderr and r.stdout == ""
    r = run_cli("platform", "check", str(reference_platform_path().with_name("base_rate_flat_1-20Hz.csv")))
    assert r.returncode == 2 and "not an input of platform check" in r.stderr


def test_tune_refuses_a_model_of_other_controllers(tmp_path, model_json):
    out = tmp_path / "d.json"
    r = run_cli("tune", "--model", str(model_json), "--platform", str(GIMBAL), "-o", str(out))
    assert r.returncode == 2 and not out.exists()
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "platform 'reference'" in err[0] and "platform 'gimbal'" in err[0]
    assert "no --platform (the bundled reference platform)" in err[0]


def test_model_without_platform_record_loads_with_one_warning(tmp_path, model_json, platform):
    from dualdob.tuning.designio import resolve_models

    doc = json.loads(model_json.read_text())
    del doc["platform"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    assert load_model(old).platform is None
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        resolve_models(platform, str(old))
    ours = [w for w in got if issubclass(w.category, DualdobWarning)]
    assert len(ours) == 1 and "does not record the platform" in str(ours[0].message)
    with pytest.raises(ModelFileError, match="gimbal"):
        resolve_models(load_platform(GIMBAL), str(model_json))


def test_infeasible_start_names_the_controllers(tmp_path):
    r = run_cli("tune", "--model", "platform", "--peak-db", "1", "-o", str(tmp_path / "d.json"))
    assert r.returncode == 2 and not (tmp_path / "d.json").exists()
    assert "three loops alone miss it" in r.stderr and "platform's controllers Ca, Cv, Cp" in r.stderr


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")   # the oracle's realisation of the blocks
def test_gimbal_tune_beats_its_three_loops_and_exports(tmp_path):
    from dualdob.designfile import load_design

    design, header = tmp_path / "d.json", tmp_path / "c.h"
    r = run_cli("tune", "--model", "platform", "--platform", str(GIMBAL), "--starts", "1", "-o", str(design))
    assert r.returncode == 0, r.stderr
    doc = json.loads(design.read_text())
    assert doc["stability"]["stable"]
    g = load_platform(GIMBAL)
    d = load_design(design)
    # E_dual and E_0 are the sensitivities at u (DESIGN.md §9): from the interconnected diagram
    # (python-control, Pade-6 delays), 1 / (1 + L_u), on the design's own band grid
    f = np.logspace(0, np.log10(20), 200)
    s = 1j * hz_to_rad(f)
    S_dual = 1 / (1 + _broken_loop(LoopBlocks.from_platform(g, d), "u", 6)(s))
    S_0 = 1 / (1 + _broken_loop(LoopBlocks.from_platform(g, None), "u", 6)(s))
    imp = 20 * np.log10(np.abs(S_dual / S_0))
    assert imp.mean() < -10.0 and imp.max() < 0.0           # better than the three loops at every in-band line
    # the tuner's figure on the same grid: the Pade error at 20 Hz (30 ms) is below 1e-4 dB
    assert imp.mean() == pytest.approx(doc["objective"]["band_average_db"], abs=1e-3)
    r = run_cli("export", str(design), "--platform", str(GIMBAL), "-o", str(header))
    assert r.returncode == 0, r.stderr
    text = header.read_text()
    assert "DUALDOB_FAST_HZ" in text and "2000" in text and "CFP_GP" in text


@pytest.mark.parametrize("name", ["dualdob.lti", "dualdob.platformtoml", "dualdob.platform", "dualdob.modelfile"])
def test_doctests_of_the_parser_writer_and_records(name):
    import doctest
    import importlib

    res = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted > 0 and res.failed == 0
