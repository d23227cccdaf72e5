"""The kernel's two engines (interpreted plain Python, numba-compiled) and the lazy package.

Oracle: the compiled kernel (:mod:`dualdob.sim.compiled`) against the same source interpreted
(:mod:`dualdob.sim.kernel`); they must agree bit for bit (tolerance 0), on the monodromy
matrix and on a nonlinear simulation chunk (noise, saturation, quantisation).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from dualdob.errors import SpecificationError
from dualdob.lti import Rational
from dualdob.platform import Design, Rates
from dualdob.sim import stability as stab
from dualdob.sim.kernel import N_OUT
from dualdob.sim.loop import build_loop, noise_sequences

from .conftest import ga_form


def _other_design() -> Design:
    """Another notch (25 Hz, xi 0.5) and another Cfp (Ep = 0.3 (0.0333 s + 1)/(0.01 s + 1))."""
    w, xi = 2 * np.pi * 25.0, 0.5
    cfa = Rational(np.array([4.0, 1200.0]), np.array([1.0, 2 * xi * w, w * w]))
    cfp = Rational(np.array([0.7, 0.0]), np.array([0.01, 1.0]))
    return Design(name="other", Cfa=cfa, Cfp=cfp)


def _cases(platform):
    other = platform.with_changes(Ga=ga_form(3.439 / 1720 * 1.3, 2 * np.pi * 8, 0.2, 5e-4),
                                  rates=Rates(fast_hz=4000.0, ccd_hz=200.0, ccd_latency_frames=1),
                                  model_delay_frames=1)
    no_delay = platform.with_changes(model_delay_frames=0)  # the algebraic Cfp Gp~ branch
    paper = platform.design("paper")
    return {
        "reference/paper/dual_dob": (platform, paper, "dual_dob"),
        "reference/paper/acc_dob": (platform, paper, "acc_dob"),
        "reference/no_dob": (platform, None, "no_dob"),
        "reference/other/dual_dob": (platform, _other_design(), "dual_dob"),
        "4k-200-lat1/paper/dual_dob": (other, paper, "dual_dob"),
        "4k-200-lat1/other/acc_dob": (other, _other_design(), "acc_dob"),
        "model-delay-0/paper/dual_dob": (no_delay, paper, "dual_dob"),
    }


CASE_NAMES = ["reference/paper/dual_dob", "reference/paper/acc_dob", "reference/no_dob", "reference/other/dual_dob",
              "4k-200-lat1/paper/dual_dob", "4k-200-lat1/other/acc_dob", "model-delay-0/paper/dual_dob"]


@pytest.mark.parametrize("case", CASE_NAMES)
def test_interpreted_monodromy_equals_compiled(platform, case):
    plat, design, structure = _cases(platform)[case]
    setup = build_loop(plat, design, structure=structure)
    Mi = stab.monodromy_matrix(setup, engine="interpreted")
    Mc = stab.monodromy_matrix(setup, engine="compiled")
    assert Mi.shape == (stab.active_states(setup).size,) * 2
    assert np.all(np.isfinite(Mi)) and np.abs(Mi).max() > 0.5  # a real matrix, not zeros
    np.testing.assert_array_equal(Mi, Mc)
    ri = stab.multirate_stability(plat, design, structure=structure, engine="interpreted")
    rc = stab.multirate_stability(plat, design, structure=structure, engine="compiled")
    assert ri.spectral_radius == rc.spectral_radius and ri.stable == rc.stable
    assert (ri.engine, rc.engine) == ("interpreted", "compiled")
    # the verdict's description does not depend on the engine (design.json stays the same
    # whatever ran before in the process)
    assert ri.method == rc.method


def test_interpreted_kernel_equals_compiled_nonlinear(platform):
    """The one source holds beyond the linear loop: noise, disturbance, saturation and ADC/DAC
    rounding over 10 frames give the same outputs and final state bit for bit."""
    from dualdob.sim.compiled import run_loop as compiled

    setup = build_loop(platform, platform.design("paper"), saturation=True, quantization=True)
    N = 10 * setup.ratio
    t = np.arange(N) / setup.fast_hz
    thd, wd, ad = 0.01 * np.sin(20 * t), 0.2 * np.cos(20 * t), -4.0 * np.sin(20 * t)
    na, nw, nth = noise_sequences(platform, N, 3)
    p = setup.plant
    results = []
    for run in (compiled, stab._run_interpreted):
        xs = np.random.default_rng(0).standard_normal(setup.n_state) * 1e-4
        out = np.empty((N, N_OUT))
        run(p.Ad, p.Bd, p.cvec, setup.iparams, setup.fparams, setup.sos, setup.fsec, setup.foff, xs, 0,
            thd, wd, ad, na, nw, nth, np.zeros(N), np.zeros(N), out)
        results.append((out, xs))
    (oc, xc), (oi, xi) = results
    assert np.ptp(oc[:, 1]) > 0  # the command moved
    np.testing.assert_array_equal(oc, oi)
    np.testing.assert_array_equal(xc, xi)


def test_auto_engine_rule(platform, monkeypatch):
    setup = build_loop(platform, platform.design("paper"))
    work = stab.active_states(setup).size * setup.ratio
    assert work == 1500
    monkeypatch.setattr(stab, "_compiled_loaded", lambda: False)
    monkeypatch.setattr(stab, "_interpreted_steps", 0)
    assert stab.choose_engine(setup) == "interpreted"
    # 20 kHz / 20 Hz: 1000 fast steps a frame, ~30000 steps of work -> over the budget
    big = build_loop(platform.with_changes(rates=Rates(fast_hz=20000.0, ccd_hz=20.0, ccd_latency_frames=2)),
                     platform.design("paper"))
    assert stab.active_states(big).size * big.ratio > stab.AUTO_INTERPRET_BUDGET
    assert stab.choose_engine(big) == "compiled"
    # the budget is per process: repeated small checks switch to the compiled kernel
    used = []
    for _ in range(14):
        used.append(stab.multirate_stability(platform, platform.design("paper")).engine)
    n_interp = stab.AUTO_INTERPRET_BUDGET // work
    assert used[:n_interp] == ["interpreted"] * n_interp and set(used[n_interp:]) == {"compiled"}
    monkeypatch.setattr(stab, "_compiled_loaded", lambda: True)
    monkeypatch.setattr(stab, "_interpreted_steps", 0)
    assert stab.choose_engine(setup) == "compiled"
    assert stab.choose_engine(setup, "interpreted") == "interpreted"
    with pytest.raises(SpecificationError, match="engine 'jit' is unknown"):
        stab.choose_engine(setup, "jit")


_NO_NUMBA = """
import json, sys
import dualdob.sim.stability
from dualdob.platform import load_platform
from dualdob.sim import multirate_stability
p = load_platform()
r = multirate_stability(p, p.design("paper"))
from dualdob.tuning.optimize import check_stability
ok, det = check_stability(p, p.design("paper"), continuous=False)
print(json.dumps({"engine": r.engine, "rho": r.spectral_radius, "ok": ok, "method": det["method"],
                  "loaded": sorted(m for m in ("numba", "control", "dualdob.sim.compiled",
                                               "dualdob.sim.experiments", "dualdob.sim.verify") if m in sys.modules)}))
"""


def test_stability_check_imports_no_numba():
    r = subprocess.run([sys.executable, "-c", _NO_NUMBA], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["loaded"] == [], out["loaded"]
    assert out["engine"] == "interpreted" and out["ok"] and "simulation kernel" in out["method"]
    # docs/simulator.md quotes rho = 0.997470 (6 decimals): 1e-6 is one unit of the last digit;
    # measured 5.8e-9 off
    assert out["rho"] == pytest.approx(0.997470, abs=1e-6)


_CACHE = """
import json
from dualdob.platform import load_platform
from dualdob.sim import simulate
from dualdob.sim.compiled import run_loop
p = load_platform()
simulate(p, p.design("paper"), structure="dual_dob", duration_s=0.02, noise=False)
s = run_loop.stats
print(json.dumps({"hits": sum(s.cache_hits.values()), "misses": sum(s.cache_misses.values())}))
"""


def test_compiled_kernel_is_cached_across_processes():
    """The jitted kernel built from the plain source caches: a second process loads, not compiles."""
    for _ in range(2):  # a process may compile (stale cache, or none yet); the next one must hit
        r = subprocess.run([sys.executable, "-c", _CACHE], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        if json.loads(r.stdout)["misses"] == 0:
            break     # this process already found the cache an earlier one wrote (this suite's, as a rule)
    assert json.loads(r.stdout) == {"hits": 1, "misses": 0}


def test_lazy_package_public_names():
    import dualdob.sim as sim
    import dualdob.sim.verify  # noqa: F401 -- the submodule of the same name as the function
    from dualdob.sim import verify
    from dualdob.sim.verify import verify as verify_fn

    assert verify is verify_fn and sim.verify is verify_fn and callable(verify)
    for name in sim.__all__:
        assert getattr(sim, name) is not None, name
    assert set(sim.__all__) <= set(dir(sim))
    from dualdob.sim import STRUCTURES, simulate  # noqa: F401
    assert STRUCTURES == ("no_dob", "acc_dob", "dual_dob")
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        sim.nope  # noqa: B018
