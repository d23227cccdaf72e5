"""The refusal's hints, each present only when its premise holds: the hold (divided out of converted
lines, or not fitted through), the likely cause (columns, experiment, units: only when the slope
test did not confirm the declared quantity), the lines a structure needs, and ``auto`` never
choosing or suggesting an unstable structure."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dualdob.cli.optionnames import option_namer
from dualdob.errors import reworded
from dualdob.lti import Rational
from dualdob.sweepfile import FRFData, SweepFile
from dualdob.sysid import identify
from dualdob.sysid.errors import IdentificationError
from dualdob.sysid.gaform import choose, fit_ga_form
from dualdob.sysid.plausibility import LIKELY_CAUSE
from dualdob.sysid.quantity import output_quantity
from dualdob.sysid.structures import parse_structure, rational_from_params
from dualdob.sysid.synthetic import stepped_sine

ZOH_HINT = "--sampling zoh"
UNDIVIDED_HINT = "fit them undivided: --sampling none"
#: The likely cause as identify words it (the refusals below are rendered so)
LIKELY_CAUSE_FLAGS = LIKELY_CAUSE.render(option_namer(("identify",)))


@pytest.fixture(scope="module")
def unheld_angle() -> SweepFile:
    """A two-mass plant's angle measured with an input that is not held (the steady-state response to
    the sampled sine: no hold), 20-600 Hz at fs = 2 kHz, where the hold's kernel has a phase of up to
    w T / 2 = 0.94 rad."""
    ga = rational_from_params(parse_structure("modes:1"), np.array([50.0, 2 * np.pi * 150, 0.05, 2 * np.pi * 250, 0.04]))
    ang = Rational(ga.num, np.polymul(ga.den, [1.0, 0.0, 0.0]))
    e = stepped_sine(ang, "acceleration", np.geomspace(20, 600, 40), fs_hz=2000.0, method="steady", settle_s=0.0,
                     min_window_s=0.1, noise_sd=1e-6, seed=3)
    return SweepFile({"acceleration": e})


def _refusal(sw: SweepFile, **kw) -> str:
    """The refusal as ``dualdob identify`` words it (the API reads the fields: ``sampling zoh``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(IdentificationError) as exc:
            identify(sw, hold_known=False, **kw)
    assert "--sampling" not in str(exc.value)
    return exc.value.render(option_namer(("identify",)))


def test_hold_divided_lines_suggest_no_hold_not_zoh(unheld_angle):
    # auto: the band reaches fs/20, so the converted angle lines are divided by the hold's kernel
    msg = _refusal(unheld_angle, outputs={"acceleration": output_quantity("angle")}, ga_form="modes:1")
    assert UNDIVIDED_HINT in msg and ZOH_HINT not in msg, msg
    # the slope test confirmed the declared angle: columns, experiment and units are not blamed
    assert LIKELY_CAUSE_FLAGS not in msg
    # and the remedy named is the right one: undivided, the same structure is accepted
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ok = identify(unheld_angle, outputs={"acceleration": output_quantity("angle")}, ga_form="modes:1",
                      hold_known=False, sampling="none")
    assert ok.model.Ga.quality["acceptance"]["accepted"]


def test_continuous_fit_of_sampled_lines_suggests_zoh(unheld_angle):
    # fitted as continuous and not divided by the hold: fitting through it is the suggestion
    msg = _refusal(unheld_angle, outputs={"acceleration": output_quantity("angle")}, ga_form="modes:0+spring+lag",
                   sampling="none")
    assert ZOH_HINT in msg and UNDIVIDED_HINT not in msg, msg
    assert LIKELY_CAUSE_FLAGS not in msg


def test_likely_cause_named_when_the_slope_test_does_not_confirm(unheld_angle):
    # the angle declared as acceleration: the slope test refuses; forced, the fit's warnings blame the data
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        r = identify(unheld_angle, hold_known=False, ga_form="rational:4/4", force=True, sampling="none")
    assert any(LIKELY_CAUSE in w for w in r.warnings), r.warnings
    # the refusal forced past keeps its options: field names in the API, identify's flags where a command
    # (identify, or report and demo, which show model.json too) renders it
    refusal = next(w for w in r.model.diagnostics["forced"] if "declare it with" in w)
    assert "declare it with quantity angle (or check experiment" in refusal, refusal
    for path in (("identify",), ("report",)):
        shown = reworded(refusal, option_namer(path))
        assert "declare it with --output-quantity angle (or check --experiment" in shown, (path, shown)
    # declared right and forced past a refusal: the warnings do not blame columns or units
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        r = identify(unheld_angle, outputs={"acceleration": output_quantity("angle")}, hold_known=False,
                     ga_form="modes:1", force=True)
    assert r.model.diagnostics["forced"] and not any(LIKELY_CAUSE in w for w in r.warnings), r.warnings


def test_few_lines_name_the_structure_and_the_way_out():
    f = np.geomspace(1, 100, 10)
    data = FRFData(f, np.ones(f.size, complex), None, np.full(f.size, 1e-4))
    # 25 parameters need 2 L > 25 real values: 13 lines
    # the API reads identify's field; identify words it --band-ga
    with pytest.raises(IdentificationError, match=r"rational:12/12 needs >= 13 lines in the band; there are 10 usable "
                                                  r"lines in 1-100 Hz .*widen band_ga_hz or lower the order") as ei:
        fit_ga_form(data, form="rational:12/12", band_hz=(1.0, 100.0))
    assert ei.value.render(option_namer(("identify",))).endswith("widen --band-ga or lower the order")
    with pytest.raises(IdentificationError, match=r"rational:12/12 needs >= 13 lines.*measure more lines or lower"):
        fit_ga_form(data, form="rational:12/12")


def test_auto_never_chooses_an_unstable_structure():
    """With no structure accepted, the choice is among the stable fits, whatever their criterion."""
    from dataclasses import replace

    from dualdob.sysid.acceptance import Acceptance

    f = np.geomspace(10, 100, 30)
    stable = fit_ga_form(FRFData(f, 30 / (30 + 1j * f), None, np.full(30, 1e-6)), form="rational:1/0")
    assert stable.tf.poles().real.max() < 0
    # the same fit with its pole mirrored into the right half-plane, given the smaller criterion
    unstable = replace(stable, tf=Rational(stable.tf.num, stable.tf.den * np.array([1.0, -1.0])),
                       quality={**stable.quality, "chi2": 1.0})
    worse = replace(stable, quality={**stable.quality, "chi2": 1e9})
    refused = Acceptance(50.0, 0.5, 0.5, False, ("refused",))
    k, rec = choose([("rational:1/0", unstable, refused), ("rational:1/0 ", worse, refused)], None, "Ga")
    assert k == 1 and rec["tried"][0]["stable"] is False and "unstable, passed over: rational:1/0" in rec["why"]
