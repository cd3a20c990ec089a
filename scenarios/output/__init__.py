"""What runs produce: files written whole, run CSVs and ``summary.json``, metrics, figures, parameter files, SSP.

Imports :mod:`scenarios.spec` and :mod:`scenarios.engine` (docs/architecture.md#layers).
"""
