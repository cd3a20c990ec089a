"""The ``servo-cosim`` command line: argparse and printing only (docs/cli.md).

The console script is :func:`servo_cosim.scenarios.cli.main.console`; the exit codes are
:mod:`servo_cosim.scenarios.cli.exit_codes`.
"""
