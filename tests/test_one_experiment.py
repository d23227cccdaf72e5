"""A rig with one experiment: ``tune`` on a model.json that holds ``Ga~`` only.

The tuner derives ``Gp~`` from ``Ga~`` and the platform's ``Ca``, ``Cv`` (the identifier's
``derived`` form, :func:`dualdob.velocity.derived_gp`) and says so. Oracles: python-control's
closed velocity loop for the derived ``Gp~``, and the tune with that ``Gp~`` written into the
model file explicitly for the design.
"""

from __future__ import annotations

import json
from dataclasses import replace

import control
import numpy as np
import pytest

from dualdob.loops.algebra import hz_to_rad
from dualdob.modelfile import FittedModel, ModelFile, platform_stamp, write_model
from dualdob.platform import load_platform, reference_platform_path
from dualdob.velocity import derived_gp

from .conftest import run_cli_inprocess as run_cli

GIMBAL = reference_platform_path().with_name("gimbal_platform.toml")
PLATFORMS = {"reference": None, "gimbal": GIMBAL}


def _ga_only_model(platform) -> ModelFile:
    """A model file of the platform's own ``Ga~`` and no ``Gp~``, stamped with the platform."""
    ga = FittedModel(form="the platform's Ga~", params={}, tf=platform.Ga_model)
    return ModelFile(Ga=ga, Gp=None, source="one experiment", path="", platform=platform_stamp(platform))


@pytest.mark.parametrize("name", PLATFORMS)
def test_derived_gp_is_the_velocity_loop_closed_by_python_control(name):
    P = load_platform(PLATFORMS[name])
    tf = lambda r: control.tf(r.num, r.den)  # noqa: E731
    s = control.tf("s")
    acc = control.feedback(tf(P.Ga_model) * tf(P.Ca), 1)         # r_a -> a, acceleration loop closed
    gp = control.feedback(tf(P.Cv) * acc / s, 1) / s               # v -> w closed, then integrated
    w = hz_to_rad(np.geomspace(0.1, P.rates.nyquist_hz, 300))
    mine = derived_gp(P.Ga_model, P.Ca, P.Cv).freqresp(w)
    # both are double-precision polynomial algebra of degree <= 10: measured 7e-16 relative on both
    # platforms; 1e-10 leaves a margin of 1e5 and still catches any wrong term of the loop
    np.testing.assert_allclose(mine, gp(1j * w), rtol=1e-10)


@pytest.mark.parametrize("name", PLATFORMS)
def test_tune_on_ga_only_derives_gp_and_matches_the_explicit_tune(tmp_path, name):
    path = PLATFORMS[name]
    P = load_platform(path)
    plat = [] if path is None else ["--platform", str(path)]
    mf = _ga_only_model(P)
    explicit = replace(mf, Gp=FittedModel(form="derived, written out", params={},
                                          tf=derived_gp(P.Ga_model, P.Ca, P.Cv)))
    runs = {}
    for key, m in (("ga_only", mf), ("explicit", explicit)):
        write_model(tmp_path / f"{key}.json", m)
        out = tmp_path / f"{key}_design.json"
        r = run_cli("tune", "--model", str(tmp_path / f"{key}.json"), *plat, "--starts", "1", "--certificate", "kkt",
                    "-o", str(out))
        assert r.returncode == 0, r.stderr
        runs[key] = (r, json.loads(out.read_text()))
    (r1, d1), (r2, d2) = runs["ga_only"], runs["explicit"]
    said = [ln for ln in r1.stdout.splitlines() if ln.startswith("Gp~ derived from")]
    assert len(said) == 1 and f"platform '{P.name}'" in said[0] and "holds no Gp model" in said[0]
    assert "Gp~ derived" not in r2.stdout and "notes" not in d2["models"]
    assert d1["models"]["notes"] == said
    # one derivation, one tuner: the same models in, the same design out, to the last bit
    assert d1["models"]["Gp"] == d2["models"]["Gp"]
    for k in ("Cfa", "Cfp"):
        assert d1[k]["num"] == d2[k]["num"] and d1[k]["den"] == d2[k]["den"]
    assert d1["objective"]["band_average_db"] == d2["objective"]["band_average_db"] < 0


def test_model_without_ga_is_still_refused(tmp_path):
    P = load_platform()
    gp = FittedModel(form="the platform's Gp~", params={}, tf=P.Gp_model)
    write_model(tmp_path / "m.json", ModelFile(Ga=None, Gp=gp, platform=platform_stamp(P)))
    r = run_cli("tune", "--model", str(tmp_path / "m.json"), "-o", str(tmp_path / "d.json"))
    assert r.returncode == 2 and not (tmp_path / "d.json").exists()
    assert r.stderr.startswith("dualdob: error: ") and "holds no Ga model" in r.stderr and r.stderr.count("\n") == 1
