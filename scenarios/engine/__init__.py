"""The co-simulation engine: FMU files, the master that steps one run, its plan and its C stepping loop.

Imports :mod:`scenarios.spec` and ``build_fmus`` (docs/architecture.md#layers).
"""
