"""System identification: FRF estimation and fits of ``Ga~`` and ``Gp~`` in the paper's forms.

Public API::

    estimate_frf(experiment, *, coherence_min=0.5, nperseg=None, period_samples=None, ...) -> FRFEstimate
    fit_ga(frf, *, band_hz=None, fixed=None, known_delay_s=0.0, sampling_hz=None, ...) -> FittedModel
    fit_gp(frf, *, fit_gain=False, fit_delay=False, band_hz=None, from_velocity=True, ...) -> FittedModel
    identify(sweep, *, platform=None, band_ga_hz=None, band_gp_hz=None, ...) -> Identification
    read_csv_timeseries(path, fs_hz, input_col, output_col, experiment, *, excitation="noise") -> Experiment
    read_frf_text(path) -> FRFData
    crb_ga(p, freq_hz, variance) / crb_gp(...)  Cramér–Rao bounds of the same noise model
    fit_gp_form(frf, *, form="lag2"|"resonant"|"auto", ...) -> FittedModel   (sysid.gpform)
    read_input(path, InputOptions) -> Source     any file identify takes (sysid.sources: sweep, UFF 58, MAT, CSV)
    validate(model, data, frfs) -> dict          compare / resid figures on a second data set (sysid.validate)
    merge_frfs(parts, fit_alone) -> ...          several experiments pooled (sysid.merge)
    output_quantity(q, unit, sensitivity), to_object(frf, oq, target, hold_fs_hz=None)
                                                 what the output measures, and the object's FRF (sysid.quantity)
    mimo_frf(records, period_samples=None), mimo_channel(M, out, inp, experiment)
                                                 H = Y U^-1 per line of a square MIMO system (sysid.mimo)
    indirect_frf(experiment)                     closed-loop record: G = S_yr / S_ur (sysid.closedloop)
    DistortionSummary                            nonlinear distortion at the empty lines (sysid.distortion)

See ``docs/identification.md``.
"""

from .distortion import DistortionSummary
from .errors import IdentificationError
from .fit import crb_ga, crb_gp, fit_ga, fit_gp, velocity_to_position
from .frf import FRFEstimate, estimate_frf
from .gpform import fit_gp_form, fit_gp_resonant
from .identify import CrossCheck, Identification, cross_check, identify
from .merge import merge_frfs
from .readers import read_csv_timeseries, read_frf_text
from .sources import InputOptions, read_input
from .validate import validate

__all__ = ["IdentificationError", "FRFEstimate", "estimate_frf", "fit_ga", "fit_gp", "crb_ga", "crb_gp",
           "velocity_to_position", "identify", "Identification", "CrossCheck", "cross_check",
           "read_csv_timeseries", "read_frf_text", "fit_gp_form", "fit_gp_resonant", "merge_frfs", "InputOptions",
           "read_input", "validate", "DistortionSummary"]
