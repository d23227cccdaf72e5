"""The one place :mod:`dualdob.fleet` imports the pipeline's application layer.

The fleet runs the public Python API (:mod:`dualdob.app.api`) and draws its summary with the
report and figure helpers (:mod:`dualdob.app.htmlreport`, :mod:`dualdob.plotting`); only these
imports change if those move.
"""

from __future__ import annotations

from dualdob import plotting
from dualdob.app import api, htmlreport

__all__ = ["api", "htmlreport", "plotting"]
