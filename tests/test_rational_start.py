"""``rational:NP/NZ`` on the demo's simulated sweep, whose plant (the paper's form, a proper 3/2
rational) the structure holds exactly: the starts of :func:`dualdob.sysid.structures.rational_starts`
reach the global minimum through the hold, with a dead time, and without the hold."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from dualdob.discretize import zoh_frequency_response
from dualdob.lti import Rational
from dualdob.sweepfile import read_sweep
from dualdob.sysid import identify

from .conftest import run_cli_inprocess as run_cli


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo's sweep (``dualdob simulate sweep``, seed 0), its FRFs and its path."""
    path = tmp_path_factory.mktemp("demo") / "s.h5"
    r = run_cli("simulate", "sweep", "--quiet", "-o", str(path))
    assert r.returncode == 0, r.stderr
    sw = read_sweep(path)
    first = identify(sw, ga_form="paper", gp_form="lag2")
    return sw, first.frf, path


def _truth(sw) -> Rational:
    return Rational(np.asarray(sw.truth["Ga_num"], float), np.asarray(sw.truth["Ga_den"], float))


def _monic_truth(sw) -> dict[str, float]:
    g = _truth(sw)
    num, den = g.num / g.den[0], g.den / g.den[0]
    out = {f"b{k}": float(c) for k, c in enumerate(num[::-1])}
    out.update({f"a{k}": float(c) for k, c in enumerate(den[::-1][:-1])})
    return out


@pytest.mark.filterwarnings("ignore::dualdob.errors.DualdobWarning")
def test_rational_32_through_the_hold_reaches_the_truth(demo):
    sw, frfs, _ = demo
    ga = identify(sw, frfs=frfs, ga_form="rational:3/2", gp_form="lag2").model.Ga
    q = ga.quality
    assert q["sampling_hz"] == sw.experiments["acceleration"].fs_hz
    assert q["acceptance"]["accepted"] and q["acceptance"]["fit_percent"] > 99
    assert np.all(ga.tf.poles().real < 0)
    truth = _monic_truth(sw)
    # the nonzero coefficients of the truth (b2, a2, a1, a0) within their 95 % intervals
    for k in ("b2", "a2", "a1", "a0"):
        lo, hi = ga.params[k].ci95
        assert lo <= truth[k] <= hi, (k, truth[k], ga.params[k])
    # the whole truth, b0 = b1 = 0 with it, within the joint 99.9 % likelihood-ratio region:
    # chi2(truth) - chi2(fit) ~ chi2(6) when the model holds the truth (Wilks)
    f, H, v = ga.frf.freq_hz, np.asarray(ga.frf.H), np.asarray(ga.frf.variance)
    G = zoh_frequency_response(_truth(sw), 2 * np.pi * f, float(q["sampling_hz"]))
    chi2_truth = float(np.sum(2 * np.abs(H - G) ** 2 / v))
    assert 0 <= chi2_truth - q["chi2"] <= scipy.stats.chi2.ppf(0.999, len(ga.params))


@pytest.mark.filterwarnings("ignore::dualdob.errors.DualdobWarning")
@pytest.mark.parametrize("spec, nested, sampling", [("rational:3/2+delay", "modes:0+spring+lag+delay", "auto"),
                                                    ("rational:3/2", "paper", "none"),
                                                    ("rational:3/2+delay", "modes:0+spring+lag+delay", "none")])
def test_rational_32_no_worse_than_the_paper_form_it_holds(demo, spec, nested, sampling):
    """The oracle: the paper's form (its own fit and starts) is a special case of the rational of
    the same orders, so the rational's global minimum has a chi2 no larger."""
    sw, frfs, _ = demo
    ga = identify(sw, frfs=frfs, ga_form=spec, gp_form="lag2", sampling=sampling).model.Ga
    ref = identify(sw, frfs=frfs, ga_form=nested, gp_form="lag2", sampling=sampling).model.Ga
    a = ga.quality["acceptance"]
    assert a["accepted"] and np.all(ga.tf.poles().real < 0), a
    # both minima are converged to the solver's ftol (1e-14 relative); 1e-9 covers that with margin
    assert ga.quality["chi2"] <= ref.quality["chi2"] * (1 + 1e-9), (ga.quality["chi2"], ref.quality["chi2"])
    # the fit is as good as the structure allows: through the hold or with the dead time the
    # model holds the data (fit > 99 %); without either the hold's phase limits it as it limits the paper form
    # (fit % weighs the lines otherwise than chi2: 0.3 points, 10x the +0.03 measured here)
    assert a["fit_percent"] > (99 if "delay" in spec else ref.quality["acceptance"]["fit_percent"] - 0.3)


def test_cli_rational_32_writes_the_model(demo, tmp_path):
    out = tmp_path / "m.json"
    r = run_cli("identify", str(demo[2]), "--ga-form", "rational:3/2", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert out.exists()
