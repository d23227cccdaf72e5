"""``--firmware-format ref32`` / ``dualdob export --format ref32``: the header's delta-form ``_REF``
realisation in float32 as the firmware target.

A design tuned for it (notch box from the band only) is refused by the default CMSIS f32 export
(the direct forms cannot hold its low notch) and written by ``--format ref32``, which leaves the
failing CMSIS f32 arrays out (a ``_CMSIS_F32_OMITTED`` macro and a comment instead) and keeps the
SOS and ``_REF`` arrays with the C reference. The header compiles with gcc (-Werror), and the float
build's acceleration DOB and ``_REF`` filters are checked against scipy's sosfilt of the f64
sections.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
import scipy.signal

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
    run = tune_compensators(platform, TuneSpec(firmware_format="ref32"), options=RunOptions(starts=2))
    return run


def test_ref32_tune_checks_ref_only_and_band_box(platform, ref32_design):
    """The tuner's goal measures the _REF float32 realisation only; the notch box starts at the
    band's lower edge, so the notch goes below the f32 limit (8.1 Hz at 5 kHz) and the CMSIS f32
    export of the same design is refused."""
    r = ref32_design.result
    assert ref32_design.ctx.bounds["f_fa_hz"][0] == pytest.approx(1.0)
    rep = check_realisable(platform, r.design, "ref32")
    assert rep.ok and {c.realisation for c in rep.checks} == {"ref32"}
    assert all(c.error <= 2e-6 for c in rep.checks), [c.error for c in rep.checks]
    assert not check_realisable(platform, r.design, "f32").ok
    with pytest.raises(InexactRealisationError):
        export_header(platform, r.design, formats="f32")


@pytest.mark.skipif(GCC is None, reason="gcc not installed")
def test_ref32_export_compiles_and_runs(tmp_path, platform, ref32_design):
    design = ref32_design.result.design
    exp = export_header(platform, design, formats="ref32")
    h = exp.header_text
    assert exp.target == "ref32" and "CFA" in exp.omitted
    for key in exp.omitted:
        assert f"static const float DUALDOB_{key}_CMSIS_F32[" not in h
        assert f"#define DUALDOB_{key}_CMSIS_F32_OMITTED 1" in h
        assert any(w.startswith(f"{key}_CMSIS_F32 left out") for w in exp.warnings)
    for ef in exp.filters:   # what is kept: SOS, _REF everywhere; CMSIS f32 where it passes
        assert f"DUALDOB_{ef.key}_SOS[" in h and f"DUALDOB_{ef.key}_REF[" in h
        if ef.key not in exp.omitted:
            assert f"static const float DUALDOB_{ef.key}_CMSIS_F32[" in h
            assert not any(c.refused for r, c in ef.measured.items() if r.startswith("f32"))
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


def test_ref32_export_keeps_cmsis_when_it_passes(platform):
    """The paper design's CMSIS f32 arrays pass: --format ref32 then leaves nothing out."""
    exp = export_header(platform, platform.design("paper"), formats="ref32")
    assert exp.omitted == () and "static const float DUALDOB_CFA_CMSIS_F32[" in exp.header_text


def test_ref32_export_cli(tmp_path, cli):
    d = tmp_path / "d.json"
    r = cli("tune", "--band", "1-20Hz", "--model", "platform", "--firmware-format", "ref32", "--starts", "2",
            "-o", str(d))
    assert r.returncode == 0, r.stderr
    assert "firmware ref32: passes export's check" in r.stdout and "notch box 1-" in r.stdout
    bad = cli("export", str(d), "-o", str(tmp_path / "f32.h"), "--format", "f32")
    assert bad.returncode == 2 and not (tmp_path / "f32.h").exists()
    ok = cli("export", str(d), "-o", str(tmp_path / "ref.h"), "--format", "ref32")
    assert ok.returncode == 0, ok.stderr
    assert "CFA_CMSIS_F32 left out" in ok.stderr and "CMSIS f32 array left out" in ok.stdout
    assert "DUALDOB_CFA_CMSIS_F32_OMITTED" in (tmp_path / "ref.h").read_text()
