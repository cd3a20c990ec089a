"""The co-simulation engine: FMU files, the master that steps one run, its plan and its C stepping loop.

Imports :mod:`servo_cosim.scenarios.language` and ``build_fmus`` (docs/architecture.md#layers).
"""
