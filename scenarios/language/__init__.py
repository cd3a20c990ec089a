"""The scenario language: load and check a scenario file, bind it to the FMUs, the clocks (docs/scenarios.md).

Imports nothing of ``scenarios`` but the package itself (the bundled folder).
"""
