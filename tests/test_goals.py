"""Goal rows and objectives of tuning.goals: one description, three uses (evaluate, SLSQP, cone)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dualdob.tuning import Theta, TuneSpec, evaluate
from dualdob.tuning.goals import IntegralObjective, RowFamily
from dualdob.tuning.run import context_for
from dualdob.tuning.search import unpack


@pytest.fixture(scope="module")
def noisy_ctx(platform):
    return context_for(platform, TuneSpec(max_noise_increase_db=0.5))


def _fd_check(gs, fam, th, x, y, h=1e-6):
    J, g, dJ, G = gs.slsqp(fam, th, x, y, grad=True)
    v = np.concatenate([np.log([th.f_fa_hz, th.xi_fa, th.T2_s]), x, y])
    for i in range(len(v)):
        vp, vm = v.copy(), v.copy()
        vp[i] += h
        vm[i] -= h
        Jp, gp = gs.slsqp(fam, *unpack(vp, fam.nx))
        Jm, gm = gs.slsqp(fam, *unpack(vm, fam.nx))
        # central differences at h = 1e-6: truncation ~h^2 = 1e-12, round-off ~eps |J| / h = 1e-10;
        # measured at most 0.3 % of these tolerances, a wrong derivative term is O(|dJ|)
        assert dJ[i] == pytest.approx((Jp - Jm) / (2 * h), rel=1e-5, abs=1e-7)
        np.testing.assert_allclose(G[:, i], (gp - gm) / (2 * h), atol=1e-5)
    return J, g


def test_integral_objective_gradient_restrict_and_cone(noisy_ctx):
    """A jitter-like objective (the white-noise variance in dB) in place of the band metric:
    exact gradient, restriction to a working set, and the cone program's majoriser tight at
    the linearisation point."""
    ctx = noisy_ctx
    fam = ctx.family
    gs = replace(ctx.goals, objective=IntegralObjective(ctx.goals.integrals[0]))
    rng = np.random.default_rng(3)
    th = Theta(17.0, 0.9, 0.015)
    x, y = rng.uniform(0.05, 0.5, fam.nx), rng.uniform(0.05, 0.4, fam.ny)
    J, g = _fd_check(gs, fam, th, x, y)
    ev = evaluate(ctx, th, x, y)
    # the same variance by the objective and by the evaluation: measured equal; 1e-9 dB allows a
    # different summation order only
    assert J == pytest.approx(ev.values["noise_increase"]["value"], abs=1e-9)
    W = np.sort(rng.choice(len(g), size=len(g) // 4, replace=False))
    sub = gs.restrict(W)
    Js, gsub = sub.slsqp(fam, th, x, y)
    # the same rows on a subset of points: measured equal; these atols allow the evaluation order only
    assert Js == pytest.approx(J, abs=1e-12)
    np.testing.assert_allclose(gsub, g[W], atol=1e-14)
    for which, z in (("x", x), ("y", y)):
        (N0, Nz, M0, Mz, w), rows = gs.cone_problem(fam, th, which, x, y)
        # at z = zp the majoriser sum w |N|^2 / l equals V / V_p = 1
        N, M = N0 + Nz @ z, M0 + Mz @ z
        assert np.sum(w * np.abs(N) ** 2 / np.abs(M) ** 2) == pytest.approx(1.0, rel=1e-10)
        assert np.all(np.abs(rows.N0 + rows.Nz @ z) <= rows.b * np.abs(rows.M0 + rows.Mz @ z) * (1 + 1e-9)) \
            == all(v["margin"] >= -1e-9 for k, v in ev.values.items() if v.get("margin") is not None
                   and "noise" not in k)


def test_new_row_family_in_one_place(platform):
    """A row family added to the goal set is evaluated, imposed in SLSQP (with its gradient) and
    written as cone rows with no other change: here ``|Cfp| <= 2`` on the wide grid."""
    ctx = context_for(platform, TuneSpec())
    gs0 = ctx.goals
    wide = np.arange(len(gs0.grid.w))[gs0.segments["wide"]]
    extra = RowFamily.make("|Cfp| bound", "Cfp", "one", wide, 1.0, 2.0, unit="1")
    gs = replace(gs0, rows=gs0.rows + [extra])
    fam = ctx.family
    th = Theta(17.0, 0.9, 0.015)
    x, y = np.full(fam.nx, 0.2), np.full(fam.ny, 0.3)
    J, g = _fd_check(gs, fam, th, x, y)
    assert len(g) == gs0.n_rows + len(wide)
    cfp = np.abs(fam.cfp_resp(th, gs.grid.s[wide]) @ y)
    # the row and the cone row are |Cfp| formed from the same response: measured equal; rtol
    # 1e-12 (~5000 eps) allows a different evaluation order only
    np.testing.assert_allclose(g[gs.rows_named("|Cfp| bound")], 2.0 - cfp, rtol=1e-12)
    _, rows = gs.cone_problem(fam, th, "y", x, y)
    sel = rows.group == "|Cfp| bound"
    np.testing.assert_allclose(np.abs(rows.N0[sel] + rows.Nz[sel] @ y), cfp, rtol=1e-12)
    np.testing.assert_allclose(rows.b[sel], 2.0)
