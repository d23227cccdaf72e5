"""Fleet calibration of a production lot (``dualdob simulate fleet``, ``dualdob fleet run``,
``dualdob tune --fleet``); docs/fleet.md.

Modules: :mod:`.lot` (synthetic lots, manifest), :mod:`.inputs` (the input folder, content
hashes), :mod:`.record` (a unit's ``unit.json`` and options as typed records),
:mod:`.unit` (one unit's pipeline, run on a worker), :mod:`.runner` (Dask, resume),
:mod:`.outliers` (robust Mahalanobis distance), :mod:`.summary` (fleet.csv, fleet.html),
:mod:`.shared` (one design for the lot), :mod:`.app` (the one import of the application layer).
Importing this package does not import dask; :mod:`.runner` imports it inside its functions.
"""

__all__ = ["lot", "inputs", "record", "unit", "runner", "outliers", "summary", "shared", "app"]
