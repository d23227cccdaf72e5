"""``identify``: FRFs of a sweep file, fits of ``Ga~`` and ``Gp~``, the velocity cross-check.

Cross-check: the velocity-loop object predicted from the fitted ``Ga~`` and the platform's
``Ca``, ``Cv``, ``w/v = (Ga~ Ca Cv / s) / (1 + Ga~ Ca + Ga~ Ca Cv / s)``, is compared with the
measured ``/velocity`` FRF on the lines whose own relative noise is below a third of the
tolerance. The statistic is the largest relative difference ``|pred - meas| / |meas|``; past
``crosscheck_tol`` (default 0.10: about 0.8 dB or 5.7 degrees) a warning says so. It tests
the acceleration fit against an independent experiment, and the platform file's controllers
against the hardware.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from dualdob.errors import collect_warnings
from dualdob.modelfile import ModelFile
from dualdob.sweepfile import SweepFile
from dualdob.velocity import velocity_object

from .errors import IdentificationError
from .fit import clean_json, fit_ga
from .frf import FRFEstimate, estimate_frf
from .gpform import fit_gp_form
from .plausibility import LIKELY_CAUSE, implausibility

_log = logging.getLogger(__name__)

__all__ = ["Identification", "CrossCheck", "identify", "cross_check"]


@dataclass(frozen=True)
class CrossCheck:
    """Predicted vs measured velocity object.

    Attributes
    ----------
    freq_hz : ndarray
        Lines compared [Hz].
    predicted, measured : ndarray
    max_rel_error : float
    rms_rel_error : float
    worst_freq_hz : float
    tolerance : float
    ok : bool
    """

    freq_hz: np.ndarray
    predicted: np.ndarray
    measured: np.ndarray
    max_rel_error: float
    rms_rel_error: float
    worst_freq_hz: float
    tolerance: float
    ok: bool

    def to_json(self) -> dict[str, Any]:
        return {"max_rel_error": self.max_rel_error, "rms_rel_error": self.rms_rel_error,
                "worst_freq_hz": self.worst_freq_hz, "tolerance": self.tolerance, "ok": self.ok,
                "n_lines": int(self.freq_hz.size),
                "statistic": "max |pred - meas| / |meas| over velocity lines with relative noise < tol/3"}


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    model : ModelFile
        What ``model.json`` holds.
    frf : dict of str to FRFEstimate
        The nonparametric estimate of each experiment.
    warnings : list of str
    cross_check : CrossCheck or None
    truth_check : dict
        When the sweep carries ``/truth``: per ``Ga`` parameter the relative error and whether
        the 95 % interval covers the truth.
    """

    model: ModelFile
    frf: Mapping[str, FRFEstimate]
    warnings: list[str] = field(default_factory=list)
    cross_check: CrossCheck | None = None
    truth_check: Mapping[str, Any] = field(default_factory=dict)


def cross_check(Ga: Any, Ca: Any, Cv: Any, velocity: FRFEstimate, *, tol: float = 0.10) -> CrossCheck | None:
    """Compare the velocity object predicted from ``Ga`` (a Rational) with the measured one."""
    f = np.asarray(velocity.freq_hz, float)
    H = np.asarray(velocity.H, complex)
    if velocity.variance is not None:
        good = np.sqrt(velocity.variance) / np.abs(H) < tol / 3
    else:
        good = np.ones(f.size, bool)
    if not good.any():
        return None
    pred = velocity_object(Ga, Ca, Cv).freqresp(2 * np.pi * f[good])
    rel = np.abs(pred - H[good]) / np.abs(H[good])
    k = int(np.argmax(rel))
    return CrossCheck(f[good], pred, H[good], float(rel[k]), float(np.sqrt(np.mean(rel**2))), float(f[good][k]),
                      float(tol), bool(rel[k] <= tol))


def identify(sweep: SweepFile, *, platform: Any = None, band_ga_hz: tuple[float, float] | None = None,
             band_gp_hz: tuple[float, float] | None = None, fit_gain: bool = False, fit_delay: bool = False,
             fix_ta_s: float | None = None, sampling: str = "auto", coherence_min: float = 0.5,
             period_samples: int | None = None, crosscheck_tol: float = 0.10, nperseg: int | None = None,
             assumptions: Mapping[str, Any] | None = None, gp_form: str = "lag2", force: bool = False,
             frfs: Mapping[str, FRFEstimate] | None = None) -> Identification:
    """Identify ``Ga~`` (from ``/acceleration``) and ``Gp~`` (from ``/velocity``) of a sweep.

    Parameters
    ----------
    sweep : SweepFile
        From :func:`dualdob.sweepfile.read_sweep` or a reader of this package.
    platform : Platform, optional
        Gives ``Ca``, ``Cv`` for the cross-check.
    band_ga_hz, band_gp_hz : (float, float), optional
        Fit bands [Hz].
    fit_gain, fit_delay : bool
        Fit ``K`` and a dead time in ``Gp~``.
    fix_ta_s : float, optional
        Fix ``Ta`` [s].
    sampling : {"auto", "zoh", "none"}
        ``zoh``: fit the zero-order-hold sampled response of ``Ga~`` at the experiment's ``fs``
        (DAC-driven plant, sampled accelerometer); ``none``: the continuous ``Ga~(j w)``;
        ``auto``: ``zoh`` when the FRF comes from time series, ``none`` for FRF input (the
        command line passes ``none`` for text time series unless ``--sampling zoh``: their hold
        is unknown).
    coherence_min, period_samples, nperseg : see :func:`estimate_frf`.
    crosscheck_tol : float
        Largest relative disagreement of the cross-check before a warning.
    assumptions : mapping, optional
        Recorded in ``diagnostics`` (e.g. an assumed sample rate).
    gp_form : {"lag2", "resonant", "auto"}
        Form of ``Gp~`` (:mod:`dualdob.sysid.gpform`).
    force : bool
        Keep a fit that :func:`~dualdob.sysid.plausibility.implausibility` refuses, with its
        reasons as warnings (``diagnostics["forced"]``).
    frfs : mapping, optional
        FRF estimates to fit instead of estimating them from ``sweep`` (e.g. merged experiments,
        :func:`dualdob.sysid.merge.merge_frfs`); ``sweep`` then only gives the sampling rate,
        truth and source.

    Raises
    ------
    IdentificationError
        No experiment to fit, a fit that the data cannot support, or (without ``force``) an
        implausible fit, with the likely cause.
    """
    if sampling not in ("auto", "zoh", "none"):
        raise IdentificationError(f"sampling must be auto, zoh or none, not {sampling!r}")
    warns: list[str] = []
    if frfs is None:
        frfs = {}
        for name, e in sweep.experiments.items():
            frfs[name] = estimate_frf(e, coherence_min=coherence_min, period_samples=period_samples, nperseg=nperseg)
            _log.info("%s: %s FRF, %d lines, %d excluded", name, frfs[name].method, frfs[name].freq_hz.size,
                      len(frfs[name].excluded))
    frfs = dict(frfs)
    if not frfs:
        raise IdentificationError(f"{sweep.source}: no experiment to identify")
    ga = gp = None
    diag: dict[str, Any] = {"frf": {}, "assumptions": dict(assumptions or {})}
    for name, E in frfs.items():
        diag["frf"][name] = {"method": E.method, "n_lines": int(E.freq_hz.size), "n_excluded": len(E.excluded),
                             "notes": list(E.notes)}
    if "acceleration" in frfs:
        e = sweep.experiments["acceleration"]
        from_ts = e.input is not None and e.fs_hz is not None and frfs["acceleration"].method not in ("file", "merged")
        use_zoh = sampling == "zoh" or (sampling == "auto" and from_ts)
        if use_zoh and not e.fs_hz:
            raise IdentificationError("--sampling zoh needs the rate the acceleration data were sampled at; pass --fs HZ")
        with collect_warnings() as got:
            ga = fit_ga(frfs["acceleration"], band_hz=band_ga_hz, fixed=None if fix_ta_s is None else {"Ta": fix_ta_s},
                        sampling_hz=float(e.fs_hz) if use_zoh else None)
        warns += got
    if ga is not None:
        _log.info("Ga fit: %s", ", ".join(f"{k}={p.value:.6g}" for k, p in ga.params.items()))
    if "velocity" in frfs:
        with collect_warnings() as got:
            gp = fit_gp_form(frfs["velocity"], form=gp_form, fit_gain=fit_gain, fit_delay=fit_delay, band_hz=band_gp_hz)
        warns += got
    forced: list[str] = []
    for nm, m, exp in (("Ga", ga, "acceleration"), ("Gp", gp, "velocity")):
        if m is None:
            continue
        why = implausibility(nm, m, exp)
        hint = ""
        if nm == "Gp" and gp_form == "lag2":
            hint = "; if the data are right, the lag form (real poles only) may be what fails: try --gp-form auto"
        elif nm == "Ga" and not m.quality.get("sampling_hz") and sweep.experiments["acceleration"].fs_hz:
            hint = ("; if the data are right and were sampled with the input held by a DAC, fit through the hold: "
                    "--sampling zoh")
        if why and not force:
            raise IdentificationError(f"{'; '.join(why)}; {LIKELY_CAUSE}{hint}; --force writes the model anyway")
        forced += why
    if forced:
        warns.extend(f"{w} (written because of --force; {LIKELY_CAUSE})" for w in forced)
        diag["forced"] = forced
    cc = None
    if platform is not None and ga is not None and "velocity" in frfs:
        cc = cross_check(ga.tf, platform.Ca, platform.Cv, frfs["velocity"], tol=crosscheck_tol)
        if cc is not None and not cc.ok:
            warns.append(f"cross-check: the velocity object predicted from Ga~ and the platform's Ca, Cv differs from the "
                         f"measured one by {100 * cc.max_rel_error:.1f} % at {cc.worst_freq_hz:.3g} Hz "
                         f"(tolerance {100 * crosscheck_tol:.0f} %); check the platform file's controllers or the Ga fit")
        if cc is not None:
            diag["cross_check"] = cc.to_json()
    truth: dict[str, Any] = {}
    if ga is not None and sweep.truth:
        for k in ("Ka", "wn", "xi", "Ta"):
            if k in sweep.truth and isinstance(sweep.truth[k], (int, float)):
                t = float(sweep.truth[k])
                p = ga.params[k]
                truth[k] = {"truth": t, "estimate": p.value, "rel_error": (p.value - t) / t if t else None,
                            "covered": None if p.ci95 is None else bool(p.ci95[0] <= t <= p.ci95[1])}
        if truth:
            diag["truth_check"] = truth
    diag["warnings"] = list(warns)
    model = ModelFile(Ga=ga, Gp=gp, source=sweep.source, diagnostics=clean_json(diag))
    return Identification(model=model, frf=frfs, warnings=warns, cross_check=cc, truth_check=truth)
