"""The ``servo-cosim`` command line: argparse and printing only (docs/cli.md).

The console script is :func:`scenarios.cli.main.console`; the exit codes are
:mod:`scenarios.cli.exit_codes`.
"""
