"""The platform description: true plant, models, loop controllers, rates, sensor noise.

A platform file is TOML (human-editable; the bundled reference is
``dualdob/data/reference_platform.toml``, documented in the README). :func:`load_platform` reads
and validates it into a frozen :class:`Platform`; every error names the file and key.

Transfer functions are tables ``{num = [...], den = [...]}`` in descending powers of s,
with an optional ``scale`` that multiplies the numerator (used for the gyro scale factor
of the velocity controller, DESIGN.md §3).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from .errors import PlatformFileError
from .lti import Rational, parse_rational

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Rates",
    "SensorNoise",
    "Actuator",
    "Design",
    "Platform",
    "load_platform",
    "reference_platform_path",
    "controllers_hash",
    "check_block",
    "check_rates",
]


@dataclass(frozen=True)
class Rates:
    """Loop and sensor rates.

    Attributes
    ----------
    fast_hz : float
        Rate of the accelerometer, gyro, Ca, Cv, Cfa and the acceleration DOB [Hz].
    ccd_hz : float
        CCD frame rate; rate of Cp, Cfp and the position DOB [Hz].
    ccd_latency_frames : int
        CCD latency in whole frames; the line-of-sight delay is ``ccd_latency_frames / ccd_hz``.
    """

    fast_hz: float
    ccd_hz: float
    ccd_latency_frames: int

    @property
    def ratio(self) -> int:
        """Fast samples per CCD frame."""
        return int(round(self.fast_hz / self.ccd_hz))

    @property
    def nyquist_hz(self) -> float:
        """Nyquist frequency of the fast rate [Hz]: the highest frequency the fast loops see."""
        return self.fast_hz / 2


@dataclass(frozen=True)
class SensorNoise:
    """Sensor noise model (datasheet-like units).

    Attributes
    ----------
    accel_noise_density : float
        Accelerometer white noise density [(rad/s^2)/sqrt(Hz)].
    accel_bias_instability : float
        Accelerometer bias random walk, the low-frequency drift [(rad/s^2)/sqrt(s)].
    gyro_arw : float
        Gyro angle random walk, i.e. white rate noise density [(rad/s)/sqrt(Hz)].
    gyro_bias_instability : float
        Gyro bias random walk [(rad/s)/sqrt(s)].
    ccd_noise_rms : float
        CCD centroid noise per frame [rad rms].
    """

    accel_noise_density: float
    accel_bias_instability: float
    gyro_arw: float
    gyro_bias_instability: float
    ccd_noise_rms: float


@dataclass(frozen=True)
class Actuator:
    """Optional actuator and converter limits.

    Attributes
    ----------
    saturation_v : float
        Command saturation ``|u| <= saturation_v`` [V]; ``inf`` for none.
    dac_bits : int
        DAC resolution over ``[-saturation_v, saturation_v]``; 0 for none.
    adc_bits : int
        Sensor ADC resolution; 0 for none.
    """

    saturation_v: float = math.inf
    dac_bits: int = 0
    adc_bits: int = 0


@dataclass(frozen=True)
class Design:
    """A dual-DOB design: the compensators and (optionally) the models they were built on.

    Attributes
    ----------
    name : str
        Label (``"paper"`` for the paper's Eqs. 39-40).
    Cfa : Rational
        Acceleration-loop compensator, acting on the observed acceleration disturbance.
    Cfp : Rational
        Position-loop compensator, acting on the observed position disturbance.
    Ga_model, Gp_model : Rational or None
        Models ``Ga~`` and ``Gp~`` in the observers; ``None`` means the platform's.
    model_delay_s : float or None
        Model delay ``D~`` of the position observer [s]; ``None`` means the platform's.
    Ga_delay_s : float or None
        Dead time of the plant the design was tuned on [s] (``models.Ga_delay_s`` of a
        ``design.json``; a property of that plant, not of the observers); ``None``: not recorded.
    """

    name: str
    Cfa: Rational
    Cfp: Rational
    Ga_model: Rational | None = None
    Gp_model: Rational | None = None
    model_delay_s: float | None = None
    Ga_delay_s: float | None = None


@dataclass(frozen=True)
class Platform:
    """A stabilisation platform (true plant, observer models, controllers, rates, noise).

    Attributes
    ----------
    name : str
    Ga : Rational
        True acceleration object, command u [V] -> mirror acceleration [rad/s^2].
    Ga_model : Rational
        Model ``Ga~`` used by the acceleration DOB.
    Gp_model : Rational
        Model ``Gp~`` of the velocity-loop object (velocity command [rad/s] -> angle [rad]).
    model_delay_frames : int
        ``D~``: CCD frames of delay assumed by the position DOB.
    Ca, Cv, Cp : Rational
        Acceleration, velocity and position loop controllers (Cv includes its scale factor).
    rates : Rates
    noise : SensorNoise
    actuator : Actuator
    designs : dict of str to Design
        Named designs shipped with the platform (``"paper"``).
    source : str
        File the platform was read from.
    Ga_delay_s : float
        Dead time of the true plant itself [s], in series with ``Ga`` and the fast loop's hold
        (``[plant] Ga_delay_s``; the fitted delay of an identified ``Ga~``). The observer model
        ``Ga_model`` stays rational: the dead time is a plant property, seen by the loop algebra,
        the simulation and the stability test, and bounded by the small-gain rows.
    """

    name: str
    Ga: Rational
    Ga_model: Rational
    Gp_model: Rational
    model_delay_frames: int
    Ca: Rational
    Cv: Rational
    Cp: Rational
    rates: Rates
    noise: SensorNoise
    actuator: Actuator = field(default_factory=Actuator)
    designs: Mapping[str, Design] = field(default_factory=dict)
    source: str = ""
    Ga_delay_s: float = 0.0

    @property
    def delay_s(self) -> float:
        """Effective line-of-sight delay of the position loop, ``(latency + 1/2) / ccd_hz`` [s].

        The CCD latency in whole frames plus half a frame for the zero-order hold of the
        100 Hz position-loop output: the standard continuous-time equivalent of a
        sample-and-hold (a hold of period T has the phase of a delay T/2).
        """
        return (self.rates.ccd_latency_frames + 0.5) / self.rates.ccd_hz

    @property
    def model_delay_s(self) -> float:
        """Effective delay ``D~`` of the position observer, ``(frames + 1/2) / ccd_hz`` [s].

        The observer compares the CCD with ``Gp~`` driven by the held velocity command,
        so its model sees the same half-frame hold as the loop.
        """
        return (self.model_delay_frames + 0.5) / self.rates.ccd_hz

    @property
    def hold_delay_s(self) -> float:
        """Hold delay of the fast loop's actuator command, ``1 / (2 fast_hz)`` [s]."""
        return 0.5 / self.rates.fast_hz

    def design(self, name: str) -> Design:
        """A named design of this platform.

        Raises
        ------
        PlatformFileError
            If the platform has no design of that name.
        """
        if name not in self.designs:
            known = ", ".join(sorted(self.designs)) or "none"
            raise PlatformFileError(
                f"{self.source or 'platform'}: no design named '{name}' (known: {known}); "
                f"pass a design.json path or add a [designs.{name}] table"
            )
        return self.designs[name]

    def with_changes(self, **changes: Any) -> "Platform":
        """A copy with fields replaced (e.g. another true plant for a robustness study)."""
        return replace(self, **changes)


def controllers_hash(platform: Platform) -> str:
    """A short hash of the platform's controllers Ca, Cv, Cp (16 hex digits of a sha256).

    What a model identified on the rig depends on (the velocity experiment runs through Ca and
    Cv; the position loop through Cp). Each block is normalised to a monic denominator and its
    coefficients rounded to 12 significant digits, so the same controller written in another
    way (scaled num and den, a ``scale`` key, an expression) hashes the same.

    Examples
    --------
    >>> controllers_hash(load_platform()) == controllers_hash(load_platform())
    True
    """
    doc = {}
    for name in ("Ca", "Cv", "Cp"):
        g = getattr(platform, name).normalized()
        doc[name] = [[float(f"{x:.12g}") for x in g.num], [float(f"{x:.12g}") for x in g.den]]
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def reference_platform_path() -> Path:
    """Path of the bundled reference platform file (DESIGN.md §3)."""
    return Path(str(resources.files("dualdob.data").joinpath("reference_platform.toml")))


# ---------------------------------------------------------------------------- loading
def _table(doc: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    val = doc.get(key)
    if not isinstance(val, Mapping):
        raise PlatformFileError(f"{where}: missing table [{key}]")
    return val


def _number(tab: Mapping[str, Any], key: str, where: str, *, positive: bool = True,
            allow_zero: bool = False, default: float | None = None) -> float:
    if key not in tab:
        if default is not None:
            return default
        raise PlatformFileError(f"{where}: missing key '{key}' (a number)")
    val = tab[key]
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        raise PlatformFileError(f"{where}.{key}: expected a number, got {val!r}")
    val = float(val)
    if math.isnan(val) or (positive and (val < 0 or (val == 0 and not allow_zero))):
        need = "a non-negative number" if allow_zero else "a positive number"
        raise PlatformFileError(f"{where}.{key}: expected {need}, got {val!r}")
    return val


def _integer(tab: Mapping[str, Any], key: str, where: str, *, minimum: int = 0, default: int | None = None) -> int:
    if key not in tab:
        if default is not None:
            return default
        raise PlatformFileError(f"{where}: missing key '{key}' (an integer)")
    val = tab[key]
    if isinstance(val, bool) or not isinstance(val, int) or val < minimum:
        raise PlatformFileError(f"{where}.{key}: expected an integer >= {minimum}, got {val!r}")
    return int(val)


def check_block(g: Rational, where: str, *, allow_origin: bool = False) -> Rational:
    """Refuse an unstable block (a single pole at s = 0 allowed with ``allow_origin``).

    Raises
    ------
    PlatformFileError
        Naming ``where`` and the offending pole.
    """
    p = g.poles()
    bad = p[p.real >= 0] if not allow_origin else p[(p.real >= 0) & (abs(p) > 1e-12)]
    if bad.size:
        raise PlatformFileError(
            f"{where}: unstable transfer function (pole at {bad[0]:.4g} rad/s); "
            "every block must have poles with negative real part"
            + (" (a single integrator at s = 0 is allowed here)" if allow_origin else "")
        )
    if allow_origin and int(sum(abs(p) <= 1e-12)) > 1:
        raise PlatformFileError(f"{where}: more than one pole at s = 0")
    return g


def check_rates(fast: float, ccd: float, latency_frames: int, where: str) -> Rates:
    """Rates of a multi-rate loop: ``ccd <= fast`` and ``fast / ccd`` a whole number.

    Raises
    ------
    PlatformFileError
    """
    if ccd > fast:
        raise PlatformFileError(f"{where}: ccd_hz ({ccd:g}) must not exceed fast_hz ({fast:g})")
    ratio = fast / ccd
    if abs(ratio - round(ratio)) > 1e-9:
        raise PlatformFileError(f"{where}: fast_hz / ccd_hz = {ratio:g} must be a whole number (multi-rate loop)")
    return Rates(fast, ccd, latency_frames)


def _tf(tab: Mapping[str, Any], key: str, where: str, *, stable: bool, allow_origin: bool = False,
        allow_zero: bool = False) -> Rational:
    if key not in tab:
        raise PlatformFileError(f"{where}: missing table [{where.split(': ')[-1]}.{key}] with num and den")
    try:
        g = parse_rational(tab[key], where=f"{where}.{key}")
    except ValueError as exc:
        raise PlatformFileError(str(exc)) from None
    if g.is_zero and not allow_zero:
        raise PlatformFileError(f"{where}.{key}: the numerator is identically zero")
    if stable:
        check_block(g, f"{where}.{key}", allow_origin=allow_origin)
    return g


def _parse_design(name: str, tab: Any, where: str) -> Design:
    if not isinstance(tab, Mapping):
        raise PlatformFileError(f"{where}: expected a table with Cfa and Cfp")
    cfa = _tf(tab, "Cfa", where, stable=True, allow_zero=True)
    cfp = _tf(tab, "Cfp", where, stable=True, allow_zero=True)
    return Design(name=name, Cfa=cfa, Cfp=cfp)


def load_platform(path: str | Path | None = None) -> Platform:
    """Read and validate a platform TOML file.

    Parameters
    ----------
    path : path-like, optional
        Platform file; the bundled reference platform when omitted.

    Returns
    -------
    Platform

    Raises
    ------
    PlatformFileError
        Missing file, TOML syntax error, missing key, non-numeric value, improper or
        unstable transfer function, non-positive rate, or inconsistent rates.
    """
    p = Path(path) if path is not None else reference_platform_path()
    src = str(p)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise PlatformFileError.on(None, f"{src}: platform file not found; pass {{platform}} with an existing TOML file") from None
    except OSError as exc:
        raise PlatformFileError(f"{src}: cannot read platform file ({exc.strerror})") from None
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise PlatformFileError(f"{src}: not a valid TOML file ({exc})") from None

    meta = doc.get("platform", {})
    name = str(meta.get("name", p.stem)) if isinstance(meta, Mapping) else p.stem

    rates_t = _table(doc, "rates", src)
    w = f"{src}: rates"
    fast = _number(rates_t, "fast_hz", w)
    ccd = _number(rates_t, "ccd_hz", w)
    lat = _integer(rates_t, "ccd_latency_frames", w)
    rates = check_rates(fast, ccd, lat, w)

    plant_t = _table(doc, "plant", src)
    Ga = _tf(plant_t, "Ga", f"{src}: plant", stable=True)
    ga_delay = _number(plant_t, "Ga_delay_s", f"{src}: plant", allow_zero=True, default=0.0)
    if not math.isfinite(ga_delay):
        raise PlatformFileError(f"{src}: plant.Ga_delay_s: expected a finite number of seconds, got {ga_delay!r}")
    model_t = _table(doc, "model", src)
    Ga_m = _tf(model_t, "Ga", f"{src}: model", stable=True)
    Gp_m = _tf(model_t, "Gp", f"{src}: model", stable=True, allow_origin=True)
    mdelay = _integer(model_t, "delay_frames", f"{src}: model", default=lat)
    ctl = _table(doc, "controllers", src)
    Ca = _tf(ctl, "Ca", f"{src}: controllers", stable=True)
    Cv = _tf(ctl, "Cv", f"{src}: controllers", stable=True, allow_origin=True)
    Cp = _tf(ctl, "Cp", f"{src}: controllers", stable=True, allow_origin=True)

    nt = _table(doc, "noise", src)
    wn_ = f"{src}: noise"
    acc = _table(nt, "accelerometer", wn_)
    gyr = _table(nt, "gyro", wn_)
    ccdn = _table(nt, "ccd", wn_)
    noise = SensorNoise(
        accel_noise_density=_number(acc, "noise_density", f"{wn_}.accelerometer", allow_zero=True),
        accel_bias_instability=_number(acc, "bias_random_walk", f"{wn_}.accelerometer", allow_zero=True),
        gyro_arw=_number(gyr, "angle_random_walk", f"{wn_}.gyro", allow_zero=True),
        gyro_bias_instability=_number(gyr, "bias_random_walk", f"{wn_}.gyro", allow_zero=True),
        ccd_noise_rms=_number(ccdn, "centroid_rms", f"{wn_}.ccd", allow_zero=True),
    )
    act_t = doc.get("actuator", {})
    if not isinstance(act_t, Mapping):
        raise PlatformFileError(f"{src}: [actuator] must be a table")
    actuator = Actuator(
        saturation_v=_number(act_t, "saturation_v", f"{src}: actuator", default=math.inf),
        dac_bits=_integer(act_t, "dac_bits", f"{src}: actuator", default=0),
        adc_bits=_integer(act_t, "adc_bits", f"{src}: actuator", default=0),
    )

    designs: dict[str, Design] = {}
    dtab = doc.get("designs", {})
    if not isinstance(dtab, Mapping):
        raise PlatformFileError(f"{src}: [designs] must be a table of named designs")
    for dname, dt in dtab.items():
        designs[dname] = _parse_design(dname, dt, f"{src}: designs.{dname}")

    return Platform(
        name=name, Ga=Ga, Ga_model=Ga_m, Gp_model=Gp_m, model_delay_frames=mdelay,
        Ca=Ca, Cv=Cv, Cp=Cp, rates=rates, noise=noise, actuator=actuator,
        designs=designs, source=src, Ga_delay_s=ga_delay,
    )
