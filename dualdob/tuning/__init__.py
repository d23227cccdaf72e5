"""The tuner of the dual DOB: families, goals, the constrained optimisation and its certificates.

The loop algebra and analysis it optimises over live in :mod:`dualdob.loops`.
"""

from .api import TuneRun, paper_metrics, tune_platform
from .designio import ModelInputs, design_document, resolve_models, synthetic_model_file
from .families import FixedOrderFamily, PaperFamily, Theta, ga_form_params, make_family
from .goals import BandAverage, GoalSet, IntegralGoal, RowFamily
from .optimize import Candidate, Certificate, Stages, TuneResult, check_stability, kkt_report, solve_inner, tune
from .problem import TuneContext, TuneSpec, evaluate
from .screen import Start

__all__ = [
    "TuneSpec", "TuneContext", "TuneResult", "TuneRun", "Theta", "PaperFamily", "FixedOrderFamily", "make_family",
    "ga_form_params", "tune", "tune_platform", "solve_inner", "evaluate", "check_stability", "kkt_report",
    "resolve_models", "synthetic_model_file", "design_document", "paper_metrics", "ModelInputs",
    "Stages", "Start", "Candidate", "Certificate", "GoalSet", "RowFamily",
    "IntegralGoal", "BandAverage",
]
