"""Time-domain simulation of the multi-rate platform: disturbance tests, sweeps, stability."""

from .disturbance import MultiSineDisturbance, SineDisturbance
from .loop import STRUCTURES, SimResult, simulate

__all__ = ["STRUCTURES", "SimResult", "simulate", "SineDisturbance", "MultiSineDisturbance"]
