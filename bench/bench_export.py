"""Benchmark of the firmware export: time to export, and the arithmetic errors of the
exported filters (float32 and q31 CMSIS kernels vs scipy sosfilt of the same sections)
against the derived bounds, and the plain-C reference realisation in float32 (its Python model,
bit-identical to the compiled C: tests/test_export.py) vs sosfilt of the f64 sections.
Run: .venv/bin/python bench/bench_export.py"""

from __future__ import annotations

import time

import numpy as np
import scipy.signal

from dualdob.firmware import export_header, fixed_point_error_bound, float32_error_bound, stage_l1_gains
from dualdob.firmware.realization import reference_coefficients, reference_error_bound, reference_filter
from dualdob.platform import load_platform


def main() -> None:
    import cmsisdsp as dsp

    p = load_platform()
    d = p.design("paper")
    t0 = time.perf_counter()
    n_rep = 5
    for _ in range(n_rep):
        exp = export_header(p, d, formats="f32,q31", include_controllers=True)
    dt = (time.perf_counter() - t0) / n_rep
    print(f"export_header(paper, f32+q31, controllers): {dt * 1e3:.1f} ms per call, header {len(exp.header_text)} chars")
    rng = np.random.default_rng(1)
    n = 50_000
    print(f"{'filter':8s} {'f32 err/peak':>13s} {'f32 bound/peak':>15s} {'ref err/peak':>13s} {'ref bound/peak':>15s} "
          f"{'q31 err':>10s} {'q31 bound':>10s}")
    for ef in exp.filters:
        q32, q31 = ef.formats["f32"], ef.formats["q31"]
        x = rng.standard_normal(n).astype(np.float32).astype(float)
        ref = scipy.signal.sosfilt(q32.filter.sos, x)
        inst = dsp.arm_biquad_cascade_df2T_instance_f32()
        dsp.arm_biquad_cascade_df2T_init_f32(inst, q32.num_stages, q32.cmsis.astype(np.float32),
                                             np.zeros(2 * q32.num_stages, dtype=np.float32))
        y = np.asarray(dsp.arm_biquad_cascade_df2T_f32(inst, x.astype(np.float32)), float)
        pk = np.max(np.abs(ref))
        e32, b32 = np.max(np.abs(y - ref)) / pk, float32_error_bound(q32, x) / pk
        amp = 0.5 / max(1.0, float(np.max(stage_l1_gains(q31.filter.sos))))
        xi = np.round(amp * np.clip(x / 4, -1, 1) * 2.0 ** 31).astype(np.int32)
        inst = dsp.arm_biquad_casd_df1_inst_q31()
        dsp.arm_biquad_cascade_df1_init_q31(inst, q31.num_stages, q31.cmsis.astype(np.int32),
                                            np.zeros(4 * q31.num_stages, dtype=np.int32), q31.post_shift)
        yq = np.asarray(dsp.arm_biquad_cascade_df1_q31(inst, xi), float) * 2.0 ** -31
        eq = np.max(np.abs(yq - scipy.signal.sosfilt(q31.filter.sos, xi * 2.0 ** -31)))
        ref64 = scipy.signal.sosfilt(ef.filter.sos, x)
        pk64 = np.max(np.abs(ref64))
        t0 = time.perf_counter()
        yr = reference_filter(reference_coefficients(ef.filter.sos), x, np.float32)
        er, br = np.max(np.abs(yr - ref64)) / pk64, reference_error_bound(ef.filter.sos, x) / pk64
        print(f"{ef.key:8s} {e32:13.2e} {b32:15.2e} {er:13.2e} {br:15.2e} {eq:10.2e} {fixed_point_error_bound(q31):10.2e}")


if __name__ == "__main__":
    main()
