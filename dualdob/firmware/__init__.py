"""Firmware export: discrete DOB filters as C headers (CMSIS-DSP layouts) and JSON.

Public API::

    quantized_design(dd, fmt)            # DiscreteDesign with coefficients exactly as exported
    export_header(platform, design, *, formats, prefix, include_controllers) -> FirmwareExport
    export_json(platform, design, *, formats, include_controllers) -> dict
    reference_coefficients(sos) -> (n, 9)  # the C reference's low-roundoff realisation
    reference_error_bound(sos, x) -> float # its float32 roundoff bound on input x
    check_realisable(platform, design, target) -> RealisabilityReport  # would export accept it? (tuner goal)
    TARGETS, DEFAULT_TARGET, resolve_target(name)   # the firmware targets (--firmware-format)

Conventions, formats and derivations: ``docs/firmware.md`` and the module docstrings of
:mod:`dualdob.firmware.quantize`, :mod:`dualdob.firmware.realization` and :mod:`dualdob.firmware.export`.

The public names are imported lazily (PEP 562 module ``__getattr__``, as in :mod:`dualdob.sim`):
``from dualdob.firmware.targets import TARGETS`` (the command line's option choices) imports no
scipy, and each name loads only its submodule.
"""

from __future__ import annotations

from dualdob.lazy import lazy_exports

#: Public name -> submodule that defines it.
_EXPORTS = {
    "FORMATS": "quantize",
    "FIRMWARE_SCHEMA": "export",
    "FIRMWARE_VERSION": "export",
    "DOB_FILTERS": "export",
    "CONTROLLER_FILTERS": "export",
    "SIGN_CONVENTION": "export",
    "QuantizedFilter": "quantize",
    "ExportedFilter": "export",
    "FirmwareExport": "export",
    "CoefficientOverflowError": "quantize",
    "SectionStabilityError": "quantize",
    "UnsupportedFormatError": "quantize",
    "PrefixError": "export",
    "quantized_design": "quantize",
    "quantize_filter": "quantize",
    "check_poles": "quantize",
    "fixed_point_error_bound": "quantize",
    "float32_error_bound": "quantize",
    "stage_l1_gains": "quantize",
    "parse_formats": "quantize",
    "check_prefix": "export",
    "build_export": "export",
    "judge_realisations": "export",
    "export_notes": "export",
    "export_header": "export",
    "export_json": "export",
    "export_to_json": "export",
    "BOUNDS": "realisability",
    "REFUSE_FACTOR": "realisability",
    "TEST_SIGNAL": "realisability",
    "InexactRealisationError": "realisability",
    "RealisabilityReport": "realisability",
    "RealisationCheck": "realisability",
    "check_realisable": "realisability",
    "measure_filter": "realisability",
    "FirmwareTarget": "targets",
    "TARGETS": "targets",
    "DEFAULT_TARGET": "targets",
    "TUNE_TARGETS": "targets",
    "resolve_target": "targets",
    "target_help": "targets",
    "section_realization": "realization",
    "reference_coefficients": "realization",
    "reference_sos": "realization",
    "reference_filter": "realization",
    "reference_error_bound": "realization",
}

__all__ = list(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
