"""What runs produce: files written whole, run CSVs and ``summary.json``, metrics, figures, parameter files, SSP.

Imports :mod:`servo_cosim.scenarios.language` and :mod:`servo_cosim.scenarios.engine` (docs/architecture.md#layers).
"""
