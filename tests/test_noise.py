"""The predicted white-noise line-of-sight RMS against the noise-only multi-rate simulation."""

from __future__ import annotations

import numpy as np
import pytest

from dualdob.loops.noise import SOURCES, noise_budget
from dualdob.platform import Rates, SensorNoise
from dualdob.sim import simulate

ZERO = dict(accel_noise_density=0.0, accel_bias_instability=0.0, gyro_arw=0.0, gyro_bias_instability=0.0,
            ccd_noise_rms=0.0)
FIELD = {"accel white": "accel_noise_density", "gyro white": "gyro_arw", "ccd": "ccd_noise_rms"}


def _simulated_rms(p, design, seeds=4, record_s=10.0) -> float:
    """RMS of th over the last ``record_s`` of a run of ``2 record_s`` (as ``dualdob verify``), pooled over seeds."""
    st = "no_dob" if design is None else "dual_dob"
    ms = []
    for seed in range(seeds):
        r = simulate(p, design, structure=st, duration_s=2 * record_s, noise=True, seed=seed)
        th = r.th[r.t >= record_s]
        ms.append(np.mean(th ** 2))
    return float(np.sqrt(np.mean(ms)))


@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize("which", ["three loops", "paper", "other rates"])
def test_noise_budget_matches_simulation(platform, source, which):
    p = platform
    design = p.design("paper")
    if which == "three loops":
        design = None
    elif which == "other rates":
        p = p.with_changes(rates=Rates(fast_hz=4000.0, ccd_hz=200.0, ccd_latency_frames=1))
    nz = p.noise
    p = p.with_changes(noise=SensorNoise(**{**ZERO, FIELD[source]: getattr(nz, FIELD[source])}))
    pred = noise_budget(p, design)
    sim = _simulated_rms(p, design)
    assert pred.by_source_rad[source] == pytest.approx(pred.rms_rad)
    # 4 seeds of 10 s: a few per cent of sampling error; the three loops' gyro term is the
    # documented exception (its slow wander below 1/T_record, see dualdob/loops/noise.py)
    tol = 0.15 if (which == "three loops" and source == "gyro white") else 0.06
    assert sim == pytest.approx(pred.rms_rad, rel=tol), (source, which, sim, pred.rms_rad)


def test_noise_budget_sums_sources_and_refuses_bad_record(platform):
    nb = noise_budget(platform, platform.design("paper"))
    assert set(nb.by_source_rad) == set(SOURCES)
    assert nb.rms_rad == pytest.approx(np.sqrt(sum(v ** 2 for v in nb.by_source_rad.values())))
    with pytest.raises(ValueError):
        noise_budget(platform, None, record_s=0.0)
