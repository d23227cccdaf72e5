r"""Firmware targets: which realisation of the observer filters the firmware runs, on which cores.

A *target* is what ``--firmware-format`` names (on ``dualdob tune``, ``dualdob export`` and
``dualdob verify --discrete --format``): the realisation the firmware runs, hence the one whose
measured accuracy (:mod:`dualdob.firmware.realisability`) decides whether a design is written.
The header always carries the f64 sections and the C reference's ``_REF`` arrays; the CMSIS
arrays of the other formats are emitted where they pass their own check and left out, named,
where they do not (:func:`dualdob.firmware.export.build_export`).

=============  ======================================  ==============================================
target         realisation (measured kernel)           cores
=============  ======================================  ==============================================
``delta-f32``  the header's ``{p}_sos_ref`` on         any core with a single-precision FPU
               ``_REF`` in float (delta-form state     (Cortex-M4F, M7, M33, M55): the default; holds
               space with residual carry)              every notch the tuner places to ~2e-6
``cmsis-f32``  CMSIS ``arm_biquad_cascade_df2T_f32``   the same cores running CMSIS-DSP's direct
               and ``_df1_f32`` on ``_CMSIS_F32``      forms; poles near z = 1 (a notch below about
                                                       8 Hz at 5 kHz) are beyond them
``cmsis-f64``  CMSIS ``arm_biquad_cascade_df2T_f64``   cores with a double-precision FPU
               on ``_CMSIS_F64``                       (Cortex-M7 with FPv5-D16, Cortex-A/R)
``q31``        CMSIS ``arm_biquad_cascade_df1_q31``    cores without an FPU (Cortex-M3, M0+) or
               on ``_CMSIS_Q31``                       fixed-point data paths; notch above ~4.6 Hz
``q15``        CMSIS ``arm_biquad_cascade_df1_q15``    16-bit data paths (Cortex-M0/M0+): one
               on ``_CMSIS_Q15``                       coefficient LSB (6.1e-5) moves the plant
                                                       model's 6.6 Hz pole pair at 5 kHz (radius
                                                       0.9971) outside the unit circle: refused then
=============  ======================================  ==============================================

The old names stay accepted from the Python API: ``f32`` is ``cmsis-f32`` and ``ref32`` is
``delta-f32`` (:func:`resolve_target`).
"""

from __future__ import annotations

from dataclasses import dataclass

from dualdob.errors import DualdobInputError

__all__ = ["FirmwareTarget", "TARGETS", "DEFAULT_TARGET", "TUNE_TARGETS", "ALIASES", "resolve_target",
           "target_help"]


@dataclass(frozen=True)
class FirmwareTarget:
    """One firmware target.

    Attributes
    ----------
    name : str
        The ``--firmware-format`` value.
    realisations : tuple of str
        Measured kernels (keys of :data:`dualdob.firmware.realisability.BOUNDS`) that the
        firmware runs: each must pass for the target to hold a design.
    fmt : str or None
        Coefficient format of :mod:`dualdob.firmware.quantize` whose CMSIS array the target runs
        (``None``: the ``_REF`` arrays, always written).
    array : str
        Suffix of the header array the target runs.
    cores : str
        Which cores the target suits (for ``--help``).
    """

    name: str
    realisations: tuple[str, ...]
    fmt: str | None
    array: str
    cores: str


TARGETS: dict[str, FirmwareTarget] = {t.name: t for t in (
    FirmwareTarget("delta-f32", ("ref32",), None, "_REF",
                   "any core with a single-precision FPU (Cortex-M4F/M7/M33/M55), the header's own delta-form "
                   "C reference"),
    FirmwareTarget("cmsis-f32", ("f32-df2T", "f32-df1"), "f32", "_CMSIS_F32",
                   "the same cores with CMSIS-DSP's f32 direct forms (no notch below ~8 Hz at 5 kHz)"),
    FirmwareTarget("cmsis-f64", ("f64-df2T",), "f64", "_CMSIS_F64",
                   "cores with a double-precision FPU (Cortex-M7 FPv5-D16, Cortex-A/R): "
                   "arm_biquad_cascade_df2T_f64"),
    FirmwareTarget("q31", ("q31",), "q31", "_CMSIS_Q31",
                   "cores without an FPU (Cortex-M0+/M3) or fixed-point paths (no notch below ~4.6 Hz at 5 kHz)"),
    FirmwareTarget("q15", ("q15",), "q15", "_CMSIS_Q15",
                   "16-bit data paths (Cortex-M0/M0+); refused when it cannot hold the plant model's pole pair "
                   "(the reference's 6.6 Hz pair at 5 kHz)"),
)}
#: The target when none is named.
DEFAULT_TARGET = "delta-f32"
#: ``dualdob tune --firmware-format`` choices (``none``: no firmware goal).
TUNE_TARGETS = tuple(TARGETS) + ("none",)
#: Older names, accepted from the Python API.
ALIASES = {"f32": "cmsis-f32", "ref32": "delta-f32"}


def resolve_target(name: str, *, allow_none: bool = False) -> str:
    """The canonical target name of ``name`` (an alias of :data:`ALIASES` included).

    Raises
    ------
    DualdobInputError
        ``name`` is no target (nor ``none`` with ``allow_none``).

    Examples
    --------
    >>> resolve_target("ref32"), resolve_target("q31")
    ('delta-f32', 'q31')
    """
    n = ALIASES.get(name, name)
    if n in TARGETS or (allow_none and n == "none"):
        return n
    choices = ", ".join(TUNE_TARGETS if allow_none else TARGETS)
    raise DualdobInputError.on("firmware_format", f"unknown target {name!r}; choose from {choices}")


def target_help(*, with_none: bool = False) -> str:
    """One sentence per target for a command's ``--help`` (default first)."""
    parts = [f"{t.name}{' (default)' if t.name == DEFAULT_TARGET else ''}: {t.cores}" for t in TARGETS.values()]
    if with_none:
        parts.append("none: no firmware goal")
    return "; ".join(parts) + "."
