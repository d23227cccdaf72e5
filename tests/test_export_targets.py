"""The firmware targets (``--firmware-format``): the default ``delta-f32``, the header's delta-form
``_REF`` realisation in float32, and the others.

The default design (notch box from the band only) is refused by the CMSIS f32 target (the direct
forms cannot hold its low notch) and written by the default target, which leaves the failing CMSIS
arrays out (a ``_CMSIS_F32_OMITTED`` macro and a comment instead) and keeps the SOS and ``_REF``
arrays with the C reference. The header compiles with gcc (-Werror), and the float build's
acceleration DOB and ``_REF`` filters are checked against scipy's sosfilt of the f64 sections.
The CMSIS f64 target's array runs in CMSIS-DSP's own ``arm_biquad_cascade_df2T_f64`` (the
cmsisdsp package) against sosfilt; the q15 target is refused before any search, in one line.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
import scipy.signal

from dualdob.cli.optionnames import option_namer
from dualdob.firmware import export_header
from dualdob.firmware.realisability import InexactRealisationError, check_realisable
from dualdob.tuning import RunOptions, TuneSpec, tune_compensators

GCC = shutil.which("gcc")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wdouble-promotion", "-Wshadow", "-O1"]

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "coeffs.h"
int main(int argc, char **argv) {
    static double in1[8000], in2[8000];
    int n = 0, i;
    FILE *f;
    if (argc < 3) return 1;
    f = fopen(argv[2], "r");
    if (!f) return 2;
    while (n < 8000 && fscanf(f, "%lf %lf", &in1[n], &in2[n]) == 2) ++n;
    fclose(f);
    if (!strcmp(argv[1], "acc")) {
        dualdob_acc_dob_t s; dualdob_acc_dob_init(&s);
        for (i = 0; i < n; ++i) {
            DUALDOB_REAL u = dualdob_acc_dob_step(&s, (DUALDOB_REAL)in1[i], (DUALDOB_REAL)in2[i]);
            dualdob_acc_dob_update(&s, u);
            printf("%.17g\n", (double)u);
        }
    } else if (!strcmp(argv[1], "REF:CFA")) {
        DUALDOB_REAL st[DUALDOB_CFA_STATE_REF] = {0};
        for (i = 0; i < n; ++i)
            printf("%.17g\n", (double)dualdob_sos_ref(DUALDOB_CFA_REF, DUALDOB_CFA_NUM_STAGES, st, (DUALDOB_REAL)in1[i]));
    } else return 5;
    return 0;
}
"""


@pytest.fixture(scope="module")
def ref32_design(platform):
    run = tune_compensators(platform, TuneSpec(), options=RunOptions(starts=2))   # the default target: delta-f32
    return run


def test_default_tune_checks_ref_only_and_band_box(platform, ref32_design):
    """The tuner's default goal measures the _REF float32 realisation only; the notch box starts
    at the band's lower edge, so the notch goes below the CMSIS f32 limit (8.1 Hz at 5 kHz) and
    the CMSIS f32 target refuses the same design."""
    r = ref32_design.result
    assert ref32_design.ctx.spec.firmware_format == "delta-f32"
    assert ref32_design.ctx.bounds["f_fa_hz"][0] == pytest.approx(1.0)
    assert r.theta.f_fa_hz < 8.0
    rep = check_realisable(platform, r.design)
    assert rep.ok and {c.realisation for c in rep.checks} == {"ref32"}
    # 2e-6: the float32 roundoff bound of the _REF realisation is ~1e-6 of the peak for these
    # filters (reference_error_bound, test_export.py), measured up to 1.8e-6 (docs/goals.md)
    assert all(c.error <= 2e-6 for c in rep.checks), [c.error for c in rep.checks]
    assert not check_realisable(platform, r.design, "cmsis-f32").ok
    with pytest.raises(InexactRealisationError, match=r"retune with 'dualdob tune firmware_format cmsis-f32'") as ei:
        export_header(platform, r.design, formats="f32", target="cmsis-f32")
    assert "retune with 'dualdob tune --firmware-format cmsis-f32'" in ei.value.render(option_namer(("export",)))


@pytest.mark.skipif(GCC is None, reason="gcc not installed")
def test_default_export_compiles_and_runs(tmp_path, platform, ref32_design):
    design = ref32_design.result.design
    exp = export_header(platform, design)
    h = exp.header_text
    assert exp.target == "delta-f32" and "f32" in exp.omitted["CFA"]
    for key, fmts in exp.omitted.items():
        for fmt in fmts:
            assert f"DUALDOB_{key}_CMSIS_{fmt.upper()}[" not in h
            assert f"#define DUALDOB_{key}_CMSIS_{fmt.upper()}_OMITTED 1" in h
            assert any(w.startswith(f"{key}_CMSIS_{fmt.upper()} left out") for w in exp.warnings)
    for ef in exp.filters:   # what is kept: SOS, _REF everywhere; CMSIS arrays where they pass
        assert f"DUALDOB_{ef.key}_SOS[" in h and f"DUALDOB_{ef.key}_REF[" in h
        for fmt, real in (("f32", ("f32-df2T", "f32-df1")), ("q31", ("q31",))):
            if fmt not in exp.omitted.get(ef.key, ()):
                assert f"DUALDOB_{ef.key}_CMSIS_{fmt.upper()}[" in h
                assert all(ef.measured[r].ok for r in real), ef.key
    (tmp_path / "coeffs.h").write_text(h)
    (tmp_path / "driver.c").write_text(DRIVER)
    exe = tmp_path / "drv"
    r = subprocess.run([GCC, *CFLAGS, "-DDUALDOB_REAL=float", "-o", str(exe), str(tmp_path / "driver.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    dd = exp.discrete
    rng = np.random.default_rng(3)
    n = 3000
    t = np.arange(n) / platform.rates.fast_hz
    a = np.float32(np.sin(2 * np.pi * 3.0 * t) + 0.3 * rng.standard_normal(n)).astype(float)
    ca = np.float32(0.5 * np.sin(2 * np.pi * 7.0 * t + 1.0) + 0.1 * rng.standard_normal(n)).astype(float)

    def run(mode, x1, x2):
        f = tmp_path / "in.txt"
        np.savetxt(f, np.column_stack([x1, x2]), fmt="%.17g %.17g")
        out = subprocess.run([str(exe), mode, str(f)], check=True, capture_output=True, text=True).stdout
        return np.array([float(v) for v in out.split()])

    # the float build of the low-notch Cfa through _REF: within 1e-5 of sosfilt's peak
    ref = scipy.signal.sosfilt(dd.Cfa.sos, a)
    err = np.max(np.abs(run("REF:CFA", a, a) - ref))
    assert err <= 1e-5 * np.max(np.abs(ref)), err / np.max(np.abs(ref))
    # the acceleration DOB in float: u satisfies u = ca - [Cfa a - (Cfa Ga~) u] (scipy on the C output)
    uc = run("acc", ca, a)
    resid = uc - (ca - dd.Cfa.lfilter(a) + dd.CfaGa.lfilter(uc))
    assert np.max(np.abs(resid)) <= 1e-5 * np.max(np.abs(uc))


def test_default_export_keeps_cmsis_where_it_passes(platform):
    """The paper design: every CMSIS f32 array passes 1e-4 but CFA_GA's (the plant's 0.9971 pair,
    2.0e-4 in DF2T), which is left out and named; the older spelling --format ref32 is the same."""
    exp = export_header(platform, platform.design("paper"), formats="f32")
    assert exp.omitted == {"CFA_GA": ("f32",)}
    assert "static const float DUALDOB_CFA_CMSIS_F32[" in exp.header_text
    assert "/* DUALDOB_CFA_GA_CMSIS_F32 left out: f32-df1 differs from float64 by 0.00023" in exp.header_text
    assert export_header(platform, platform.design("paper"), formats="ref32").header_text == exp.header_text


def test_default_target_cli(tmp_path, cli):
    d = tmp_path / "d.json"
    r = cli("tune", "--band", "1-20Hz", "--model", "platform", "--starts", "2", "-o", str(d))
    assert r.returncode == 0, r.stderr
    assert "firmware delta-f32: passes export's check" in r.stdout and "notch box 1-" in r.stdout
    bad = cli("export", str(d), "-o", str(tmp_path / "f32.h"), "--firmware-format", "cmsis-f32")
    assert bad.returncode == 2 and not (tmp_path / "f32.h").exists() and bad.stderr.count("\n") == 1
    ok = cli("export", str(d), "-o", str(tmp_path / "ref.h"))
    assert ok.returncode == 0, ok.stderr
    assert "CFA_CMSIS_F32 left out" in ok.stderr and "CMSIS f32" in ok.stdout and "left out" in ok.stdout
    assert "firmware target delta-f32" in ok.stdout
    assert "DUALDOB_CFA_CMSIS_F32_OMITTED" in (tmp_path / "ref.h").read_text()


@pytest.mark.skipif(GCC is None, reason="gcc not installed")
def test_cmsis_f64_target_runs_in_the_cmsis_kernel(tmp_path, platform):
    """``--firmware-format cmsis-f64``: the header's ``_CMSIS_F64`` arrays, parsed back from the
    text, run in CMSIS-DSP's ``arm_biquad_cascade_df2T_f64`` (cmsisdsp) as scipy's sosfilt runs the
    f64 sections, and the header compiles."""
    import cmsisdsp as dsp

    from tests.test_export import _c_array

    exp = export_header(platform, platform.design("paper"), formats="f32", target="cmsis-f64")
    assert exp.target == "cmsis-f64"
    x = np.random.default_rng(5).standard_normal(3000)
    for ef in exp.filters:
        c = _c_array(exp.header_text, f"DUALDOB_{ef.key}_CMSIS_F64")
        n = ef.num_stages
        inst = dsp.arm_biquad_cascade_df2T_instance_f64()
        dsp.arm_biquad_cascade_df2T_init_f64(inst, n, c, np.zeros(2 * n))
        y = np.asarray(dsp.arm_biquad_cascade_df2T_f64(inst, x))
        y64 = scipy.signal.sosfilt(ef.filter.sos, x)
        # both are double-precision direct forms: they differ by roundoff, u = 1.1e-16 times the
        # noise gain of 1/A (~1e3 for CFA_GA's 0.9971 pair) and the signal; 1e-10 is > 100x that
        assert np.max(np.abs(y - y64)) <= 1e-10 * np.max(np.abs(y64)), ef.key
        assert ef.measured["f64-df2T"].ok
    (tmp_path / "coeffs.h").write_text(exp.header_text)
    (tmp_path / "driver.c").write_text(DRIVER)
    r = subprocess.run([GCC, *CFLAGS, "-o", str(tmp_path / "drv"), str(tmp_path / "driver.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_q15_target_is_refused_in_one_line_before_the_search(platform, cli, tmp_path):
    """CFA_GA carries Ga~'s own 6.6 Hz pole pair (radius 0.9971 at 5 kHz), which no Cfa moves and
    one q15 LSB (6.1e-5) pushes out of the unit circle: tune says so at once, in one line naming
    the filter, the pole radius and the fix; so does export."""
    from dualdob.errors import SpecificationError
    from dualdob.tuning.run import context_for

    # the API names the option by its field, the command line by its flag
    with pytest.raises(SpecificationError, match=r"^firmware_format q15: CFA_GA = Cfa Ga~ holds Ga~'s pole pair at "
                                                 r"6\.6 Hz, pole radius 0\.997101 at 5000 Hz.*q31 or delta-f32$"):
        context_for(platform, TuneSpec(firmware_format="q15"))
    out = tmp_path / "design.json"
    r = cli("tune", "--model", "platform", "--firmware-format", "q15", "-o", str(out))
    assert r.returncode == 2 and not out.exists() and r.stderr.count("\n") == 1
    assert len(r.stderr) < 300 and "pole radius 0.997101" in r.stderr and "--firmware-format q31" in r.stderr
    assert r.stderr.startswith("dualdob: error: --firmware-format q15: CFA_GA = Cfa Ga~")
    r = cli("export", "--paper", "--firmware-format", "q15", "-o", str(tmp_path / "q.h"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "pole radius 0.997101" in r.stderr
    # q15 beside the default target: the arrays it cannot hold are left out and named
    r = cli("export", "--paper", "--format", "q31,q15", "-o", str(tmp_path / "d.h"))
    assert r.returncode == 0, r.stderr
    assert "CFA_GA_CMSIS_Q15 left out" in r.stderr
    assert "#define DUALDOB_CFA_GA_CMSIS_Q15_OMITTED 1" in (tmp_path / "d.h").read_text()
    assert "DUALDOB_CFP_CMSIS_Q15[" in (tmp_path / "d.h").read_text()


def test_model_pole_refusal_against_the_pole_check(platform):
    """The up-front q15 verdict is the exporter's own pole check on Ga~'s Tustin pole pair: the
    direct-form quantiser refuses the same section at 5 kHz, and both accept it where a slower
    fast rate moves the pair away from z = 1 (the q31 target always holds it)."""
    from dualdob.discretize import discretize
    from dualdob.firmware import SectionStabilityError, check_poles, quantize_filter
    from dualdob.firmware.realisability import model_pole_refusal
    from dualdob.lti import Rational

    den = np.asarray(platform.Ga_model.den, float)
    for fs in (5000.0, 1000.0, 250.0):
        sec = discretize(Rational(np.array([den[-1]]), den), fs, name="Ga")
        try:
            check_poles(quantize_filter(sec, "q15"), sec)
            held = True
        except SectionStabilityError:
            held = False
        assert (model_pole_refusal(platform.Ga_model, fs, "q15") is None) == held, fs
        assert model_pole_refusal(platform.Ga_model, fs, "q31") is None
    assert model_pole_refusal(platform.Ga_model, 5000.0, "q15") is not None
