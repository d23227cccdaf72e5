"""The application layer: the pipeline as functions (``api``), the HTML report (``report``,
``htmlreport``), the figures shared by the commands (``figures``) and the demo pipeline (``demo``).

It sits above the domain packages (``dualdob.sysid``, ``dualdob.tuning``, ``dualdob.sim``,
``dualdob.firmware``) and below the command line (``dualdob.cli``); the core (``dualdob``) and the
domain never import it (``tests/test_layers.py``). Submodules are imported on use.
"""

__all__: list[str] = []
