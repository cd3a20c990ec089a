"""The ``servo-cosim`` command line: one table of subcommands, and the one place errors become exit codes.

Every subcommand is a module of :mod:`servo_cosim.scenarios.cli` with ``PARSER`` (the
keywords of its ``add_parser``: help, description...), ``add_arguments(parser)``
and ``run(args)``, which returns the exit status of a command that ran.
A user error raises :class:`~servo_cosim.scenarios.language.errors.ScenarioError` (exit 2),
failed work :class:`~servo_cosim.scenarios.cli.common.CommandFailed` or an ``OSError`` (exit 1);
:func:`main` prints either as one line, the traceback only with ``--debug``
(``docs/cli.md#exit-status``). SIGTERM is handled as Ctrl-C is (a stop
request while runs run, else an unwinding :class:`~servo_cosim.scenarios.workflows.processes.Terminated`),
with its own exit status.
"""
import argparse
import signal
import sys
import traceback

from servo_cosim.scenarios.cli import (build, check, compare, design, export_container, export_cross_check, export_ssp,
                                      identify, listing, plot, run, sweep)
from servo_cosim.scenarios.cli.common import CommandFailed
from servo_cosim.scenarios.cli.exit_codes import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_TERMINATED, EXIT_USAGE
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.workflows.processes import Terminated, sigterm_raises, stop_signals_so_far, stopped_by

__all__ = ["COMMANDS", "main", "console", "version"]

#: Subcommand name -> its module, in the order ``--help`` lists them.
COMMANDS = {
    "build": build,
    "list": listing,
    "run": run,
    "export-ssp": export_ssp,
    "export-cross-check": export_cross_check,
    "export-container": export_container,
    "identify": identify,
    "check": check,
    "design": design,
    "sweep": sweep,
    "plot": plot,
    "compare": compare,
}


def version():
    """The installed package's version (its metadata, ``servo_cosim.__version__``), or why there is none."""
    import servo_cosim

    return servo_cosim.__version__


def _parser():
    parser = argparse.ArgumentParser(
        prog="servo-cosim",
        description="Friction-compensation co-simulation: build the FMUs, list, run, check and export scenarios, "
                    "run studies, identify the friction model, design the observer gains, plot and compare "
                    "results.")
    parser.add_argument("--version", action="version", version=f"servo-cosim {version()}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        subparser = commands.add_parser(name, parents=[common], **module.PARSER)
        module.add_arguments(subparser)
        subparser.set_defaults(handler=module.run)
    return parser


def _error(args, text, status):
    """Print one error line (after the traceback with ``--debug``) and return ``status``."""
    if getattr(args, "debug", False):
        traceback.print_exc()
    print(f"servo-cosim: error: {text}", file=sys.stderr)
    return status


def main(argv=None):
    """Entry point of the ``servo-cosim`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    signals_before = stop_signals_so_far()  # an earlier command in this process may have had its own
    try:
        with sigterm_raises():
            status = args.handler(args)
    except ScenarioError as error:
        return _error(args, error, EXIT_USAGE)
    except CommandFailed as error:
        return _error(args, error, EXIT_FAILED)
    except OSError as error:  # a file the work needed could not be read or written (a full disk ...)
        return _error(args, f"input/output failed: {error}", EXIT_FAILED)
    except Terminated:
        print("servo-cosim: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("servo-cosim: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    if status == EXIT_INTERRUPTED and stopped_by(since=signals_before) == signal.SIGTERM:
        return EXIT_TERMINATED  # the stop request the command handled came from SIGTERM
    return status


def console():
    """The ``servo-cosim`` console script: :func:`main`, then exit with its status."""
    status = main()
    if status in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        # The partial results are written. Further Ctrl-C presses or SIGTERMs while the interpreter
        # shuts down (pythonfmu finalizes its Python) are ignored, so the status stays.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    sys.exit(status)


if __name__ == "__main__":
    console()
