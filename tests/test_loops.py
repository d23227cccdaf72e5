"""Loop algebra (loops.algebra) against two independent constructions.

Oracle 1: python-control ``interconnect`` of balanced block realisations
(loops.closedloop), delays as Padé approximants; the closed forms are evaluated with the
same Padé delays. Tolerance 1e-8 relative at 200 log-spaced frequencies.

Oracle 2: the block diagram's signal equations of DESIGN.md §2 solved as a linear system
at each frequency, exact delays, written from the diagram and nothing else (the blocks and
the plant and sensor equations: ``tests/oracles.py``; the controller side here).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualdob.loops.algebra import LoopBlocks, hz_to_rad, loop_response
from dualdob.loops.closedloop import closed_loop_ss
from dualdob.lti import Rational

from .conftest import ga_form
from .oracles import diagram_at, plant_equations

W = hz_to_rad(np.logspace(-1, np.log10(2000), 200))


def _interconnect_frf(blocks: LoopBlocks, w: np.ndarray, pade: int) -> dict[str, np.ndarray]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sys = closed_loop_ss(blocks, pade_order=pade)
    s = 1j * w
    H = np.array([sys(si) for si in s])  # (n, outputs, inputs)
    return {
        "Edual": H[:, 0, 0] + s * H[:, 0, 1] + s**2 * H[:, 0, 2],
        "T": H[:, 0, 3],
        "noise_acc": H[:, 0, 4],
        "noise_gyro": H[:, 0, 5],
        "noise_ccd": H[:, 0, 6],
    }


def _signal_equations(b: LoopBlocks, w: np.ndarray, inp: str) -> np.ndarray:
    """th per unit of input ``inp`` by solving the diagram's equations at each w."""
    out = np.empty(w.size, complex)
    for k, wk in enumerate(w):
        x = diagram_at(b, 1j * wk)
        # unknowns: th, a_m, w_m, th_m, v, d_p, r_a, u, d_a
        n = 9
        M = np.zeros((n, n), complex)
        r = np.zeros(n, complex)
        th, am, wm, thm, v, dp, ra, u, da = range(n)
        src = {"th_d": 0.0, "th_ref": 0.0, "n_a": 0.0, "n_w": 0.0, "n_th": 0.0}
        src[inp] = 1.0
        plant_equations(M, r, x, u, th_d=src["th_d"], n_a=src["n_a"], n_w=src["n_w"], n_th=src["n_th"])
        # d_p = th_m - Gp~ D~ v ; v = Cp (th_ref - th_m) - Cfp d_p
        M[4, dp] = 1; M[4, thm] = -1; M[4, v] = x.Gp_model * x.Dm
        M[5, v] = 1; M[5, thm] = x.Cp; M[5, dp] = x.Cfp; r[5] = x.Cp * src["th_ref"]
        # r_a = Cv (v - w_m)
        M[6, ra] = 1; M[6, v] = -x.Cv; M[6, wm] = x.Cv
        # d_a = a_m - Ga~ u ; u = Ca (r_a - a_m) - Cfa d_a
        M[7, da] = 1; M[7, am] = -1; M[7, u] = x.Ga_model
        M[8, u] = 1; M[8, ra] = -x.Ca; M[8, am] = x.Ca; M[8, da] = x.Cfa
        out[k] = np.linalg.solve(M, r)[th]
    return out


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.abs(b)))


@pytest.mark.parametrize("pade", [2, 4, 6])
def test_closed_forms_match_interconnect(mismatched, pade):
    b = LoopBlocks.from_platform(mismatched, mismatched.design("paper"))
    assert not np.allclose(b.Ga.den / b.Ga.den[-1], b.Ga_model.den / b.Ga_model.den[-1])
    ic = _interconnect_frf(b, W, pade)
    r = loop_response(b, W, pade_order=pade)
    for key in ic:
        # measured at most 4e-12 over Pade 2, 4, 6 (round-off of the realisations and the interconnection);
        # 1e-8 is > 1000x that, and a missing or wrong term in a closed form is an O(1) error
        assert _rel(ic[key], getattr(r, key)) <= 1e-8, key


def test_acc_and_three_loop_forms_match_interconnect(mismatched):
    b = LoopBlocks.from_platform(mismatched, mismatched.design("paper"))
    b_acc = b.with_(Cfp=Rational.constant(0.0))
    b_0 = b_acc.with_(Cfa=Rational.constant(0.0))
    # measured 1.2e-12 for both; 1e-8 as above (> 1000x the round-off, far below a modelling error)
    assert _rel(_interconnect_frf(b_acc, W, 6)["Edual"], loop_response(b, W, pade_order=6).Eacc) <= 1e-8
    assert _rel(_interconnect_frf(b_0, W, 6)["Edual"], loop_response(b, W, pade_order=6).E0) <= 1e-8


@pytest.mark.parametrize("inp,key", [("th_d", "Edual"), ("th_ref", "T"), ("n_a", "noise_acc"),
                                     ("n_w", "noise_gyro"), ("n_th", "noise_ccd")])
def test_closed_forms_match_signal_equations(mismatched, inp, key):
    b = LoopBlocks.from_platform(mismatched, mismatched.design("paper"))
    w = W[::5]
    # measured at most 4.3e-12 over the five inputs (a 9 x 9 complex solve per frequency); 1e-9 is > 200x
    assert _rel(_signal_equations(b, w, inp), getattr(loop_response(b, w), key)) <= 1e-9


@settings(max_examples=25, deadline=None)
@given(
    ka=st.floats(0.5, 2.0), wn=st.floats(0.7, 1.4), xi=st.floats(0.5, 2.0), ta=st.floats(0.3, 3.0),
    lat=st.integers(0, 4), mlat=st.integers(0, 4), kfp=st.floats(0.0, 2.0),
)
def test_other_plants_match_signal_equations(platform, ka, wn, xi, ta, lat, mlat, kfp):
    """Any platform, not only the reference: vary Ka, wn, xi, Ta, latency and the design."""
    g = ga_form(3.439 / 1720 * ka, 41.5 * wn, 0.35 * xi, 0.00035 * ta)
    b = LoopBlocks.from_platform(platform, platform.design("paper")).with_(
        Ga=g, delay_s=lat / 100 + 0.005, model_delay_s=mlat / 100 + 0.005,
        Cfp=platform.design("paper").Cfp * kfp)
    w = W[::10]
    # measured at most 5.3e-11 over 60 random draws of this box (the worst-conditioned solves); 1e-9 is 19x
    assert _rel(_signal_equations(b, w, "th_d"), loop_response(b, w).Edual) <= 1e-9


def test_no_observers_reduce_to_three_loops(platform):
    b = LoopBlocks.from_platform(platform, None)
    r = loop_response(b, W)
    # Cfa = Cfp = 0: the same expression up to adding zeros; measured 4.2e-16, 1e-13 is 200x
    np.testing.assert_allclose(r.Edual, r.E0, rtol=1e-13)
    np.testing.assert_allclose(r.Eacc, r.E0, rtol=1e-13)
    assert np.all(r.small_gain_p == 0) and np.all(r.small_gain_a == 0)


def test_matched_model_without_delay_is_paper_eq3(platform):
    """Ga = Ga~ and D = D~ = 1: E_dual equals the paper's Eq. 3 as printed."""
    b = LoopBlocks.from_platform(platform, platform.design("paper")).with_(
        delay_s=0.0, model_delay_s=0.0, plant_delay_s=0.0, Ga_model=platform.Ga)
    s = 1j * W
    Ga, Ca, Cv, Cp = platform.Ga(s), platform.Ca(s), platform.Cv(s), platform.Cp(s)
    Cfa, Cfp = b.Cfa(s), b.Cfp(s)
    Gpm = (platform.Gp_model * b.Cfp)(s) / Cfp
    num = (1 - Ga * Cfa) * (1 - Gpm * Cfp)
    den = (1 - Gpm * Cfp) * (1 + Ga * Ca + Ga * Ca * Cv / s) + (Cp + Cfp) * Ga * Ca * Cv / s**2
    # measured 5.8e-16 and 5.2e-16 (Eq. 2 below); 1e-10 and 1e-12 are far above round-off
    assert _rel(loop_response(b, W).Edual, num / den) <= 1e-10
    # Eq. 2 exact (not its product approximation)
    e2 = 1 / (1 + Ca * Ga + Cv * Ca * Ga / s + Cp * Cv * Ca * Ga / s**2)
    assert _rel(loop_response(b, W).E0, e2) <= 1e-12


def test_small_gain_decomposition(mismatched):
    """Den = P0 + Cfp (D B - Gp~ D~ A) and P0 = P3 + (Ga - Ga~) Cfa, pointwise."""
    b = LoopBlocks.from_platform(mismatched, mismatched.design("paper"))
    r = loop_response(b, W)
    s = 1j * W
    D = np.exp(-s * b.delay_s)
    Dm = np.exp(-s * b.model_delay_s)
    Cfp = b.Cfp(s)
    GpmCfp = (b.Gp_model * b.Cfp)(s)
    Den = r.P0 + Cfp * D * r.B - GpmCfp * Dm * r.A
    # measured 4.2e-16 (round-off of three products and a sum); 1e-12 is > 1000x
    np.testing.assert_allclose(Den, r.Den, rtol=1e-12)
    t1, t2 = Cfp * D * r.B, GpmCfp * Dm * r.A
    # t1 and t2 nearly cancel where the model is good: the round-off of |t1 - t2| is eps times the
    # cancellation factor (|t1| + |t2|) / |t1 - t2| (up to 3500 here; measured error 2.8 eps times it)
    cancel = (np.abs(t1) + np.abs(t2)) / np.abs(t1 - t2)
    np.testing.assert_allclose(np.abs(t1 - t2) / np.abs(r.P0), r.small_gain_p,
                               rtol=10 * np.finfo(float).eps * float(cancel.max()))


def test_reference_paper_design_table1_orderings(platform):
    """DESIGN.md §3: Dual < NO at 1,2,3,10 Hz; Dual < ACC at 1,2,3; ACC < NO at 10 (about -10 dB);
    ACC > NO at 2 and 3 Hz."""
    b = LoopBlocks.from_platform(platform, platform.design("paper"))
    r = loop_response(b, hz_to_rad([1, 2, 3, 10]))
    e0, ea, ed = (np.abs(x) for x in (r.E0, r.Eacc, r.Edual))
    assert np.all(ed < e0)
    assert np.all(ed[:3] < ea[:3])
    assert ea[3] < e0[3] and -15 < 20 * np.log10(ea[3] / e0[3]) < -8
    assert ea[1] > e0[1] and ea[2] > e0[2]


def test_paper_acc_dob_peak(platform):
    """DESIGN.md §4: the paper's Cfa gives |1 - Ga~ Cfa| peaking at 1.52 (+3.6 dB) near 5.4 Hz."""
    b = LoopBlocks.from_platform(platform, platform.design("paper"))
    f = np.linspace(1, 20, 4000)
    da = np.abs(loop_response(b, hz_to_rad(f)).Da)
    # the paper's printed digits: 1.52 and 5.4 Hz, within two units of the last digit (measured
    # 1.5220, 5.457 Hz on this 4.75 mHz grid)
    assert da.max() == pytest.approx(1.52, abs=0.01)
    assert f[da.argmax()] == pytest.approx(5.4, abs=0.2)
    # below the resonance it cannot be < 1 for positive DC gain of Cfa
    assert np.all(da[f < 5] > 1)


# ----------------------------------------------------------------------------- the kernel
def test_kernel_gradients_and_batch(mismatched):
    """LoopTerms.grad against central differences for every quantity, and the (K, m) batch
    path against m single evaluations."""
    from dualdob.loops.algebra import QUANTITIES, Grid, loop_terms

    p = mismatched
    g = Grid.build(LoopBlocks.from_platform(p), hz_to_rad(np.logspace(-1, 3, 60)))
    rng = np.random.default_rng(5)
    n = 3
    dCfa = rng.standard_normal((60, n)) + 1j * rng.standard_normal((60, n))
    dCfp = rng.standard_normal((60, n)) + 1j * rng.standard_normal((60, n))
    d = p.design("paper")
    cfa, cfp = d.Cfa(g.s), d.Cfp(g.s)
    t = loop_terms(g, cfa, cfp)
    dt = t.grad(dCfa, dCfp)
    h = 1e-7
    # round-off of a central difference: eps |q| / h, with |q| up to the largest quantity here
    # (|Den| ~ 2100: 4.7e-6); measured at most 0.48 of that, so 10x it is the bound (truncation,
    # h^2 |q'''| / 6, is below 1e-10)
    q_max = max(float(np.max(np.abs(t.get(q)))) for q in QUANTITIES)
    fd_atol = 10 * np.finfo(float).eps * q_max / h
    for j in range(n):
        tp = loop_terms(g, cfa + h * dCfa[:, j], cfp + h * dCfp[:, j])
        tm = loop_terms(g, cfa - h * dCfa[:, j], cfp - h * dCfp[:, j])
        for q in QUANTITIES:
            fd = (tp.get(q) - tm.get(q)) / (2 * h)
            np.testing.assert_allclose(dt.get(q)[:, j], fd, rtol=0, atol=fd_atol, err_msg=q)
    m = 4
    A = cfa[:, None] * rng.uniform(0, 2, m)
    P = cfp[:, None] * rng.uniform(0, 1, m)
    tb = loop_terms(g, A, P)
    for k in range(m):
        tk = loop_terms(g, A[:, k], P[:, k])
        for q in QUANTITIES:
            # the same elementwise operations batched: measured 0 (bit-identical); 1e-13 (~500 eps)
            # would allow only a different summation order
            np.testing.assert_allclose(tb.get(q)[:, k], tk.get(q), rtol=1e-13, atol=1e-300, err_msg=q)


def test_kernel_is_loop_response(mismatched):
    """loop_response is the kernel: the same numbers as loop_terms on the same grid."""
    from dualdob.loops.algebra import Grid, loop_terms

    p = mismatched
    b = LoopBlocks.from_platform(p, p.design("paper"))
    r = loop_response(b, W)
    g = Grid.build(b, W)
    t = loop_terms(g, b.Cfa(g.s), b.Cfp(g.s))
    # one kernel, two entry points: measured at most 6.9e-16 (evaluation order); 1e-9 is far above
    # round-off and far below any formula difference (O(1))
    np.testing.assert_allclose(t.Edual, r.Edual, rtol=1e-9)
    np.testing.assert_allclose(t.noise_ccd / t.Den, r.noise_ccd, rtol=1e-9)
    np.testing.assert_allclose(np.abs(t.sg_p) / np.abs(t.P0), r.small_gain_p, rtol=1e-9)
