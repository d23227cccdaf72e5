"""Writing a platform file: a :class:`~dualdob.platform.Platform` as commented TOML.

The text has the layout of the bundled ``dualdob/data/reference_platform.toml`` and is read
back by :func:`dualdob.platform.load_platform` to the same blocks, rates and noise (tested).
Every entry carries its unit, and a comment from the caller says where it came from (a model
file, a command-line expression, a loop design, a default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

from .lti import Rational
from .platform import Platform

__all__ = ["NOISE_UNITS", "PlatformNotes", "platform_toml", "format_rational"]

#: Unit and meaning of each sensor-noise entry, by :class:`~dualdob.platform.SensorNoise` field.
NOISE_UNITS = {
    "accel_noise_density": ("accelerometer", "noise_density", "white noise density [(rad/s^2)/sqrt(Hz)]"),
    "accel_bias_instability": ("accelerometer", "bias_random_walk", "bias drift, random walk [(rad/s^2)/sqrt(s)]"),
    "gyro_arw": ("gyro", "angle_random_walk", "white rate noise density [(rad/s)/sqrt(Hz)]"),
    "gyro_bias_instability": ("gyro", "bias_random_walk", "bias drift [(rad/s)/sqrt(s)]"),
    "ccd_noise_rms": ("ccd", "centroid_rms", "centroid noise per frame [rad rms]"),
}


@dataclass(frozen=True)
class PlatformNotes:
    """Comments written beside the entries of a platform file.

    Attributes
    ----------
    header : tuple of str
        Lines of the file's opening comment (provenance of the whole file).
    blocks : dict of str to str
        Comment beside each transfer function, keyed ``"plant.Ga"``, ``"model.Ga"``,
        ``"model.Gp"``, ``"controllers.Ca"``, ``"controllers.Cv"``, ``"controllers.Cp"``.
    noise_defaults : frozenset of str
        :class:`~dualdob.platform.SensorNoise` fields that are defaults, not the rig's own
        figures (stated as such in the file).
    noise_default_source : str
        Where the defaults come from.
    description : str
        The ``[platform] description``.
    """

    header: tuple[str, ...] = ()
    blocks: Mapping[str, str] = field(default_factory=dict)
    noise_defaults: frozenset[str] = frozenset()
    noise_default_source: str = "the bundled reference platform's value"
    description: str = ""


def _num(x: float) -> str:
    """A TOML float that reads back to the same double."""
    x = float(x)
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


def _list(c: object) -> str:
    return "[" + ", ".join(_num(v) for v in c) + "]"  # type: ignore[attr-defined]


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def format_rational(g: Rational, digits: int = 6) -> str:
    """``g`` as an expression in s that :func:`dualdob.lti.parse_rational` reads (rounded to
    ``digits`` significant digits: for comments).

    Examples
    --------
    >>> format_rational(Rational([19.0, 5.0], [1.0, 1.0]))
    '(19 s + 5) / (s + 1)'
    >>> format_rational(Rational([0.27, -7.8, 463.0], [1.0, 2.0]))
    '(0.27 s^2 - 7.8 s + 463) / (s + 2)'
    >>> format_rational(Rational([2.0], [0.5, 1.0]))
    '2 / (0.5 s + 1)'
    """
    def poly(c: object) -> str:
        c = list(c)  # type: ignore[call-overload]
        n = len(c) - 1
        terms = []
        for i, a in enumerate(c):
            p = n - i
            if a == 0:
                continue
            mag = f"{abs(a):.{digits}g}"
            var = "" if p == 0 else ("s" if p == 1 else f"s^{p}")
            body = var if (mag == "1" and var) else (f"{mag} {var}".strip())
            terms.append(("-" if a < 0 else "+", body))
        if not terms:
            return "0"
        out = ("-" if terms[0][0] == "-" else "") + terms[0][1]
        for sign, body in terms[1:]:
            out += f" {sign} {body}"
        return out

    num, den = poly(g.num), poly(g.den)
    if den == "1":
        return num
    def wrap(t: str) -> str:
        return f"({t})" if " " in t else t

    return f"{wrap(num)} / {wrap(den)}"


def _tf_table(key: str, g: Rational, note: str) -> list[str]:
    head = f"[{key}]"
    lines = [f"{head:<26}# {note}" if note else head]
    lines.append(f"num = {_list(g.num)}")
    lines.append(f"den = {_list(g.den)}")
    return lines + [""]


def platform_toml(platform: Platform, notes: PlatformNotes | None = None) -> str:
    """The platform file's text.

    Parameters
    ----------
    platform : Platform
    notes : PlatformNotes, optional

    Returns
    -------
    str
        TOML with units and the notes as comments; ``load_platform`` reads it back.

    Examples
    --------
    >>> import tomllib
    >>> from dualdob.platform import load_platform
    >>> doc = tomllib.loads(platform_toml(load_platform()))
    >>> doc["rates"]["ccd_hz"], doc["controllers"]["Cp"]["num"]
    (100.0, [19.0, 5.0])
    """
    n = notes or PlatformNotes()
    r = platform.rates
    out: list[str] = [f"# {line}".rstrip() for line in n.header]
    out += [
        "#" if n.header else "# dualdob platform file.",
        "# Units: SI throughout (rad, rad/s, rad/s^2, V, s, Hz). Transfer functions are tables",
        "# {num = [...], den = [...]} with coefficients in DESCENDING powers of s (or a string in s,",
        "# e.g. Cp = \"5 (3.8 s + 1)/(s + 1)\"). Every block must be proper and stable (a single pole",
        "# at s = 0 is allowed for Gp, Cv and Cp). Check the file with: dualdob platform check FILE",
        "",
        "[platform]",
        f"name = {_quote(platform.name)}",
        f"description = {_quote(n.description)}",
        "",
        "[rates]",
        f"{'fast_hz = ' + _num(r.fast_hz):<26}# accelerometer, gyro, Ca, Cv, Cfa, acceleration DOB [Hz]",
        f"{'ccd_hz = ' + _num(r.ccd_hz):<26}# CCD frame rate; Cp, Cfp, position DOB [Hz] ({r.ratio} fast steps per frame)",
        f"{'ccd_latency_frames = ' + str(r.ccd_latency_frames):<26}# CCD latency: the line of sight is measured "
        f"{r.ccd_latency_frames} frame(s) ({1e3 * r.ccd_latency_frames / r.ccd_hz:g} ms) late",
        "",
    ]
    b = n.blocks
    if platform.Ga_delay_s:
        out += ["[plant]", f"{'Ga_delay_s = ' + _num(platform.Ga_delay_s):<26}# dead time of the true plant, in series "
                "with Ga and the fast hold [s]", ""]
    out += _tf_table("plant.Ga", platform.Ga, b.get("plant.Ga", "true acceleration object u [V] -> a [rad/s^2]"))
    out += ["[model]", f"{'delay_frames = ' + str(platform.model_delay_frames):<26}# D~: delay the position observer "
            "assumes [CCD frames]", ""]
    out += _tf_table("model.Ga", platform.Ga_model, b.get("model.Ga", "Ga~ in the acceleration DOB, u [V] -> a [rad/s^2]"))
    out += _tf_table("model.Gp", platform.Gp_model, b.get("model.Gp", "Gp~, v [rad/s] -> angle [rad]"))
    for c in ("Ca", "Cv", "Cp"):
        out += _tf_table(f"controllers.{c}", getattr(platform, c), b.get(f"controllers.{c}", ""))
    out += ["# Sensor noise. An entry marked DEFAULT is not a figure of this rig: replace it with the",
            "# sensor's datasheet value before trusting a noise or jitter prediction.", ""]
    by_table: dict[str, list[str]] = {}
    for fname, (table, key, what) in NOISE_UNITS.items():
        val = getattr(platform.noise, fname)
        tag = f"DEFAULT ({n.noise_default_source}); " if fname in n.noise_defaults else ""
        by_table.setdefault(table, []).append(f"{key + ' = ' + _num(val):<30}# {tag}{what}")
    for table, lines in by_table.items():
        out += [f"[noise.{table}]", *lines, ""]
    a = platform.actuator
    out += ["[actuator]                 # optional limits; inf / 0 for none",
            f"{'saturation_v = ' + _num(a.saturation_v):<26} # |u| <= saturation_v [V]",
            f"{'dac_bits = ' + str(a.dac_bits):<26} # DAC resolution over [-saturation_v, saturation_v]; 0: none",
            f"{'adc_bits = ' + str(a.adc_bits):<26} # sensor ADC resolution; 0: none", ""]
    for name, d in platform.designs.items():
        out += [f"[designs.{name}]",
                f"Cfa = {{ num = {_list(d.Cfa.num)}, den = {_list(d.Cfa.den)} }}",
                f"Cfp = {{ num = {_list(d.Cfp.num)}, den = {_list(d.Cfp.den)} }}", ""]
    return "\n".join(out).rstrip() + "\n"

