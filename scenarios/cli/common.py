"""What several ``servo-cosim`` subcommands share: options, the FMU folder and the failure they raise.

A subcommand raises :class:`servo_cosim.scenarios.language.errors.ScenarioError` for a user
error and :class:`CommandFailed` for work that failed (an FMU build, an
identification, a write); :func:`servo_cosim.scenarios.cli.main.main` alone turns them
into one line on stderr and an exit status (:mod:`servo_cosim.scenarios.cli.exit_codes`).
"""
import argparse
from pathlib import Path

from servo_cosim.fmu_src import default_fmu_dir
from servo_cosim.scenarios.engine.fmus import known_fmus, load_system
from servo_cosim.scenarios.language.errors import ScenarioError

__all__ = ["CommandFailed", "positive_int", "add_set_option", "add_fmu_dir", "add_native", "fmu_folder",
           "announce_fmu_folder", "bound_system"]


class CommandFailed(Exception):
    """The work of a command failed, not the user's input (exit status 1); the message is one line."""


def positive_int(text):
    """``argparse`` type: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def add_set_option(parser):
    """``--set COMPONENT.VARIABLE=VALUE`` (repeatable), read by :func:`servo_cosim.scenarios.language.settings.apply_settings`."""
    parser.add_argument("--set", action="append", default=[], metavar="COMPONENT.VARIABLE=VALUE", dest="settings",
                        help="set a parameter for every run (repeatable; a TOML value such as 0.5, 3, true or "
                             "[1.0, 2.0]), checked like a scenario value and recorded in summary.json")


def add_fmu_dir(parser):
    """``--fmu-dir DIR``: the folder of the servo-cosim FMUs."""
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="folder of ready-built servo-cosim FMUs, used as they are "
                             "(default dist/ in the current directory, built when stale)")


def add_native(parser):
    """``--native``: the native builds of the servo-cosim FMUs (``<FMU folder>/native``, C, no Python)."""
    parser.add_argument("--native", action="store_true",
                        help="use the native FMUs (C, no Python) of <FMU folder>/native/ (default dist/native/, "
                             "built when stale like the others; docs/native.md)")


def fmu_folder(fmu_dir):
    """The folder of the servo-cosim FMUs a command uses: ``fmu_dir``, else the default (``dist/``)."""
    return Path(fmu_dir) if fmu_dir else default_fmu_dir()


def announce_fmu_folder(fmu_dir, scenario=None, echo=print, how=None):
    """Print the one line that says which FMU folder the command uses (and how: built when stale or not).

    Nothing is printed for a ``scenario`` that names only FMU files of its own (no servo-cosim FMU).
    """
    if scenario is not None and not any(c.fmu in known_fmus() for c in scenario.components.values()):
        return
    how = how or ("used as they are" if fmu_dir else "built when missing or stale")
    native = scenario is not None and any(c.native for c in scenario.components.values())
    echo(f"FMUs: {fmu_folder(fmu_dir)}{' (native ones in native/)' if native else ''} ({how})")


def bound_system(scenario, fmu_dir, echo=print):
    """The scenario bound to its FMUs (``--fmu-dir``), building stale servo-cosim FMUs first.

    Raises
    ------
    ScenarioError
        The scenario does not fit its FMUs.
    CommandFailed
        Building an FMU failed (e.g. no C compiler).
    """
    announce_fmu_folder(fmu_dir, scenario, echo)
    try:
        return load_system(scenario, fmu_dir=fmu_dir, echo=echo)
    except ScenarioError:
        raise
    except Exception as error:  # a build step (pythonfmu, gcc): not the user's scenario
        raise CommandFailed(f"building the FMUs failed: {error}") from error
