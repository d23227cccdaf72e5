"""Measured accuracy of the exported realisations (firmware.realisability) and export's refusal.

Oracles: the cmsisdsp kernels are the real CMSIS-DSP C code; their measured error is checked
against an independent decomposition, coefficient rounding (scipy sosfilt of the rounded
sections) plus the arithmetic bounds of firmware.quantize (float32_error_bound,
fixed_point_error_bound). Reference figure: 1.8 % of the output peak (docs/firmware.md) for the
default tuned Cfa (notch at the 1 Hz box edge) through arm_biquad_cascade_df2T_f32.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal

from dualdob.discretize import discretize_design
from dualdob.firmware import (
    InexactRealisationError,
    check_realisable,
    export_header,
    fixed_point_error_bound,
    float32_error_bound,
    measure_filter,
    quantize_filter,
)
from dualdob.firmware import realisability as rz
from dualdob.firmware.realisability import _fixed_scale
from dualdob.lti import Rational
from dualdob.platform import Design, Rates

# the default `dualdob tune --band 1-20Hz --model platform` design of today (notch on the 1 Hz edge)
EDGE = Design("edge", Rational(np.array([2.86971e-01, 8.74735e+00, 4.84318e+02]),
                               np.array([6.36620e-04, 1.00081e+00, 1.28983e+00, 3.94784e+01])),
              Rational(np.array([0.11722, 0.67804, 0.0]), np.array([0.00268, 0.10345, 1.0])))


def test_reproduces_the_issue_figure(platform):
    dd = discretize_design(platform, EDGE)
    c = measure_filter("CFA", dd.Cfa, "f32-df2T")
    assert 0.012 < c.error < 0.025 and c.refused  # reference figure: 1.8 %
    assert "pole radius 0.9998" in c.reason
    assert measure_filter("CFA", dd.Cfa, "ref32").error < 1e-6  # the low-roundoff reference holds it


@pytest.mark.parametrize("case", ["paper", "edge", "paper@4k/200"])
def test_measured_error_is_coefficient_rounding_plus_bounded_arithmetic(platform, case):
    p = platform.with_changes(rates=Rates(4000.0, 200.0, 2)) if case == "paper@4k/200" else platform
    design = EDGE if case == "edge" else p.design("paper")
    dd = discretize_design(p, design)
    x = rz.test_signal()
    for attr in ("Cfa", "CfaGa", "Cfp", "CfpGp"):
        f = getattr(dd, attr)
        y64 = scipy.signal.sosfilt(f.sos, x)
        peak = np.max(np.abs(y64))
        q = quantize_filter(f, "f32")
        coef = np.max(np.abs(scipy.signal.sosfilt(q.filter.sos, x) - y64)) / peak
        arith = float32_error_bound(q, x) / peak
        for r in ("f32-df2T", "f32-df1"):
            err = measure_filter(attr, f, r, x=x).error
            assert abs(err - coef) <= arith, (attr, r, err, coef, arith)
        q31 = quantize_filter(f, "q31")
        xi = np.round(x * _fixed_scale(f.sos, x) * 2.0 ** 31)
        y64i = scipy.signal.sosfilt(f.sos, xi * 2.0 ** -31)
        pk = np.max(np.abs(y64i))
        coef31 = np.max(np.abs(scipy.signal.sosfilt(q31.filter.sos, xi * 2.0 ** -31) - y64i)) / pk
        err31 = measure_filter(attr, f, "q31", x=x).error
        assert abs(err31 - coef31) <= fixed_point_error_bound(q31) / pk * (1 + 1e-9), (attr, err31, coef31)


def test_check_realisable_for_the_tuner(platform):
    rep = check_realisable(platform, platform.design("paper"), "cmsis-f32")
    assert rep.ok and {(c.key, c.realisation) for c in rep.warnings} == {("CFA_GA", "f32-df2T"), ("CFA_GA", "f32-df1")}
    assert check_realisable(platform, EDGE, "f32").to_dict() == check_realisable(platform, EDGE, "cmsis-f32").to_dict()
    assert check_realisable(platform, EDGE).ok   # the default target, delta-f32, holds it
    rep = check_realisable(platform, EDGE, "cmsis-f32")
    assert not rep.ok and ("CFA", "f32-df2T") in {(c.key, c.realisation) for c in rep.failures}
    rep = check_realisable(platform, EDGE, "q15")
    assert not rep.ok and any("too close to the unit circle for q15" in c.reason for c in rep.failures)
    json.dumps(rep.to_dict())
    with pytest.raises(InexactRealisationError, match=r"^CFA \(f32-df2T\) differs from float64 by 0.018"):
        export_header(platform, EDGE, target="cmsis-f32")
    exp = export_header(platform, EDGE, on_inexact="warn", target="cmsis-f32")
    assert any(w.startswith("CFA (f32-df2T)") for w in exp.warnings) and "measured vs float64" in exp.header_text


def test_export_cli_refuses_in_one_line_and_writes_nothing(tmp_path, platform, cli):
    from dualdob.designfile import DESIGN_SCHEMA, DESIGN_VERSION, write_design

    dj = tmp_path / "design.json"
    tf = lambda g: {"num": g.num.tolist(), "den": g.den.tolist()}  # noqa: E731
    write_design(dj, {"schema": DESIGN_SCHEMA, "version": DESIGN_VERSION, "name": "edge", "Cfa": tf(EDGE.Cfa),
                      "Cfp": tf(EDGE.Cfp), "models": {"Ga": tf(platform.Ga_model), "Gp": tf(platform.Gp_model),
                                                      "delay_s": platform.model_delay_s}})
    out = tmp_path / "c.h"
    r = cli("export", str(dj), "-o", str(out), "--firmware-format", "cmsis-f32")
    assert r.returncode == 2 and not out.exists()
    line = r.stderr.strip()
    assert "\n" not in line and "CFA (f32-df2T)" in line and "0.018" in line and "--firmware-format cmsis-f32" in line
    assert "export with --firmware-format delta-f32" in line
    r = cli("export", str(dj), "-o", str(out), "--allow-inexact", "--firmware-format", "cmsis-f32")
    assert r.returncode == 0 and out.exists() and "warning: CFA (f32-df2T)" in r.stderr
    r = cli("export", "--paper", "-o", str(tmp_path / "p.h"), "--firmware-format", "cmsis-f32")
    assert r.returncode == 0 and "CFA_GA (f32-df2T) differs" in r.stderr and "measured vs float64" in r.stdout
    # the default target writes the same design, its CMSIS f32 CFA array left out and named
    r = cli("export", str(dj), "-o", str(out))
    assert r.returncode == 0 and "CFA_CMSIS_F32 left out: f32-df2T differs from float64 by 0.018" in r.stderr
