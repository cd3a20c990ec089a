"""``servo-cosim build``: build the FMUs (and the master's C stepping loop) into a folder."""
from servo_cosim import build_fmus
from servo_cosim.scenarios.cli.common import CommandFailed, announce_fmu_folder, fmu_folder
from servo_cosim.scenarios.cli.exit_codes import EXIT_OK
from servo_cosim.scenarios.workflows.build import build_into

__all__ = ["PARSER", "add_arguments", "run"]

PARSER = {"help": "build the FMUs into a folder (default dist/)"}


def add_arguments(parser):
    parser.add_argument("names", nargs="*", metavar="NAME", help="FMUs to build (default all)")
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="the folder to build into (default dist/ in the current directory)")
    parser.add_argument("--params", metavar="FILE",
                        help="parameter file (from identify or design) baked into the controller FMU as its start "
                             "values and named on its page "
                             "(default scenarios/bundled/parameters/identified_default.toml)")


def run(args):
    dest = fmu_folder(args.fmu_dir)
    announce_fmu_folder(args.fmu_dir, how="building into it")
    try:
        built = build_into(dest, args.names, args.params)
    except build_fmus.NativeLayerError as error:  # e.g. no gcc: the message names the fix
        raise CommandFailed(f"building the FMUs failed: {error}") from error
    for path in built:
        print(f"built {path}")
    return EXIT_OK
