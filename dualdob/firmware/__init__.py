"""Firmware export: discrete DOB filters as C headers (CMSIS-DSP layouts) and JSON.

Public API::

    quantized_design(dd, fmt)            # DiscreteDesign with coefficients exactly as exported
    export_header(platform, design, *, formats, prefix, include_controllers) -> FirmwareExport
    export_json(platform, design, *, formats, include_controllers) -> dict
    reference_coefficients(sos) -> (n, 9)  # the C reference's low-roundoff realisation
    reference_error_bound(sos, x) -> float # its float32 roundoff bound on input x
    check_realisable(platform, design, fmt) -> RealisabilityReport  # would export accept it? (tuner goal)

Conventions, formats and derivations: ``docs/firmware.md`` and the module docstrings of
:mod:`dualdob.firmware.quantize`, :mod:`dualdob.firmware.realization` and :mod:`dualdob.firmware.export`.
"""

from .export import (
                     CONTROLLER_FILTERS,
                     DOB_FILTERS,
                     FIRMWARE_SCHEMA,
                     FIRMWARE_VERSION,
                     SIGN_CONVENTION,
                     ExportedFilter,
                     FirmwareExport,
                     PrefixError,
                     build_export,
                     check_prefix,
                     export_header,
                     export_json,
                     export_to_json,
                     judge_realisations,
)
from .quantize import (
                     FORMATS,
                     CoefficientOverflowError,
                     QuantizedFilter,
                     SectionStabilityError,
                     UnsupportedFormatError,
                     check_poles,
                     fixed_point_error_bound,
                     float32_error_bound,
                     parse_formats,
                     quantize_filter,
                     quantized_design,
                     stage_l1_gains,
)
from .realisability import (
                     BOUNDS,
                     REFUSE_FACTOR,
                     TEST_SIGNAL,
                     InexactRealisationError,
                     RealisabilityReport,
                     RealisationCheck,
                     check_realisable,
                     measure_filter,
)
from .realization import reference_coefficients, reference_error_bound, reference_filter, reference_sos, section_realization

__all__ = [
    "FORMATS", "FIRMWARE_SCHEMA", "FIRMWARE_VERSION", "DOB_FILTERS", "CONTROLLER_FILTERS", "SIGN_CONVENTION",
    "QuantizedFilter", "ExportedFilter", "FirmwareExport",
    "CoefficientOverflowError", "SectionStabilityError", "UnsupportedFormatError", "PrefixError",
    "quantized_design", "quantize_filter", "check_poles", "fixed_point_error_bound", "float32_error_bound", "stage_l1_gains",
    "parse_formats", "check_prefix", "build_export", "judge_realisations", "export_header", "export_json",
    "export_to_json",
    "BOUNDS", "REFUSE_FACTOR", "TEST_SIGNAL", "InexactRealisationError", "RealisabilityReport", "RealisationCheck",
    "check_realisable", "measure_filter",
    "section_realization", "reference_coefficients", "reference_sos", "reference_filter", "reference_error_bound",
]
