"""A fitted dead time of ``Ga~`` is the plant's: the tuner's loop algebra, the simulated plant, the
stability test, ``platform init`` and the firmware header all carry it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.signal

import dualdob.app.api as dd
from dualdob.loops.algebra import LoopBlocks, frequency_grid, hz_to_rad, loop_response
from dualdob.lti import Rational
from dualdob.platform import load_platform
from dualdob.sim.plant import sampled_plant
from dualdob.tuning.designio import resolve_models, synthetic_model_file

EQ34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))
_Z = np.array([1 / (2 * np.pi * 20) ** 2, 2 * 0.05 / (2 * np.pi * 20), 1.0])
_P = np.array([1 / (2 * np.pi * 35) ** 2, 2 * 0.04 / (2 * np.pi * 35), 1.0])
#: A rigid-body two-mass plant (``modes:1``): biproper, so the accelerometer has a feedthrough.
TWO_MASS = Rational(50.0 * _Z, _P)
TAU = 4e-4          # the plant's dead time [s]: four times the reference platform's hold delay


def _run_plant(p, u):
    """The plant part of the simulation kernel (dualdob.sim.kernel): outputs at t_k, then the update."""
    x = np.zeros(p.Ad.shape[0])
    y = np.empty((u.size, 3))
    u_prev = 0.0
    for k in range(u.size):
        y[k] = p.cvec @ x
        y[k, 2] += p.cab * u_prev
        x = p.Ad @ x + p.Bd * u[k]
        u_prev = u[k]
    return y


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")   # the oracle's companion form; bound below
@pytest.mark.parametrize("ga", [EQ34, TWO_MASS], ids=["paper", "two-mass"])
@pytest.mark.parametrize("tau_samples", [0.0, 3.0, 11 / 8, 2.5])
def test_sampled_plant_with_dead_time_against_a_finer_hold(ga, tau_samples):
    """Oracle: scipy's ZOH of the same plant at 8x the rate, its input held 8 fine samples and delayed
    by tau as a whole number of fine samples (exact for these tau), read at every 8th sample."""
    fs, n_fine = 1000.0, 8
    p = sampled_plant(ga, fs, tau_samples / fs)
    u = np.random.default_rng(1).standard_normal(200)
    y = _run_plant(p, u)
    md = int(round(tau_samples * n_fine))
    uf = np.concatenate([np.zeros(md), np.repeat(u, n_fine)])[:u.size * n_fine]
    A, B, C, D = scipy.signal.tf2ss(ga.num, ga.den)
    sys_a = scipy.signal.cont2discrete((A, B, C, D), 1 / (n_fine * fs), method="zoh")
    _, ya, _ = scipy.signal.dlsim((*sys_a[:4], 1 / (n_fine * fs)), uf)
    # the accelerometer reads a(t_k^-): the feedthrough sees the command of the previous fine sample
    a_ref = ya[:, 0] - D[0, 0] * uf + D[0, 0] * np.concatenate([[0.0], uf[:-1]])
    # both exact; 1e-12 of the peak is 100x the 1e-14 measured (rounding of the two state spaces)
    assert np.max(np.abs(y[:, 2] - a_ref[::n_fine])) <= 1e-12 * np.max(np.abs(a_ref))
    g_th = ga * Rational(np.array([1.0]), np.array([1.0, 0.0, 0.0]))
    b, a, _ = scipy.signal.cont2discrete((g_th.num, g_th.den), 1 / (n_fine * fs), method="zoh")
    _, th = scipy.signal.dlsim((np.ravel(b), a, 1 / (n_fine * fs)), uf)
    # scipy's companion form of Ga/s^2 loses ~1.5e-7 of the peak whatever the delay (measured with
    # tau = 0 too); 2e-6 is 10x that
    assert np.max(np.abs(y[:, 0] - th[::n_fine, 0])) <= 2e-6 * np.max(np.abs(th))


def _diagram_edual_db(P, design, f_hz, tau):
    """|E_dual| [dB] of the block diagram of DESIGN.md §2 solved as signal equations per frequency, the
    blocks from python-control, the true plant ``Ga e^{-s (tau + hold)}``, every delay exact."""
    import control

    def ev(g):
        return np.asarray(control.tf(g.num, g.den)(1j * w)).ravel()

    w = hz_to_rad(f_hz)
    s = 1j * w
    ga = ev(P.Ga) * np.exp(-s * (tau + P.hold_delay_s))
    gam, gpm, ca, cv, cp, cfa, cfp = (ev(g) for g in (design.Ga_model, design.Gp_model, P.Ca, P.Cv, P.Cp,
                                                       design.Cfa, design.Cfp))
    D, Dm = np.exp(-s * P.delay_s), np.exp(-s * design.model_delay_s)
    out = np.empty(w.size, complex)
    th, am, wm, thm, u, v = range(6)
    for k in range(w.size):
        M = np.zeros((6, 6), complex)
        r = np.zeros(6, complex)
        M[0, th], M[0, u], r[0] = 1, -ga[k] / s[k] ** 2, 1.0           # th = Ga u / s^2 + th_d
        M[1, am], M[1, th] = 1, -s[k] ** 2                               # a_m = s^2 th
        M[2, wm], M[2, th] = 1, -s[k]                                    # w_m = s th
        M[3, thm], M[3, th] = 1, -D[k]                                   # th_m = D th
        M[4, v], M[4, thm] = 1 - cfp[k] * gpm[k] * Dm[k], cp[k] + cfp[k]  # v = -Cp th_m - Cfp (th_m - Gp~ D~ v)
        M[5, u] = 1 - cfa[k] * gam[k]                                    # u = Ca (Cv (v - w_m) - a_m) - Cfa (a_m - Ga~ u)
        M[5, v], M[5, wm], M[5, am] = -ca[k] * cv[k], ca[k] * cv[k], ca[k] + cfa[k]
        out[k] = np.linalg.solve(M, r)[th]
    return 20 * np.log10(np.abs(out))


def test_tuner_predicts_the_delayed_plant_only_with_the_delay_in_its_model():
    P = load_platform()
    base = synthetic_model_file(P, noise=0.0)
    f = frequency_grid(1.0, 2000.0, 300)
    errs = {}
    for name, delay in (("with", TAU), ("without", 0.0)):
        mf = replace(base, Ga=replace(base.Ga, delay_s=delay, frf=None))
        tuned = dd.tune(mf, platform=P, options=dd.RunOptions(starts=1, certificate="kkt"))
        assert tuned.document["models"].get("Ga_delay_s", 0.0) == delay
        # the tuner's own prediction: its loop algebra on the plant it was given
        b = LoopBlocks.from_platform(resolve_models(P, mf).platform, tuned.design)
        pred = 20 * np.log10(np.abs(loop_response(b, hz_to_rad(f)).Edual))
        rec = tuned.document["predicted_rejection"]
        assert np.allclose(rec["Edual_db"], 20 * np.log10(np.abs(loop_response(b, hz_to_rad(rec["freq_hz"])).Edual)))
        errs[name] = np.abs(pred - _diagram_edual_db(P, tuned.design, f, TAU))
    # both sides exact: 6e-6 dB measured (the solve's rounding); 1e-3 dB is over 100x that
    assert errs["with"].max() < 1e-3
    # without the delay the tuner promises a design the delayed plant does not deliver: 12 dB off near
    # 250 Hz (measured), more than 3 dB anywhere is a wrong prediction
    assert errs["without"].max() > 3.0


def test_delay_reaches_platform_init_verify_and_export(tmp_path):
    """identify-free chain on the file level: model.json with a Ga delay -> platform init (the TOML
    carries it) -> the simulated plant is the delayed one -> the header states it."""
    from click.testing import CliRunner

    from dualdob.cli.main import cli
    from dualdob.modelfile import platform_stamp, write_model

    P = load_platform()
    base = synthetic_model_file(P, noise=0.0)
    write_model(tmp_path / "model.json", replace(base, Ga=replace(base.Ga, delay_s=TAU), platform=platform_stamp(P)))
    out = tmp_path / "rig.toml"
    ctl = ["--ca", "107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))", "--cv", "1000 (0.2 s + 1)/(s + 1)",
           "--cp", "5 (3.8 s + 1)/(s + 1)"]          # the reference platform's controllers
    r = CliRunner().invoke(cli, ["platform", "init", "--from", str(tmp_path / "model.json"), "--fast-hz", "5000",
                                 "--ccd-hz", "100", "--ccd-latency-frames", "2", *ctl, "-o", str(out)])
    assert r.exit_code == 0, r.output
    rig = load_platform(out)
    # the dead time goes through model.json and the TOML as a repr float: measured equal; 1e-12
    # allows a unit conversion's rounding only
    assert rig.Ga_delay_s == pytest.approx(TAU, rel=1e-12)
    setup_plant = sampled_plant(rig.Ga, rig.rates.fast_hz, rig.Ga_delay_s)
    assert setup_plant.delay_s == pytest.approx(TAU) and setup_plant.Ad.shape[0] > sampled_plant(rig.Ga, 5000.0).Ad.shape[0]
    tuned = dd.tune(str(tmp_path / "model.json"), platform=rig, options=dd.RunOptions(starts=1, certificate="kkt"),
                    path=tmp_path / "design.json")
    from dualdob.designfile import load_design

    d = load_design(tmp_path / "design.json")
    assert d.Ga_delay_s == pytest.approx(TAU)
    exp = dd.export(d, platform=rig, formats=("f32",))
    assert "dead time 0.4 ms" in exp.header_text
    # verify on the rig (delayed plant) and on the same rig without the dead time: the simulation
    # moves with the delay as the loop algebra does (230 Hz: the delay's phase 33 deg at the
    # observers' crossover); the discrete loop stays within 1.5 dB of the continuous algebra's change
    # (0.5-1.2 dB gaps measured between the sampled loop and the algebra at 130-230 Hz)
    f = [230.0]
    sims, alg = {}, {}
    for key, plat in (("delayed", rig), ("plain", rig.with_changes(Ga_delay_s=0.0))):
        res = dd.verify(tuned.design, platform=plat, freqs_hz=f, amplitude=1e-3, duration_s=2.0, noise=False)
        sims[key] = 20 * np.log10(res.rows[0].rms["dual_dob"] / (1e-3 / np.sqrt(2)))
        alg[key] = 20 * np.log10(abs(loop_response(LoopBlocks.from_platform(plat, tuned.design), hz_to_rad(f)).Edual[0]))
    assert abs((sims["delayed"] - sims["plain"]) - (alg["delayed"] - alg["plain"])) < 1.5
    assert tuned.run.result.stability["stable"]


@pytest.mark.parametrize("order", [1, 2, 3, 5])
def test_pade_delay_is_control_pade(order):
    import control

    from dualdob.lti import pade_delay

    num, den = control.pade(TAU, order)
    w = np.geomspace(1.0, 1e5, 60)
    ref = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    # the same closed form; 1e-13 is 30x the 4e-15 measured at order 6
    assert np.max(np.abs(pade_delay(TAU, order)(1j * w) - ref)) < 1e-13


def test_derived_gp_with_a_dead_time_against_python_control_feedback():
    """Oracle: python-control's feedback of frequency-response data of Ga e^{-j w tau} (exact delay)."""
    import control

    from dualdob.velocity import derived_gp, velocity_response

    P = load_platform()
    f = np.geomspace(0.5, 50.0, 40)
    w = 2 * np.pi * f
    ga = control.frd(EQ34.freqresp(w) * np.exp(-1j * w * TAU), w)
    ca, cv = (control.frd(g.freqresp(w), w) for g in (P.Ca, P.Cv))
    integ = control.frd(1.0 / (1j * w), w)
    inner = control.feedback(ga * ca, 1)
    wv = control.feedback(inner * cv * integ, 1)
    ref = np.asarray(wv.frdata).ravel()
    # the same feedback algebra on the same exact-delay data: measured 4.2e-16 relative; 1e-10 is far above
    assert np.allclose(velocity_response(EQ34, P.Ca, P.Cv, w, TAU), ref, rtol=1e-10)
    # the rational Gp~ with the dead time as its Padé(3): error ~1e-11 at w tau <= 0.13; 1e-8 allows rounding
    assert np.allclose(derived_gp(EQ34, P.Ca, P.Cv, TAU).freqresp(w), ref / (1j * w), rtol=1e-8)
    # without the dead time the derived Gp~ misses it by more than 1 % over this band
    assert np.max(np.abs(derived_gp(EQ34, P.Ca, P.Cv).freqresp(w) / (ref / (1j * w)) - 1)) > 0.01
