"""Firmware export: header compiles (gcc, two translation units), the C reference matches
scipy, the CMSIS arrays match the real CMSIS-DSP kernels (cmsisdsp), the exported DOB keeps
the continuous |1 - Ga~ Cfa|, and bad input fails cleanly."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from dualdob.discretize import DiscreteFilter, discretize_design
from dualdob.errors import DualdobInputError, DualdobWarning
from dualdob.firmware import (
    BOUNDS,
    DOB_FILTERS,
    REFUSE_FACTOR,
    TARGETS,
    CoefficientOverflowError,
    SectionStabilityError,
    UnsupportedFormatError,
    check_poles,
    export_header,
    export_json,
    fixed_point_error_bound,
    float32_error_bound,
    judge_realisations,
    measure_filter,
    quantize_filter,
    quantized_design,
)
from dualdob.firmware.export import _realisations
from dualdob.firmware.realization import reference_coefficients, reference_error_bound, reference_filter
from dualdob.lti import Rational
from dualdob.platform import Design, Rates

from .conftest import run_cli_inprocess

GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc not installed")
KEYS = {"CFA": "Cfa", "CFA_GA": "CfaGa", "CFP": "Cfp", "CFP_GP": "CfpGp", "CA": "Ca", "CV": "Cv", "CP": "Cp"}
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wdouble-promotion", "-Wshadow", "-O1"]


def _other_design() -> Design:
    """A different notch (25 Hz, xi 0.5, zero at 300 rad/s) and Cfp with other corners."""
    w, xi = 2 * np.pi * 25.0, 0.5
    cfa = Rational(np.array([4.0, 1200.0]), np.array([1.0, 2 * xi * w, w * w]))
    # Cfp = s (1 - Ep) with Ep = 0.3 (0.01/0.3 s + 1)/(0.01 s + 1) (Kp T1 = T2, proper): 0.7 s/(0.01 s + 1)
    cfp = Rational(np.array([0.7, 0.0]), np.array([0.01, 1.0]))
    return Design(name="other", Cfa=cfa, Cfp=cfp)


CASES = {
    "paper@5k/100": lambda p: (p, p.design("paper")),
    "other@5k/100": lambda p: (p, _other_design()),
    "paper@4k/200": lambda p: (p.with_changes(rates=Rates(fast_hz=4000.0, ccd_hz=200.0, ccd_latency_frames=2)),
                               p.design("paper")),
}


def _c_array(text: str, name: str) -> np.ndarray:
    m = re.search(rf"static const \w+ {name}\[(\d+)\] = \{{(.*?)\}};", text, re.S)
    assert m, name
    vals = [v.strip() for v in m.group(2).replace("\n", " ").split(",") if v.strip()]
    assert len(vals) == int(m.group(1))
    conv = []
    for v in vals:
        v = v.rstrip("f")
        if "-" in v and " - 1)" in v:  # (-2147483647 - 1)
            conv.append(float(-(2 ** 31) if "2147483647" in v else -(2 ** 15)))
        else:
            conv.append(float(v))
    return np.array(conv)


def _macro(text: str, name: str) -> float:
    m = re.search(rf"#define {name} (\S+)", text)
    assert m, name
    return float(m.group(1))


@pytest.fixture(scope="module")
def paper_export(platform):
    return export_header(platform, platform.design("paper"), formats="f32,q31", include_controllers=True, on_inexact="warn")


# ------------------------------------------------------------------------------- C side

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "coeffs.h"
/* usage: driver MODE FILE; MODE acc|pos (two columns in), or F32:<name>, Q31:<name>, Q15:<name> */
#define MAXN 200000
static double in1[MAXN], in2[MAXN];
int main(int argc, char **argv)
{
    FILE *fp; int n = 0; int i;
    if (argc < 3) return 3;
    fp = fopen(argv[2], "r");
    if (!fp) return 4;
    while (n < MAXN && fscanf(fp, "%lf %lf", &in1[n], &in2[n]) == 2) ++n;
    fclose(fp);
    if (!strcmp(argv[1], "acc")) {
        pfx_acc_dob_t s; pfx_acc_dob_init(&s);
        for (i = 0; i < n; ++i) {   /* in1 = Ca output, in2 = a_m; u applied unclipped */
            PFX_REAL u = pfx_acc_dob_step(&s, (PFX_REAL)in1[i], (PFX_REAL)in2[i]);
            pfx_acc_dob_update(&s, u);
            printf("%.17g\n", (double)u);
        }
    } else if (!strcmp(argv[1], "pos")) {
        pfx_pos_dob_t s; pfx_pos_dob_init(&s);
        for (i = 0; i < n; ++i) printf("%.17g\n", (double)pfx_pos_dob_step(&s, (PFX_REAL)in1[i], (PFX_REAL)in2[i]));
    }
    FILTER_CASES
    else return 5;
    return 0;
}
"""


def _filter_cases(P: str, p: str, keys: list[str], fixed: list[str]) -> str:
    out = []
    for k in keys:
        out.append(f"""else if (!strcmp(argv[1], "REF:{k}")) {{
        PFX_REAL st[{P}_{k}_STATE_REF] = {{0}};
        for (i = 0; i < n; ++i) printf("%.17g\\n", (double){p}_sos_ref({P}_{k}_REF, {P}_{k}_NUM_STAGES, st, (PFX_REAL)in1[i]));
    }}""")
        out.append(f"""else if (!strcmp(argv[1], "F32:{k}")) {{
        PFX_REAL st[{P}_{k}_STATE_DF2T] = {{0}};
        for (i = 0; i < n; ++i) printf("%.17g\\n", (double){p}_sos_df2t({P}_{k}_CMSIS_F32, {P}_{k}_NUM_STAGES, st, (PFX_REAL)in1[i]));
    }}""")
        if "q31" in fixed:
            out.append(f"""else if (!strcmp(argv[1], "Q31:{k}")) {{
        int32_t st[{P}_{k}_STATE_DF1] = {{0}};
        for (i = 0; i < n; ++i)
            printf("%ld\\n", (long){p}_sos_df1_q31({P}_{k}_CMSIS_Q31, {P}_{k}_NUM_STAGES, {P}_{k}_POSTSHIFT_Q31,
                                                   st, (int32_t)in1[i]));
    }}""")
        if "q15" in fixed:
            out.append(f"""else if (!strcmp(argv[1], "Q15:{k}")) {{
        int16_t st[{P}_{k}_STATE_DF1] = {{0}};
        for (i = 0; i < n; ++i)
            printf("%ld\\n", (long){p}_sos_df1_q15({P}_{k}_CMSIS_Q15, {P}_{k}_NUM_STAGES, {P}_{k}_POSTSHIFT_Q15,
                                                   st, (int16_t)in1[i]));
    }}""")
    return "\n    ".join(out)


class Driver:
    """The header compiled with a test driver; runs a mode on two input columns."""

    def __init__(self, tmp: Path, header: str, prefix: str, keys: list[str], fixed: list[str], real: str):
        self.tmp = tmp
        (tmp / "coeffs.h").write_text(header)
        src = DRIVER.replace("FILTER_CASES", _filter_cases(prefix.upper(), prefix.lower(), keys, fixed))
        src = src.replace("pfx_", prefix.lower() + "_").replace("PFX_", prefix.upper() + "_")
        src = src.replace('#include <stdlib.h>', '#include <stdlib.h>\n#include <string.h>')
        (tmp / "driver.c").write_text(src)
        self.exe = tmp / f"driver_{real}"
        subprocess.run([GCC, *CFLAGS, f"-D{prefix.upper()}_REAL={real}", "-o", str(self.exe), str(tmp / "driver.c")],
                       check=True, capture_output=True, text=True)

    def run(self, mode: str, x1: np.ndarray, x2: np.ndarray | None = None, ints: bool = False) -> np.ndarray:
        x2 = np.zeros_like(x1) if x2 is None else x2
        f = self.tmp / "in.txt"
        fmt = "%d %d" if ints else "%.17g %.17g"
        np.savetxt(f, np.column_stack([x1, x2]), fmt=fmt)
        r = subprocess.run([str(self.exe), mode, str(f)], check=True, capture_output=True, text=True)
        return np.array([float(v) for v in r.stdout.split()])


@needs_gcc
def test_header_compiles_in_two_translation_units(tmp_path, paper_export):
    (tmp_path / "dualdob_coeffs.h").write_text(paper_export.header_text)
    (tmp_path / "a.c").write_text('#include "dualdob_coeffs.h"\n'
                                  'float run_acc(float a, float ca) { dualdob_acc_dob_t s; float u; dualdob_acc_dob_init(&s);\n'
                                  '  u = dualdob_acc_dob_step(&s, ca, a); dualdob_acc_dob_update(&s, u); return u; }\n')
    (tmp_path / "b.c").write_text('#include <stdio.h>\n#include "dualdob_coeffs.h"\n#include "dualdob_coeffs.h"\n'
                                  'float run_acc(float a, float u);\n'
                                  'int main(void) { dualdob_pos_dob_t p; dualdob_pos_dob_init(&p);\n'
                                  '  printf("%d %d %.9g %.9g\\n", DUALDOB_CFA_GA_NUM_STAGES, DUALDOB_CFP_GP_DELAY_FRAMES,\n'
                                  '    (double)run_acc(1.0f, 0.0f), (double)dualdob_pos_dob_step(&p, 1.0f, 0.0f));\n'
                                  '  return 0; }\n')
    exe = tmp_path / "ab"
    r = subprocess.run([GCC, *CFLAGS, "-o", str(exe), str(tmp_path / "a.c"), str(tmp_path / "b.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    dd = paper_export.discrete
    assert int(out[0]) == dd.CfaGa.sos.shape[0]
    assert int(out[1]) == dd.CfpGp.delay_samples == 2
    # first sample: u = -b0(Cfa) / (1 - g), g = prod b0(Cfa Ga~); Cfp d_p = b0(Cfp) for a unit input
    g = float(np.prod(dd.CfaGa.sos[:, 0]))
    assert float(out[2]) == pytest.approx(-dd.Cfa.sos[0, 0] / (1 - g), rel=1e-6)
    assert float(out[3]) == pytest.approx(dd.Cfp.sos[0, 0], rel=1e-6)


def test_header_arrays_are_the_exported_values(paper_export):
    h = paper_export.header_text
    for ef in paper_export.filters:
        F = f"DUALDOB_{ef.key}"
        assert _macro(h, f"{F}_NUM_STAGES") == ef.num_stages
        assert _macro(h, f"{F}_FS_HZ") == ef.filter.fs_hz
        np.testing.assert_array_equal(_c_array(h, f"{F}_SOS"), ef.filter.sos.ravel())
        c32 = _c_array(h, f"{F}_CMSIS_F32")
        np.testing.assert_array_equal(c32.astype(np.float32), ef.formats["f32"].cmsis.astype(np.float32))
        # layout {b0, b1, b2, -a1, -a2}: the negated denominators
        np.testing.assert_allclose(c32.reshape(-1, 5)[:, 3:], -ef.filter.sos[:, 4:], rtol=1e-6, atol=1e-7)
        q31 = _c_array(h, f"{F}_CMSIS_Q31")
        s = int(_macro(h, f"{F}_POSTSHIFT_Q31"))
        # rounding to Q31 at post-shift s is at most half an LSB, 2^(s - 31) / 2 (measured 0.36 LSB)
        np.testing.assert_allclose(q31 * 2.0 ** (s - 31), np.r_[[np.r_[r[:3], -r[4:]] for r in ef.filter.sos]].ravel(),
                                   atol=2.0 ** (s - 31))
        assert np.max(np.abs(q31 * 2.0 ** -31)) < 1.0
    assert "DUALDOB_CFP_GP_DELAY_FRAMES 2" in h
    for word in ("dualdob 0.1", "Sign convention", "5000 Hz", "100 Hz", "Cfa  = num [6.3, 18000]"):
        assert word in h


def _f32(x: np.ndarray) -> np.ndarray:
    """A test signal of float32 samples (what the firmware's DOB steps receive)."""
    return np.asarray(x, dtype=np.float32).astype(float)


@needs_gcc
@pytest.mark.parametrize("case", list(CASES))
def test_c_reference_matches_sosfilt(tmp_path, platform, case):
    """The float (default) build of the C reference is within 1e-5 of the peak of sosfilt of
    the exported f64 sections, for both DOB steps and every filter, and within the derived
    bound; the double build within 1e-10 (sosfilt itself rounds in double: ~1e-13). The CMSIS-order DF2T in float stays within its
    (looser) bound against sosfilt of the f32-rounded sections."""
    plat, design = CASES[case](platform)
    exp = export_header(plat, design, formats="f32,q31", prefix="LOS", include_controllers=True, on_inexact="warn")
    keys = [ef.key for ef in exp.filters]
    drv32 = Driver(tmp_path, exp.header_text, "LOS", keys, ["q31"], "float")
    drv64 = Driver(tmp_path, exp.header_text, "LOS", keys, ["q31"], "double")
    dd, q32 = exp.discrete, quantized_design(exp.discrete, "f32")
    rng = np.random.default_rng(7)
    n_fast, n_ccd = 3000, 400
    t = np.arange(n_fast) / plat.rates.fast_hz
    a = _f32(np.sin(2 * np.pi * 5.0 * t) + 0.3 * rng.standard_normal(n_fast))
    u = _f32(0.5 * np.sin(2 * np.pi * 7.0 * t + 1.0) + 0.1 * rng.standard_normal(n_fast))
    th = _f32(rng.standard_normal(n_ccd) * 1e-3)
    v = _f32(rng.standard_normal(n_ccd) * 0.2)
    ca = u  # any Ca output sequence [V]
    pos_ref = dd.Cfp.lfilter(th) - dd.CfpGp.lfilter(v)
    # the delay line of the position DOB: D~ frames of v
    pos_nodelay = dd.Cfp.lfilter(th) - scipy.signal.sosfilt(dd.CfpGp.sos, v)
    assert np.max(np.abs(pos_ref - pos_nodelay)) > 1e-3 * np.max(np.abs(pos_ref))
    v_prev = np.r_[0.0, v[:-1]]  # the step is given the previous frame's command
    vd = np.r_[np.zeros(dd.CfpGp.delay_samples), v][: v.size]
    pos_b = reference_error_bound(dd.Cfp.sos, th) + reference_error_bound(dd.CfpGp.sos, vd)
    for drv, tol in ((drv64, 1e-10), (drv32, 1e-5)):
        err = np.max(np.abs(drv.run("pos", th, v_prev) - pos_ref))
        assert err <= tol * np.max(np.abs(pos_ref)), (drv.exe.name, err / np.max(np.abs(pos_ref)))
        if drv is drv32:
            assert 0 < err <= pos_b, (err, pos_b)
        # acceleration DOB: the returned u satisfies the loop equation of the simulation,
        # u = ca - [Cfa a_m - (Cfa Ga~) u], checked with scipy on the C output
        uc = drv.run("acc", ca, a)
        resid = uc - (ca - dd.Cfa.lfilter(a) + dd.CfaGa.lfilter(uc))
        assert np.max(np.abs(resid)) <= tol * np.max(np.abs(uc)), (drv.exe.name, np.max(np.abs(resid)))
    for key in keys:
        f = getattr(dd, KEYS[key])
        x = a if f.fs_hz == plat.rates.fast_hz else v
        ref = scipy.signal.sosfilt(f.sos, x)
        peak = np.max(np.abs(ref))
        err = np.max(np.abs(drv32.run(f"REF:{key}", x) - ref))
        # the float32 C reference: at most 1.9e-7 of the peak over the seven filters
        # (bench/results/bench_export.txt, ref err/peak); 1e-5 is 50x
        assert err <= 1e-5 * peak, (key, err / peak)
        bound = reference_error_bound(f.sos, x)
        assert err <= bound, key
        assert bound <= 1e-5 * peak, (key, bound / peak)  # the worst case meets the issue too
        assert np.max(np.abs(drv64.run(f"REF:{key}", x) - ref)) <= 1e-10 * peak, key
        # the CMSIS-order DF2T on the f32 arrays: only within its first-order bound
        f_32 = getattr(q32, KEYS[key])
        ref32 = scipy.signal.sosfilt(f_32.sos, x)
        assert np.max(np.abs(drv32.run(f"F32:{key}", x) - ref32)) <= float32_error_bound(exp.get(key).formats["f32"], x), key


@needs_gcc
def test_c_reference_is_the_documented_algorithm(tmp_path, platform):
    """The compiled float reference equals, bit for bit, the Python model of the realisation
    (reference_filter in float32), and the float32 DF2T of the same sections is >= 10x worse
    for CFA_GA (the 0.9971 pole pair) -- the reason for the realisation."""
    exp = export_header(platform, platform.design("paper"), formats="f32", prefix="LOS", on_inexact="warn")
    drv = Driver(tmp_path, exp.header_text, "LOS", ["CFA_GA"], [], "float")
    rng = np.random.default_rng(3)
    t = np.arange(2000) / platform.rates.fast_hz
    x = _f32(np.sin(2 * np.pi * 6.6 * t) + 0.3 * rng.standard_normal(t.size))
    sos = exp.discrete.CfaGa.sos
    y_c = drv.run("REF:CFA_GA", x)
    np.testing.assert_array_equal(y_c, reference_filter(reference_coefficients(sos), x, np.float32))
    ref = scipy.signal.sosfilt(sos, x)
    peak = np.max(np.abs(ref))
    e_ref = np.max(np.abs(y_c - ref)) / peak
    e_df2t = np.max(np.abs(drv.run("F32:CFA_GA", x) - scipy.signal.sosfilt(quantized_design(exp.discrete, "f32").CfaGa.sos, x))) / peak
    # float32 arithmetic: measured e_ref 2.1e-7 of the peak (e_df2t 1.2e-4); 2e-6 is 10x it
    assert e_ref < 2e-6 and e_df2t > 10 * e_ref, (e_ref, e_df2t)


def test_reference_realization_is_the_same_transfer_function(platform):
    """Each realised section has the section's transfer function (python-control / scipy ss2tf)."""
    from dualdob.firmware.realization import section_realization

    dd = discretize_design(platform, platform.design("paper"))
    f = np.linspace(0.0, 2400.0, 97)
    for key in ("Cfa", "CfaGa", "Cfp", "CfpGp", "Ca", "Cv", "Cp"):
        for sec in getattr(dd, key).sos:
            A, B, C, d = section_realization(sec)
            num, den = scipy.signal.ss2tf(A, B[:, None], C[None, :], np.array([[d]]))
            fs = getattr(dd, key).fs_hz
            w = f[f < fs / 2]
            _, h_ss = scipy.signal.freqz(num[0], den, worN=w, fs=fs)
            _, h = scipy.signal.sosfreqz(sec[None, :], worN=w, fs=fs)
            # ss2tf's polynomials of a section round to at most 2.0e-10 of its peak (measured over
            # the seven filters); 2e-9 of the peak is 10x
            np.testing.assert_allclose(h_ss, h, rtol=1e-9, atol=2e-9 * np.max(np.abs(h)), err_msg=key)


# ------------------------------------------------------------------------------- fixed point

def _fixed_input(qf, n: int, seed: int, bits: int) -> np.ndarray:
    """A test signal scaled so no stage output can exceed half of full scale (l1 gains)."""
    from dualdob.firmware import stage_l1_gains

    amp = 0.5 / max(1.0, float(np.max(stage_l1_gains(qf.filter.sos))))
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    x = amp * (0.6 * np.sin(2 * np.pi * t / 97.0) + 0.4 * np.clip(rng.standard_normal(n) / 3, -1, 1))
    return np.round(x * 2.0 ** bits).astype(np.int64)


@needs_gcc
@pytest.mark.parametrize("case", list(CASES))
def test_q31_cmsis_kernel_and_c_mirror(tmp_path, platform, case):
    import cmsisdsp as dsp

    plat, design = CASES[case](platform)
    exp = export_header(plat, design, formats="f32,q31", include_controllers=True, on_inexact="warn")
    drv = Driver(tmp_path, exp.header_text, "DUALDOB", [ef.key for ef in exp.filters], ["q31"], "float")
    for ef in exp.filters:
        q = ef.formats["q31"]
        xi = _fixed_input(q, 2000, 3, 31)
        inst = dsp.arm_biquad_casd_df1_inst_q31()
        dsp.arm_biquad_cascade_df1_init_q31(inst, q.num_stages, q.cmsis.astype(np.int32),
                                            np.zeros(4 * q.num_stages, dtype=np.int32), q.post_shift)
        y_cmsis = np.asarray(dsp.arm_biquad_cascade_df1_q31(inst, xi.astype(np.int32)), dtype=np.int64)
        y_c = drv.run(f"Q31:{ef.key}", xi.astype(float), ints=True).astype(np.int64)
        np.testing.assert_array_equal(y_c, y_cmsis, err_msg=ef.key)  # bit-exact mirror
        ref = scipy.signal.sosfilt(q.filter.sos, xi * 2.0 ** -31)
        err = np.max(np.abs(y_cmsis * 2.0 ** -31 - ref))
        bound = fixed_point_error_bound(q)
        assert err <= bound, (ef.key, err, bound)
        assert err > 0  # the kernel really is fixed point
        assert bound < 1e-4 * max(1.0, float(np.max(np.abs(ref)))) * 2 ** 10


@needs_gcc
def test_q15_cmsis_kernel_and_c_mirror(tmp_path, platform):
    import cmsisdsp as dsp

    p = platform.with_changes(rates=Rates(fast_hz=2000.0, ccd_hz=100.0, ccd_latency_frames=2))
    design = _other_design()
    # q15 holds this Cfa's numerator in 4 bits ({17, 2, -15}): 0.68 of the output peak from float64, so
    # export refuses it by default (test_realisability); here the kernel mirror is under test
    exp = export_header(p, design, formats="f32,q15", include_controllers=False, on_inexact="warn")
    assert any(w.startswith("CFA (q15)") for w in exp.warnings)
    assert "DUALDOB_CFA_CMSIS_Q15" in exp.header_text
    drv = Driver(tmp_path, exp.header_text, "DUALDOB", [ef.key for ef in exp.filters], ["q15"], "float")
    for ef in exp.filters:
        q = ef.formats["q15"]
        c15 = _c_array(exp.header_text, f"DUALDOB_{ef.key}_CMSIS_Q15").reshape(-1, 6)
        assert np.all(c15[:, 1] == 0)
        xi = _fixed_input(q, 1500, 5, 15)
        inst = dsp.arm_biquad_casd_df1_inst_q15()
        dsp.arm_biquad_cascade_df1_init_q15(inst, q.num_stages, c15.ravel().astype(np.int16),
                                            np.zeros(4 * q.num_stages, dtype=np.int16), q.post_shift)
        y_cmsis = np.asarray(dsp.arm_biquad_cascade_df1_q15(inst, xi.astype(np.int16)), dtype=np.int64)
        y_c = drv.run(f"Q15:{ef.key}", xi.astype(float), ints=True).astype(np.int64)
        np.testing.assert_array_equal(y_c, y_cmsis, err_msg=ef.key)
        ref = scipy.signal.sosfilt(q.filter.sos, xi * 2.0 ** -15)
        err = np.max(np.abs(y_cmsis * 2.0 ** -15 - ref))
        assert err <= fixed_point_error_bound(q), ef.key


@pytest.mark.parametrize("case", list(CASES))
def test_f32_cmsis_kernels(platform, case):
    import cmsisdsp as dsp

    plat, design = CASES[case](platform)
    exp = export_header(plat, design, formats="f32", include_controllers=True, on_inexact="warn")
    rng = np.random.default_rng(11)
    for ef in exp.filters:
        q = ef.formats["f32"]
        c = _c_array(exp.header_text, f"DUALDOB_{ef.key}_CMSIS_F32").astype(np.float32)
        x = rng.standard_normal(3000)
        ref = scipy.signal.sosfilt(q.filter.sos, x)
        inst = dsp.arm_biquad_cascade_df2T_instance_f32()
        dsp.arm_biquad_cascade_df2T_init_f32(inst, q.num_stages, c, np.zeros(2 * q.num_stages, dtype=np.float32))
        y2 = np.asarray(dsp.arm_biquad_cascade_df2T_f32(inst, x.astype(np.float32)), dtype=float)
        inst1 = dsp.arm_biquad_casd_df1_inst_f32()
        dsp.arm_biquad_cascade_df1_init_f32(inst1, q.num_stages, c, np.zeros(4 * q.num_stages, dtype=np.float32))
        y1 = np.asarray(dsp.arm_biquad_cascade_df1_f32(inst1, x.astype(np.float32)), dtype=float)
        peak = np.max(np.abs(ref))
        bound = float32_error_bound(q, x)
        for y in (y1, y2):
            err = np.max(np.abs(y - ref))
            assert err <= bound, ef.key
            if q.filter.pole_radius() < 0.9:
                assert err <= 1e-5 * peak, ef.key


# ------------------------------------------------------------------------------- frequency domain

@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("fmt", ["f32", "q31"])
def test_discrete_acc_dob_reproduces_continuous(platform, case, fmt):
    plat, design = CASES[case](platform)
    dd = quantized_design(discretize_design(plat, design), fmt)
    gam = design.Ga_model if design.Ga_model is not None else plat.Ga_model
    fs = plat.rates.fast_hz
    f = np.geomspace(0.1, 0.2 * fs, 400)
    da_c = np.abs(1 - gam.freqresp(2 * np.pi * f) * design.Cfa.freqresp(2 * np.pi * f))
    da_d = np.abs(1 - dd.CfaGa.response(f))
    assert np.max(np.abs(20 * np.log10(da_d / da_c))) <= 0.1
    # and the product really is Cfa x Ga~ (not only its difference from one)
    ratio = dd.CfaGa.response(f[f < 0.02 * fs]) / (gam.freqresp(2 * np.pi * f[f < 0.02 * fs])
                                                   * design.Cfa.freqresp(2 * np.pi * f[f < 0.02 * fs]))
    assert np.max(np.abs(ratio - 1)) < 0.01


def test_integrating_controllers_export(platform):
    p2 = platform.with_changes(Cp=Rational(np.array([19.0, 5.0]), np.array([1.0, 0.0])))
    exp = export_header(p2, p2.design("paper"), formats="f32,q31", include_controllers=True, on_inexact="warn")
    cp = exp.get("CP")
    assert cp.worst_radius["q31"] == 1.0
    c = _c_array(exp.header_text, "DUALDOB_CP_CMSIS_Q31")
    assert c[3] == 2 ** (31 - cp.formats["q31"].post_shift)  # -a1 = 1 exactly
    dd = quantized_design(exp.discrete, "q31")
    assert dd.Cp.sos[0, 4] == -1.0


def test_quantized_design_equals_header(paper_export):
    h = paper_export.header_text
    q31 = quantized_design(paper_export.discrete, "q31")
    f32 = quantized_design(paper_export.discrete, "f32")
    for key, attr in KEYS.items():
        s = int(_macro(h, f"DUALDOB_{key}_POSTSHIFT_Q31"))
        c = _c_array(h, f"DUALDOB_{key}_CMSIS_Q31").reshape(-1, 5) * 2.0 ** (s - 31)
        sos = getattr(q31, attr).sos
        np.testing.assert_array_equal(c, np.column_stack([sos[:, :3], -sos[:, 4:]]))
        c = _c_array(h, f"DUALDOB_{key}_CMSIS_F32").reshape(-1, 5).astype(np.float32).astype(float)
        sos = getattr(f32, attr).sos
        np.testing.assert_array_equal(c, np.column_stack([sos[:, :3], -sos[:, 4:]]))


def test_json_target_matches_header(platform, paper_export):
    doc = export_json(platform, platform.design("paper"), formats="f32,q31", include_controllers=True, on_inexact="warn")
    json.dumps(doc, allow_nan=False)
    assert doc["schema"] == "dualdob.firmware" and doc["version"] == 1
    for ef in paper_export.filters:
        j = doc["filters"][ef.key]
        np.testing.assert_array_equal(np.array(j["sos"]), ef.filter.sos)
        assert j["formats"]["q31"]["cmsis"] == [int(v) for v in ef.formats["q31"].cmsis]
        assert j["formats"]["q31"]["post_shift"] == ef.formats["q31"].post_shift
        assert j["num_stages"] == ef.num_stages
        np.testing.assert_array_equal(np.array(j["reference"]["coefs"]), reference_coefficients(ef.filter.sos).ravel())
    assert doc["filters"]["CFP_GP"]["delay_samples"] == 2


# ------------------------------------------------------------------------------- checks

def test_quantized_design_values(platform):
    dd = discretize_design(platform, platform.design("paper"))
    q32 = quantized_design(dd, "f32")
    assert np.all(q32.CfaGa.sos.astype(np.float32).astype(float) == q32.CfaGa.sos)
    assert not np.all(q32.CfaGa.sos == dd.CfaGa.sos)
    q31 = quantized_design(dd, "q31")
    for k in ("Cfa", "CfaGa", "Cp", "Cv"):
        qf = quantize_filter(getattr(dd, k), "q31")
        scaled = np.asarray(getattr(q31, k).sos)[:, [0, 1, 2, 4, 5]] * 2.0 ** (31 - qf.post_shift)
        np.testing.assert_array_equal(scaled, np.round(scaled))
    assert quantize_filter(dd.Cv, "q31").post_shift == 8  # b0 = 200 needs 2^8
    assert q31.CfpGp.delay_samples == dd.CfpGp.delay_samples
    np.testing.assert_array_equal(quantized_design(dd, "f64").Cfa.sos, dd.Cfa.sos)
    # q15 cannot hold the 6.6 Hz plant pole of Ga~ at 5 kHz robustly
    with pytest.raises(SectionStabilityError, match="too close to the unit circle for q15"):
        quantized_design(dd, "q15")
    ok = quantized_design(dd, "q15", only=("Cfa", "Cfp", "CfpGp"))
    assert ok.CfaGa is dd.CfaGa
    with pytest.raises(UnsupportedFormatError):
        quantized_design(dd, "q7")


def test_pole_checks():
    unstable = DiscreteFilter("bad", np.array([[1.0, 0.0, 0.0, 1.0, -1.0, 0.0]]), 100.0, "test")
    with pytest.raises(SectionStabilityError, match="unstable"):
        check_poles(quantize_filter(unstable, "f32"), unstable)
    r = 1 - 2e-5  # real pole 2e-5 inside the circle: fine in q31 and f32, not in q15
    near = DiscreteFilter("near", np.array([[1e-5, 0.0, 0.0, 1.0, -r, 0.0]]), 100.0, "test")
    assert check_poles(quantize_filter(near, "q31"), near) < 1
    assert check_poles(quantize_filter(near, "f32"), near) < 1
    with pytest.raises(SectionStabilityError, match="q15"):
        check_poles(quantize_filter(near, "q15"), near)
    # a controller's integrator (pole exactly at z = 1) is allowed and kept exact
    integ = DiscreteFilter("Cp", np.array([[19.025, -18.975, 0.0, 1.0, -1.0, 0.0]]), 100.0, "test")
    for fmt in ("f32", "q31", "q15"):
        qi = quantize_filter(integ, fmt)
        assert check_poles(qi, integ, allow_integrator=True) == 1.0
        assert 1.0 + qi.filter.sos[0, 4] + qi.filter.sos[0, 5] == 0.0
    big = DiscreteFilter("big", np.array([[4e4, 0.0, 0.0, 1.0, -0.5, 0.0]]), 100.0, "test")
    assert quantize_filter(big, "q31").post_shift == 16
    with pytest.raises(CoefficientOverflowError, match="q15"):
        quantize_filter(big, "q15")
    assert issubclass(CoefficientOverflowError, DualdobInputError)


# ------------------------------------------------------------------------------- CLI / bad input

def _design_json(path: Path, cfa_num=(6.3, 18000.0), models=None) -> Path:
    doc = {"schema": "dualdob.design", "version": 1, "name": "t",
           "Cfa": {"num": list(cfa_num), "den": [1.0, 600.0, 63165.0]},
           "Cfp": {"num": [0.6, 0.0], "den": [0.0193, 1.0]}}
    if models is not None:
        doc["models"] = models
    path.write_text(json.dumps(doc))
    return path


def test_design_models_are_used(tmp_path, platform):
    """design.json's models (Ga~, Gp~, delay) are what the observer filters are built on."""
    from dualdob.designfile import load_design

    ga = {"num": [3.0, 0.0, 0.0], "den": [0.0004, 1.0, 25.0, 1800.0]}
    gp = {"num": [1.0], "den": [2e-6, 0.004, 1.0, 0.0]}
    d = load_design(_design_json(tmp_path / "m.json", models={"Ga": ga, "Gp": gp, "delay_s": 0.035}))
    exp = export_header(platform, d, formats="f32")
    assert "DUALDOB_CFP_GP_DELAY_FRAMES 3" in exp.header_text  # (0.035 s * 100 Hz - 0.5 half frame)
    f = np.geomspace(0.5, 200.0, 50)  # Tustin warping grows as (w T)^2 above
    gam = Rational(np.array(ga["num"]), np.array(ga["den"]))
    want = gam.freqresp(2 * np.pi * f) * d.Cfa.freqresp(2 * np.pi * f)
    got = exp.get("CFA_GA").filter.response(f)
    assert np.max(np.abs(got / want - 1)) < 0.05
    ref = export_header(platform, platform.design("paper"), formats="f32").get("CFA_GA").filter.response(f)
    assert np.max(np.abs(got / ref - 1)) > 0.1  # really a different model


@needs_gcc
@pytest.mark.parametrize("delay_s,frames", [(0.005, 0), (0.015, 1), (0.035, 3)])
def test_pos_dob_step_for_other_model_delays(tmp_path, platform, delay_s, frames):
    from dualdob.designfile import load_design

    d = load_design(_design_json(tmp_path / "d.json", models={"delay_s": delay_s}))
    exp = export_header(platform, d, formats="f32")
    assert f"DUALDOB_CFP_GP_DELAY_FRAMES {frames}" in exp.header_text
    assert ("float DUALDOB_CFP_GP_ADV_CMSIS_F32[" in exp.header_text) == (frames == 0)
    assert ("DUALDOB_CFP_GP_ADV_REF[" in exp.header_text) == (frames == 0)
    q = exp.discrete
    rng = np.random.default_rng(frames)
    th, v = _f32(rng.standard_normal(300) * 1e-3), _f32(rng.standard_normal(300))
    want = q.Cfp.lfilter(th) - q.CfpGp.lfilter(v)
    for real, tol in (("double", 1e-10), ("float", 1e-5)):
        drv = Driver(tmp_path, exp.header_text, "DUALDOB", [], [], real)
        got = drv.run("pos", th, np.r_[0.0, v[:-1]])
        assert np.max(np.abs(got - want)) <= tol * np.max(np.abs(want)), real


def test_uncancelled_integrator_in_observer_is_an_error(tmp_path):
    _design_json(tmp_path / "d.json", models={"Gp": {"num": [1.0], "den": [0.003, 1.0, 0.0, 0.0]}})
    r = _run(["d.json", "-o", "out.h"], tmp_path)
    assert r.returncode == 2 and "unstable" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "out.h").exists()


def _run(args, cwd):
    import sys

    return subprocess.run([sys.executable, "-m", "dualdob", "export", *args], cwd=cwd, capture_output=True, text=True)


def _run_here(args, cwd):
    # in this process: the files and the command's own lines are the subject, not the process's
    # start-up. A fresh process (``_run``) is kept where only one shows what a user sees: the
    # warning lines of the whole export path, imports included
    # (test_cli_prints_each_export_warning_once), and a refusal on the real entry point
    # (test_uncancelled_integrator_in_observer_is_an_error)
    return run_cli_inprocess("export", *args, cwd=cwd)


def test_cli_writes_header_and_json(tmp_path):
    d = _design_json(tmp_path / "design.json")
    r = _run_here(["--target", "c", "-o", "out.h"], tmp_path)  # ./design.json by default
    assert r.returncode == 0, r.stderr
    assert "design 't'" in r.stdout and "DUALDOB_CFA_GA_CMSIS_Q31" in (tmp_path / "out.h").read_text()
    r = _run_here([str(d), "--target", "json", "-o", "out.json", "--controllers"], tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "out.json").read_text())
    assert set(doc["filters"]) == set(KEYS)
    r = _run_here(["--paper", "--prefix", "MIRROR"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "MIRROR_CFA_SOS" in (tmp_path / "dualdob_coeffs.h").read_text()
    assert "mirror_acc_dob_step" in (tmp_path / "dualdob_coeffs.h").read_text()


def test_realisation_above_its_bound_warns_once_and_is_recorded(platform):
    """The paper design's CFA_GA holds the plant model's 0.9971 pole pair: its CMSIS f32 direct
    forms (and q31) land between the bound (1e-4 of the output peak) and the refusal bound (1e-3).
    With the CMSIS f32 target each f32 realisation there is one DualdobWarning; the q31 array
    (not the target) is left out, one warning naming it. The export records them (none reaches
    its caller) and the JSON carries the same lines."""
    design = platform.design("paper")
    dd = discretize_design(platform, design)
    tgt = TARGETS["cmsis-f32"]
    above = []   # (filter, realisation) above the bound, measured here on their own
    for key, attr in DOB_FILTERS:
        for r in _realisations(("f32", "q31"), tgt):
            err = measure_filter(key, getattr(dd, attr), r).error
            assert err <= REFUSE_FACTOR * BOUNDS[r], (key, r, err)
            if BOUNDS[r] < err:
                above.append((key, r))
    assert ("CFA_GA", "f32-df2T") in above and ("CFA_GA", "q31") in above
    with warnings.catch_warnings():
        warnings.simplefilter("error", DualdobWarning)   # a warning escaping the export fails here
        exp = export_header(platform, design, formats="f32,q31", target="cmsis-f32")
        doc = export_json(platform, design, formats="f32,q31", target="cmsis-f32")
    raised = []
    for ef in exp.filters:
        want = [r for k, r in above if k == ef.key]
        gone = tuple(r for r in want if r not in tgt.realisations)
        if want:
            with pytest.warns(DualdobWarning) as rec:
                assert judge_realisations(ef, target="cmsis-f32") == gone
            got = [str(w.message) for w in rec]
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("error", DualdobWarning)
                assert judge_realisations(ef, target="cmsis-f32") == ()
            got = []
        assert len(got) == len(want), got
        for m, r in zip(got, want):   # exactly one per realisation above its bound, naming it and its figure
            fig = f"{ef.measured[r].error:.2g} of the output peak"
            if r in tgt.realisations:
                assert m.startswith(f"{ef.key} ({r}) differs from float64 by {fig}"), m
            else:
                assert m.startswith(f"{ef.key}_CMSIS_{r.upper()} left out: {r} differs from float64 by {fig}"), m
        raised += got
    assert list(exp.warnings) == raised == doc["warnings"]
    assert exp.omitted == {"CFA_GA": ("q31",)} and doc["omitted"] == {"CFA_GA": ["q31"]}
    assert "#define DUALDOB_CFA_GA_CMSIS_Q31_OMITTED 1" in exp.header_text
    assert "DUALDOB_CFA_GA_CMSIS_Q31[" not in exp.header_text and "DUALDOB_CFA_CMSIS_Q31[" in exp.header_text
    assert doc["filters"]["CFA_GA"]["formats"]["q31"]["cmsis"] is None


def test_cli_prints_each_export_warning_once(tmp_path, platform):
    """``dualdob export`` shows each warning once on stderr (its own line format, not Python's
    warning display as well) and the JSON file records the same lines."""
    exp = export_header(platform, platform.design("paper"), formats="f32,q31")
    assert len(exp.warnings) >= 1
    for target in ("c", "json"):
        r = _run(["--paper", "--target", target, "-o", f"out.{target}"], tmp_path)
        assert r.returncode == 0, r.stderr
        assert r.stderr.splitlines() == [f"dualdob: warning: {w}" for w in exp.warnings], r.stderr
    assert json.loads((tmp_path / "out.json").read_text())["warnings"] == list(exp.warnings)


@pytest.mark.parametrize("args,needle", [
    (["missing.json"], "not found"),
    (["bad.json"], "not valid JSON"),
    (["--paper", "--format", "f16"], "unsupported format"),
    (["--paper", "--prefix", "2fast"], "not a C identifier"),
    (["--paper", "--prefix", "my-prefix"], "not a C identifier"),
    (["--paper", "--firmware-format", "q15"], "CFA_GA = Cfa Ga~ holds Ga~'s pole pair at 6.6 Hz, pole radius 0.997101"),
    (["--paper", "--firmware-format", "q16"], "Invalid value for '--firmware-format'"),
    # Cfa x 1e8: the closed-loop check (verify's) refuses it before the quantiser would find
    # its q15 overflow (that refusal is tested on the quantiser itself above)
    (["huge.json", "--format", "f32,q15"], "unstable acc_dob loop"),
])
def test_cli_bad_input(tmp_path, args, needle):
    (tmp_path / "bad.json").write_text('{"schema": "dualdob.design", "version": 1, "Cfa": ')
    _design_json(tmp_path / "huge.json", cfa_num=(6.3e8, 1.8e12))
    r = _run_here([*args, "-o", "out.h"], tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "out.h").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.h")]


def test_an_array_that_overflows_is_left_out(tmp_path, platform):
    """A q15 array that cannot hold a coefficient is not the target's: left out and named, the
    header written without it. (Cfa x 1e8 gives an unstable loop, which the CLI's closed-loop
    check refuses first, so the exporter is called directly.)"""
    from dualdob.designfile import load_design
    from dualdob.firmware.export import export_header

    design = load_design(_design_json(tmp_path / "huge.json", cfa_num=(6.3e8, 1.8e12)))
    exp = export_header(platform, design, formats=("f32", "q15"))
    assert any("CFA_CMSIS_Q15 left out: Cfa: coefficient 76388.3 (stage 0) overflows q15" in w for w in exp.warnings)
    assert "q15" in exp.omitted["CFA"]
    h = exp.header_text
    assert "#define DUALDOB_CFA_CMSIS_Q15_OMITTED 1" in h and "DUALDOB_CFA_CMSIS_Q15[" not in h


def test_zoh_sections_keep_the_relative_degree(platform):
    """ZOH(Gp~) as sections equals scipy's cont2discrete transfer function sample by sample
    (zpk2sos alone would advance it by one sample), and CfpGp = Tustin(Cfp) x ZOH(Gp~) x z^-D."""
    from dualdob.discretize import discretize_zoh

    g = platform.Gp_model
    fs = platform.rates.ccd_hz
    num, den, _ = scipy.signal.cont2discrete((g.num, g.den), 1 / fs, method="zoh")
    x = np.zeros(50)
    x[0] = 1.0
    # measured 3.4e-14 relative (2.3e-16 absolute); rtol 1e-9 / atol 1e-15 are far above round-off
    np.testing.assert_allclose(discretize_zoh(g, fs).lfilter(x), scipy.signal.lfilter(np.squeeze(num), den, x),
                               rtol=1e-9, atol=1e-15)
    dd = discretize_design(platform, platform.design("paper"))
    assert dd.CfpGp.lfilter(x)[: dd.CfpGp.delay_samples + 1].tolist() == [0.0] * (dd.CfpGp.delay_samples + 1)
    f = np.geomspace(0.1, 45.0, 60)
    want = dd.Cfp.response(f) * discretize_zoh(g, fs).response(f) * np.exp(-2j * np.pi * f / fs * dd.CfpGp.delay_samples)
    # measured 2.0e-14 relative; 1e-9 is far above round-off, far below a missing sample of delay
    np.testing.assert_allclose(dd.CfpGp.response(f), want, rtol=1e-9)


# ------------------------------------------------------------------------------- verify --discrete

def _verify_cli(args, capsys):
    from dualdob.cli.main import main

    code = 0
    try:
        main(["verify", *args])
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_verify_discrete_runs_the_exported_coefficients(capsys, platform):
    """`dualdob verify --paper --discrete --format f32|q31` runs end to end with the coefficients
    exactly as exported; its Table-1 numbers agree with the f64 run (f32 = CMSIS arrays within
    0.5 %, measured <= 0.1 %, the f32 rounding of CFA_GA near its 6.6 Hz poles; ref32 = the C
    reference in float within 1e-5, measured 1e-7; q31 within 1e-4, measured 1e-5) but are not
    identical (the quantised filters really ran)."""
    common = ["--paper", "--discrete", "--freqs", "3,10", "--duration", "1", "--quiet", "--json"]
    res = {}
    for fmt in ("f64", "cmsis-f32", "delta-f32", "q31", "cmsis-f64"):
        code, out, err = _verify_cli([*common, "--format", fmt], capsys)
        assert code == 0, err
        res[fmt] = json.loads(out)
        assert res[fmt]["settings"]["format"] == fmt
    for fmt, tol in (("cmsis-f32", 5e-3), ("delta-f32", 1e-5), ("q31", 1e-4)):
        diffs = []
        for r0, r1 in zip(res["f64"]["rows"], res[fmt]["rows"]):
            assert r1["rms"]["no_dob"] == r0["rms"]["no_dob"]  # no DOB filters: identical
            for k in ("acc_dob", "dual_dob"):
                diffs.append(abs(r1["rms"][k] / r0["rms"][k] - 1))
        assert max(diffs) <= tol, (fmt, diffs)
        assert max(diffs) > 0, fmt
    assert res["cmsis-f64"]["rows"] == res["f64"]["rows"]   # the CMSIS f64 arrays are the f64 sections
    # the simulated filters are the exported ones
    dd = quantized_design(discretize_design(platform, platform.design("paper")), "q31")
    exp = export_header(platform, platform.design("paper"), formats="q31", on_inexact="warn")
    c = _c_array(exp.header_text, "DUALDOB_CFA_GA_CMSIS_Q31").reshape(-1, 5) * 2.0 ** (
        int(_macro(exp.header_text, "DUALDOB_CFA_GA_POSTSHIFT_Q31")) - 31)
    np.testing.assert_array_equal(c, np.column_stack([dd.CfaGa.sos[:, :3], -dd.CfaGa.sos[:, 4:]]))


def test_verify_discrete_refuses_a_filter_quantised_past_stability(capsys):
    code, out, err = _verify_cli(["--paper", "--discrete", "--format", "q15", "--freqs", "3", "--duration", "0.1",
                                  "--quiet"], capsys)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    # the first filter checked that q15 cannot hold: Cv (leaky integrator, post-shift 8); CfaGa fails too
    assert len(lines) == 1 and "too close to the unit circle for q15" in lines[0] and "Cv" in lines[0]


@needs_gcc
def test_c_dob_steps_reproduce_the_simulated_firmware(tmp_path, platform):
    """The header's DOB steps, fed the sensor readings of a closed-loop simulation (the one
    behind `dualdob verify --discrete`), return the commands the simulation applied: same
    timing (u[k] solved through CFA_GA's feedthrough, v[k-1] and the D~ ring for CFP_GP)."""
    from dualdob.sim.disturbance import SineDisturbance
    from dualdob.sim.loop import simulate

    design = platform.design("paper")
    res = simulate(platform, design, structure="dual_dob", duration_s=0.3,
                   disturbance=SineDisturbance(1e-3, 3.0), noise=True, seed=4)
    dd = discretize_design(platform, design)
    R = platform.rates.ratio
    ra = scipy.signal.sosfilt(dd.Cv.sos, res.v - res.w_m)
    ca = scipy.signal.sosfilt(dd.Ca.sos, ra - res.a_m)
    th_m, v_frames = np.asarray(res.th_m), res.v[::R][: len(res.th_m)]
    cp = scipy.signal.sosfilt(dd.Cp.sos, -th_m)
    exp = export_header(platform, design, formats="f32")
    for real, tol in (("double", 1e-9), ("float", 1e-5)):
        drv = Driver(tmp_path, exp.header_text, "DUALDOB", [], [], real)
        u = drv.run("acc", ca, res.a_m)
        assert np.max(np.abs(u - res.u)) <= tol * np.max(np.abs(res.u)), real
        dp = drv.run("pos", th_m, np.r_[0.0, v_frames[:-1]])
        assert np.max(np.abs(cp - dp - v_frames)) <= tol * np.max(np.abs(v_frames)), real
