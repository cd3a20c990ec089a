"""Workflows: running a scenario, identifying the friction model, designing the gains, the reference results.

Import the layers below them; no argparse and no exit codes (those are :mod:`servo_cosim.scenarios.cli`).
"""
