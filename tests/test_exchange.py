"""The exchange loop (dualdob.tuning.exchange): the pointwise bounds held between the tuning grid's points.

Oracles: the dense check itself (20 000 points) before and after the loop, and, independent of
the goal machinery, the exact loop algebra (``loop_response``) on a different grid of 50 000
points and a golden-section maximisation (scipy ``minimize_scalar``, bounded) of the row near
its peak.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from dualdob.loops.algebra import LoopBlocks, hz_to_rad, loop_response
from dualdob.platform import load_platform
from dualdob.psdfile import example_psd_path, read_psd
from dualdob.tuning import RunOptions, TuneSpec, tune_compensators
from dualdob.tuning import optimize as optimize_mod
from dualdob.tuning.exchange import _local_maxima, hold_between_points, violations
from dualdob.tuning.problem import DENSE_TOLERANCE, dense_check
from dualdob.tuning.runoptions import Stages

TOL = DENSE_TOLERANCE
#: Between the 20 000-point grid's points a smooth row rises above its largest grid value by at
#: most g'' h^2 / 8 (h = 5.4e-4 relative spacing): below 1e-6 for the rows here. The oracle grid
#: and the golden section may therefore see at most that much more than the dense check.
BETWEEN = 1e-5


def _cases():
    psd = read_psd(str(example_psd_path()))
    return {
        # the default tune of the reference platform (no row beyond the tolerance before the loop)
        "reference": TuneSpec(),
        # the reference in the paper family: in-band excess 0.5016 dB (limit 0.5) between the points before
        "reference, paper family": TuneSpec(family="paper"),
        # the jitter objective on the CMSIS f32 target: |1 - Ga~ Cfa| 1.03 (limit 1) at 6.57 Hz before
        "jitter, cmsis-f32": TuneSpec(objective="jitter", disturbance_psd=psd, firmware_format="cmsis-f32"),
    }


@pytest.fixture(scope="module")
def exchange_runs(platform, default_tune):
    # "reference" is the default tune with these options: the session's (tests/conftest.py)
    assert default_tune.ctx.spec == _cases()["reference"]
    return platform, {k: default_tune if k == "reference" else tune_compensators(platform, s, options=RunOptions(starts=4))
                      for k, s in _cases().items()}


def _rows_on(platform, design, spec, f):
    """Excess of the in-band excess, |1 - Ga~ Cfa| where attainable, the peak and the out-of-band
    rows at frequencies ``f`` [Hz], straight from the loop algebra (units of DENSE_TOLERANCE)."""
    b = LoopBlocks.from_platform(platform, design)
    r = loop_response(b, hz_to_rad(f))
    lo, hi = spec.band_hz
    inb = (f >= lo) & (f <= hi)
    rej = 20 * np.log10(np.abs(r.Edual / r.E0))
    att = (b.Ga_model(1j * hz_to_rad(f)).real >= 0) & (f <= hi)
    out = {"inband_excess": np.where(inb, rej - spec.max_inband_excess_db, -np.inf),
           "out_band_tol": np.where(~inb, rej - spec.out_band_tol_db, -np.inf),
           "peak": 20 * np.log10(np.abs(r.Edual)) - spec.peak_db,
           "acc_dob_attainable": np.where(att, (np.abs(r.Da) - spec.acc_dob_limit) / spec.acc_dob_limit, -np.inf)}
    return out


def test_loop_converges(exchange_runs):
    """Every case ends within the tolerance on the dense grid; the two that exceeded it before do."""
    p, runs = exchange_runs
    for name, run in runs.items():
        rec, r = run.result.exchange, run.result
        assert rec.converged and rec.after.excess <= TOL, (name, rec.after)
        assert not r.forced
        dc = dense_check(run.ctx, r.theta, r.x, r.y)     # the oracle of the loop's own stop
        assert dc["exceeded"] == [], (name, dc["exceeded"])
        if name != "reference":
            assert rec.before.excess > TOL, (name, rec.before)   # a real violation before the loop
            assert rec.rounds >= 1 and rec.points_hz
            # and the one before is the dense check of the point the loop started from: beyond its limit
            assert rec.history[0] == pytest.approx(rec.before.excess)
        else:
            assert rec.rounds == 0 and rec.before.excess <= TOL
        assert rec.rounds <= rec.round_limit
        # every exchange point is a grid point of the returned design's context
        assert np.allclose(np.sort(run.ctx.exchange_hz), rec.points_hz)


def test_independent_oracle_between_points(exchange_runs):
    """The loop algebra on 50 000 points (another grid) and a golden section at each row's peak
    find no row beyond the tolerance (plus what a smooth row can rise between dense points)."""
    p, runs = exchange_runs
    f = np.geomspace(0.05, 0.999 * p.rates.nyquist_hz, 50000)
    for name, run in runs.items():
        spec, d = run.ctx.spec, run.result.design
        rows = _rows_on(p, d, spec, f)
        for k, e in rows.items():
            i = int(np.argmax(e))
            assert e[i] <= TOL + BETWEEN, (name, k, e[i], f[i])
            if not np.isfinite(e[i]):
                continue
            # golden section (bounded Brent) between the oracle grid's neighbours of the peak
            a, b = f[max(i - 1, 0)], f[min(i + 1, f.size - 1)]
            # (outside the row's region the row is absent: -1, well within, keeps Brent's arithmetic finite)
            res = minimize_scalar(lambda lf: -max(_rows_on(p, d, spec, np.array([np.exp(lf)]))[k][0], -1.0),
                                  bounds=(np.log(a), np.log(b)), method="bounded", options={"xatol": 1e-10})
            assert -res.fun <= TOL + BETWEEN, (name, k, -res.fun, np.exp(res.x))


def test_jitter_case_violated_before_on_the_oracle():
    """The jitter case's design without the loop (0 rounds, forced) exceeds |1 - Ga~ Cfa| <= 1 by
    more than the tolerance on the independent 50 000-point oracle; with it, it does not."""
    p = load_platform()
    spec = _cases()["jitter, cmsis-f32"]
    run0 = tune_compensators(p, spec, options=RunOptions(starts=4, force=True, stages=Stages(exchange_rounds=0)))
    assert run0.result.forced and run0.result.exchange.rounds == 0
    f = np.geomspace(0.05, 0.999 * p.rates.nyquist_hz, 50000)
    e0 = _rows_on(p, run0.result.design, spec, f)["acc_dob_attainable"]
    assert float(np.max(e0)) > 10 * TOL and run0.result.exchange.before.excess > 10 * TOL
    # the row peaks at the edge of its region (Re Ga~ = 0), where it is steep: a grid reaches the
    # edge only to within its spacing, so the 50 000-point oracle sees more than the dense check
    assert run0.result.exchange.before.excess <= float(np.max(e0)) + BETWEEN


def test_refused_without_rounds():
    """With no exchange round the jitter case's design (|1 - Ga~ Cfa| 1.03 between the points, on
    every candidate) is refused, naming the row, the value, the limit, the frequency and the option."""
    from dualdob.errors import OptionError

    p = load_platform()
    with pytest.raises(OptionError) as ei:
        tune_compensators(p, _cases()["jitter, cmsis-f32"], options=RunOptions(starts=4, stages=Stages(exchange_rounds=0)))
    msg = str(ei.value)
    assert "'|1 - Ga~ Cfa| where attainable' reaches 1.03" in msg and "against the limit 1 at 6.5" in msg
    assert "acc_dob_limit" in msg and "force" in msg and "\n" not in msg


def test_local_maxima_edges_and_gaps():
    """Local maxima of a row: interior peaks, an edge where the row's points stop, a flat top once."""
    d = np.array([0, 1, 2, 3, 4, 7, 8, 9])
    e = np.array([0.0, 2.0, 1.0, 1.0, 3.0, 5.0, 4.0, 4.0])
    got = _local_maxima(d, e, 0.5)
    # 2.0 inside, 3.0 at the gap's left edge, 5.0 at its right edge, the flat end 4.0, 4.0 once (an
    # edge of the row's region, where the row may still rise between the points)
    assert list(got) == [1, 4, 5, 7]
    assert list(_local_maxima(np.arange(3), np.array([1.0, 1.0, 0.0]), 0.0)) == [1]   # a flat top, once
    assert list(_local_maxima(d, e, 4.5)) == [5]                                     # only above the floor


def test_hold_is_a_no_op_on_a_feasible_point(exchange_runs):
    """Run again from its own end point, the loop adds nothing and returns the same point."""
    p, runs = exchange_runs
    run = runs["jitter, cmsis-f32"]
    r = run.result
    ex = hold_between_points(run.ctx, r.theta, r.x, r.y)
    assert ex.record.rounds == 0 and np.array_equal(ex.x, r.x)
    v = violations(run.ctx, r.theta, r.x, r.y)
    assert v.worst.excess <= TOL


# ----------------------------------------------------------------------------- the command line
def test_cli_refusal_exit_2_no_file(cli, tmp_path, monkeypatch):
    """Round limit 0: the jitter case's design is refused with one line on stderr, exit 2, no file."""
    real = optimize_mod.hold_between_points

    def no_rounds(*a, **kw):
        kw["rounds"] = 0
        return real(*a, **kw)

    monkeypatch.setattr(optimize_mod, "hold_between_points", no_rounds)
    out = tmp_path / "design.json"
    args = ("tune", "--model", "platform", "--objective", "jitter", "--disturbance-psd", str(example_psd_path()),
            "--firmware-format", "cmsis-f32", "-o", str(out))
    r = cli(*args)
    assert r.returncode == 2
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "|1 - Ga~ Cfa| where attainable" in err and "--acc-dob-limit" in err and "--force" in err
    assert not out.exists() and not list(tmp_path.iterdir())   # no partial file either
    # --force writes it, marked
    r = cli(*args, "--force")
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    dc = doc["dense_check"]
    assert dc["forced"] is True and dc["converged"] is False and dc["exchange_rounds"] == 0
    assert "|1 - Ga~ Cfa| where attainable" in dc["exceeded"]
    assert "FORCED" in r.stdout
    assert doc["inputs"]["options"]["force"] is True


def test_cli_records_the_rounds(cli, tmp_path):
    """design.json records the rounds and the points added; the printout names them."""
    out = tmp_path / "design.json"
    r = cli("tune", "--model", "platform", "--family", "paper", "-o", str(out))
    assert r.returncode == 0, r.stderr
    dc = json.loads(out.read_text())["dense_check"]
    assert dc["exchange_rounds"] >= 1 and dc["exchange_points_hz"] and dc["forced"] is False
    assert dc["worst_before"]["excess"] > dc["tolerance"] >= dc["worst_after"]["excess"]
    assert dc["exceeded"] == []
    assert f"exchange loop: {dc['exchange_rounds']} round(s)" in r.stdout and "FORCED" not in r.stdout
