"""The tuner of the dual DOB: families, goals, the constrained optimisation and its certificates.

The loop algebra and analysis it optimises over live in :mod:`dualdob.loops`.
"""

from dualdob.constraints import CONSTRAINTS, Constraint

from .designio import ModelInputs, design_document, resolve_models, synthetic_model_file
from .families import FixedOrderFamily, PaperFamily, Theta, ga_form_params, make_family
from .goals import BandAverage, GoalSet, IntegralGoal, RowFamily
from .optimize import Candidate, Certificate, TuneResult, check_stability, find_certified_design, kkt_report, solve_inner
from .problem import TuneContext, TuneSpec, evaluate
from .run import TuneRun, paper_metrics, tune_compensators
from .runoptions import RunOptions, Stages
from .screen import Start

__all__ = [
    "TuneSpec", "TuneContext", "TuneResult", "TuneRun", "Theta", "PaperFamily", "FixedOrderFamily", "make_family",
    "ga_form_params", "find_certified_design", "tune_compensators", "RunOptions", "Constraint", "CONSTRAINTS",
    "solve_inner", "evaluate", "check_stability", "kkt_report",
    "resolve_models", "synthetic_model_file", "design_document", "paper_metrics", "ModelInputs",
    "Stages", "Start", "Candidate", "Certificate", "GoalSet", "RowFamily",
    "IntegralGoal", "BandAverage",
]
