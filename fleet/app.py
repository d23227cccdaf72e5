"""The one place :mod:`dualdob.fleet` imports the pipeline's application layer.

The fleet runs the public Python API (:mod:`dualdob.api`) and draws its summary with the
report and figure helpers (:mod:`dualdob.htmlreport`, :mod:`dualdob.plotting`). Should
those move (e.g. to ``dualdob.app``), only these imports change.
"""

from __future__ import annotations

from dualdob import api, htmlreport, plotting

__all__ = ["api", "htmlreport", "plotting"]
