"""Whether ``Ga~`` is fitted through a zero-order hold: the ``--sampling auto`` rule.

A DAC-held input and a sampled sensor see the step-invariant response of ``Ga~``, not ``Ga~(j w)``
(:func:`dualdob.discretize.zoh_frequency_response`). Below a tenth of the Nyquist rate
(``fs/20``) the difference is about the half-sample delay ``e^{-j w T/2}``, which a continuous fit
absorbs with little bias; above it the continuous fit misplaces what it fits (a 933 Hz mode on
4 kHz data comes out at 955 Hz). So ``auto`` picks:

* ``zoh`` for time series whose hold is known (a dualdob sweep file: the rig's DAC);
* ``zoh`` for any data with a known rate whose fit band reaches ``fs/20``, saying so;
* the continuous fit otherwise (an FRF without a rate, or a band well below ``fs/20``).

Examples
--------
>>> resolve_sampling("auto", from_ts=True, hold_known=False, fs_hz=4000.0, band_top_hz=1200.0)[0]
True
>>> resolve_sampling("auto", from_ts=True, hold_known=False, fs_hz=5000.0, band_top_hz=200.0)[0]
False
"""

from __future__ import annotations

from dualdob.errors import Worded

from .errors import IdentificationError

__all__ = ["resolve_sampling", "ZOH_BAND_FRACTION"]

#: ``auto`` fits through the hold when the band's top reaches this fraction of ``fs`` (a tenth of Nyquist).
ZOH_BAND_FRACTION = 0.05


def resolve_sampling(sampling: str, *, from_ts: bool, hold_known: bool, fs_hz: float | None,
                     band_top_hz: float) -> tuple[bool, str]:
    """``(fit through the hold?, why)`` for ``--sampling`` (module docstring); ``why`` is a
    :class:`~dualdob.errors.Worded` (it names identify's option by field: model.json keeps it).

    Parameters
    ----------
    sampling : {"auto", "zoh", "none"}
    from_ts : bool
        The FRF was estimated from time series here (not read from a file).
    hold_known : bool
        The time series say their input was held (a sweep file).
    fs_hz : float or None
        Sample rate of the data [Hz].
    band_top_hz : float
        Highest frequency of the fit [Hz].

    Raises
    ------
    IdentificationError
        ``zoh`` without a sample rate.
    """
    if sampling not in ("auto", "zoh", "none"):
        raise IdentificationError(f"sampling must be auto, zoh or none, not {sampling!r}")
    if sampling == "zoh":
        if not fs_hz:
            raise IdentificationError.on(None, "{sampling} zoh needs the rate the acceleration data were sampled at; pass {fs_hz} HZ")
        return True, Worded(f"{{identify.sampling}} zoh: fitted through a zero-order hold at {fs_hz:g} Hz")
    if sampling == "none":
        return False, Worded("{identify.sampling} none: fitted as continuous")
    if from_ts and hold_known and fs_hz:
        return True, Worded(f"{{identify.sampling}} auto: a sweep file's time series (DAC-held input), fitted through a zero-order "
                            f"hold at {fs_hz:g} Hz")
    if fs_hz and band_top_hz >= ZOH_BAND_FRACTION * fs_hz:
        return True, Worded(f"{{identify.sampling}} auto: the fit band reaches {band_top_hz:.4g} Hz, above a tenth of the Nyquist "
                            f"rate ({ZOH_BAND_FRACTION * fs_hz:.4g} Hz at fs = {fs_hz:g} Hz), so it is fitted through a "
                            "zero-order hold (a continuous fit would misplace its resonances); {identify.sampling} none fits it as "
                            "continuous")
    if fs_hz:
        return False, Worded(f"{{identify.sampling}} auto: the fit band stops at {band_top_hz:.4g} Hz, below a tenth of the Nyquist "
                             f"rate ({ZOH_BAND_FRACTION * fs_hz:.4g} Hz), and the hold is not known: fitted as continuous")
    return False, Worded("{identify.sampling} auto: no sample rate known: fitted as continuous")
