"""Disk margins at u / r_a / v (loops.diskmargin) against two independent constructions.

Oracle 1: python-control ``interconnect`` of the blocks, written here from the block diagram
with the loop broken at the point (the observers' model paths stay on the controller side),
delays as Padé approximants; ``control.disk_margins`` (python-control >= 0.10.2, skew 0) of
``L = -x_out/x_in`` on the same grid as ours. Tolerance 1e-6 relative on alpha.

Oracle 2: the diagram's signal equations with the loop broken, solved as a linear system at
each frequency with exact delays (the blocks and the plant and sensor equations:
``tests/oracles.py``); checks ``1 + L = 1/S`` to 1e-9 relative.

Published: DESIGN.md §9 quotes the disk phase margins of the reference (three loops 61/63/44
deg, the paper's design 52/57/31 deg at u/r_a/v), to the degree.
"""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest

from dualdob.loops.algebra import LoopBlocks, loop_response
from dualdob.loops.analysis import dense_grid_hz
from dualdob.loops.closedloop import pade_rational
from dualdob.loops.diskmargin import BREAK_POINTS, alpha_for_margins, disk_gm_pm, disk_margins, point_sensitivities
from dualdob.lti import Rational, balanced_ss
from dualdob.platform import Rates

from .conftest import ga_form
from .oracles import diagram_at, plant_equations


def _ss(g: Rational, inp: str, out: str) -> control.StateSpace:
    A, B, C, D = balanced_ss(g)
    return control.ss(A, B, C, D, inputs=[inp], outputs=[out])


def _broken_loop(b: LoopBlocks, point: str, pade: int) -> control.StateSpace:
    """L = -x_out/x_in of the diagram broken at ``point`` (u, r_a or v)."""
    ctl = {p: ("x_out" if p == point else p) for p in BREAK_POINTS}
    pl = {p: ("x_in" if p == point else p) for p in BREAK_POINTS}
    g_th = b.Ga * Rational(np.array([1.0]), np.array([1.0, 0.0, 0.0]))  # angle per V
    A, B, C, D = balanced_ss(g_th)
    plant = control.ss(A, B, np.vstack([C, C @ A, C @ A @ A]), np.vstack([D, C @ B, C @ A @ B]),
                       inputs=["u_h"], outputs=["th", "w_m", "a_m"])
    parts = [
        _ss(pade_rational(b.plant_delay_s, pade), pl["u"], "u_h"), plant,
        _ss(pade_rational(b.delay_s, pade), "th", "th_m"),
        _ss(-1.0 * b.Cp, "th_m", "v_p"),                       # Cp (0 - th_m)
        _ss(b.Cfp, "th_m", "cfp_th"),
        _ss(pade_rational(b.model_delay_s, pade), ctl["v"], "v_obs"),  # observer model: controller side
        _ss(b.Cfp * b.Gp_model, "v_obs", "cfp_v"),
        _ss(b.Cv, "e_v", ctl["r_a"]),
        _ss(b.Ca, "e_a", "u_c"),
        _ss(b.Cfa, "a_m", "cfa_a"),
        _ss(b.Cfa * b.Ga_model, ctl["u"], "cfa_u"),            # observer model: controller side
        control.summing_junction(["v_p", "-cfp_th", "cfp_v"], ctl["v"]),
        control.summing_junction([pl["v"], "-w_m"], "e_v"),
        control.summing_junction([pl["r_a"], "-a_m"], "e_a"),
        control.summing_junction(["u_c", "-cfa_a", "cfa_u"], ctl["u"]),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sys = control.interconnect(parts, inplist=["x_in"], outlist=["x_out"], check_unused=False)
    return -sys


def _broken_equations(b: LoopBlocks, point: str, w: np.ndarray) -> np.ndarray:
    """L = -x_out/x_in at each w from the broken diagram's signal equations (exact delays)."""
    out = np.empty(w.size, complex)
    for k, wk in enumerate(w):
        x = diagram_at(b, 1j * wk)
        # unknowns: th, a_m, w_m, th_m, v_c, v_p, r_c, r_p, u_c, u_p (controller / plant side)
        th, am, wm, thm, vc, vp, rc, rp, uc, up = range(10)
        M = np.zeros((10, 10), complex)
        r = np.zeros(10, complex)
        plant_equations(M, r, x, up)
        # v_c = -Cp th_m - Cfp (th_m - Gp~ D~ v_c)
        M[4, vc] = 1 - x.Cfp * x.Gp_model * x.Dm; M[4, thm] = x.Cp + x.Cfp
        # r_c = Cv (v_p - w_m)
        M[5, rc] = 1; M[5, vp] = -x.Cv; M[5, wm] = x.Cv
        # u_c = Ca (r_p - a_m) - Cfa (a_m - Ga~ u_c)
        M[6, uc] = 1 - x.Cfa * x.Ga_model; M[6, rp] = -x.Ca; M[6, am] = x.Ca + x.Cfa
        # closed points: plant side = controller side; the broken one is driven by x_in = 1
        for row, (c_, p_, name) in zip((7, 8, 9), ((vc, vp, "v"), (rc, rp, "r_a"), (uc, up, "u"))):
            if name == point:
                M[row, p_] = 1; r[row] = 1.0
            else:
                M[row, p_] = 1; M[row, c_] = -1
        z = np.linalg.solve(M, r)
        out[k] = -z[{"v": vc, "r_a": rc, "u": uc}[point]]
    return out


def _cases(platform, mismatched):
    other = platform.with_changes(Ga=ga_form(3.439 / 1720 * 0.7, 41.5 * 1.3, 0.25, 0.0006),
                                  rates=Rates(fast_hz=2000.0, ccd_hz=200.0, ccd_latency_frames=1))
    paper = platform.design("paper")
    return {
        "three-loop": LoopBlocks.from_platform(platform, None),
        "paper": LoopBlocks.from_platform(platform, paper),
        "mismatched-paper": LoopBlocks.from_platform(mismatched, paper),
        "other-plant-rates": LoopBlocks.from_platform(other, paper),
    }, {"three-loop": platform, "paper": platform, "mismatched-paper": mismatched, "other-plant-rates": other}


@pytest.mark.parametrize("case", ["three-loop", "paper", "mismatched-paper", "other-plant-rates"])
def test_matches_python_control_disk_margins(platform, mismatched, case):
    blocks, plats = _cases(platform, mismatched)
    b, p = blocks[case], plats[case]
    f = dense_grid_hz(p, 1500)
    w = 2 * np.pi * f
    ours = disk_margins(b, f, pade_order=6, refine=False)
    for pt in BREAK_POINTS:
        L = _broken_loop(b, pt, 6)
        dm, dgm, dpm = control.disk_margins(L, w, skew=0.0)
        # the same grid and Pade order on both sides: measured at most 1.7e-15 relative; 1e-6 is far
        # above round-off, far below a wrong break point (an O(1) change of alpha)
        assert ours[pt].alpha == pytest.approx(dm, rel=1e-6), pt
        assert ours[pt].gain_margin_db == pytest.approx(dgm, rel=1e-6), pt
        assert ours[pt].phase_margin_deg == pytest.approx(dpm, rel=1e-6), pt


@pytest.mark.parametrize("case", ["three-loop", "paper", "mismatched-paper", "other-plant-rates"])
def test_one_plus_L_is_one_over_S(platform, mismatched, case):
    blocks, _ = _cases(platform, mismatched)
    b = blocks[case]
    w = 2 * np.pi * np.logspace(-1.5, np.log10(900), 60)
    S = point_sensitivities(loop_response(b, w))
    for pt in BREAK_POINTS:
        L = _broken_equations(b, pt, w)
        # a linear solve per frequency against closed forms: measured 4.9e-12 relative; 1e-9 is 200x
        np.testing.assert_allclose(1 + L, 1 / S[pt], rtol=1e-9, err_msg=pt)


def test_three_loops_and_paper_as_in_design_md(platform):
    f = dense_grid_hz(platform)
    three = disk_margins(LoopBlocks.from_platform(platform, None), f)
    paper = disk_margins(LoopBlocks.from_platform(platform, platform.design("paper")), f)
    assert three.structure == "three_loop" and paper.structure == "dual_dob"
    assert [round(three[p].phase_margin_deg) for p in BREAK_POINTS] == [61, 63, 44]
    assert [round(paper[p].phase_margin_deg) for p in BREAK_POINTS] == [52, 57, 31]


def test_refinement_only_raises_the_peak_and_converges(platform):
    b = LoopBlocks.from_platform(platform, platform.design("paper"))
    coarse = disk_margins(b, dense_grid_hz(platform, 300))
    fine = disk_margins(b, dense_grid_hz(platform, 30000), refine=False)
    raw = disk_margins(b, dense_grid_hz(platform, 300), refine=False)
    for pt in BREAK_POINTS:
        assert coarse[pt].alpha <= raw[pt].alpha
        # the refined 300-point peak against a 30000-point grid: measured 4.9e-8 relative; 1e-5 is 200x
        assert coarse[pt].alpha == pytest.approx(fine[pt].alpha, rel=1e-5), pt


def test_gm_pm_formulas():
    # DESIGN.md §9: 30 deg <-> alpha 0.536 (4.8 dB); 6 dB <-> alpha 0.666 (36.9 deg)
    gm, pm = disk_gm_pm(alpha_for_margins(pm_deg=30.0))
    assert float(pm) == pytest.approx(30.0) and float(gm) == pytest.approx(4.8, abs=0.05)
    gm, pm = disk_gm_pm(alpha_for_margins(gm_db=6.0))
    assert float(gm) == pytest.approx(6.0) and float(pm) == pytest.approx(36.9, abs=0.15)  # 6 dB ~ factor 2
    assert np.isinf(disk_gm_pm(2.5)[0]) and float(disk_gm_pm(2.5)[1]) == 90.0


def test_doctests():
    import doctest

    import dualdob.loops.diskmargin as mod

    res = doctest.testmod(mod)
    assert res.attempted > 0 and res.failed == 0


def test_analyze_prints_and_serialises_disk_margins(cli):
    import json

    r = cli("analyze", "--design", "paper", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert [round(doc["disk_margins"][p]["phase_margin_deg"]) for p in BREAK_POINTS] == [52, 57, 31]
    assert [round(doc["disk_margins_three_loop"][p]["phase_margin_deg"]) for p in BREAK_POINTS] == [61, 63, 44]
    txt = cli("analyze", "--design", "paper").stdout
    assert "disk margins" in txt and "meaningless" in txt
