"""``servo-cosim build``: build the FMUs (and the master's C stepping loop) into a folder."""
from servo_cosim import build_fmus
from servo_cosim.scenarios.cli.common import CommandFailed, announce_fmu_folder, fmu_folder
from servo_cosim.scenarios.cli.exit_codes import EXIT_OK
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.workflows.build import build_into, build_native_into

__all__ = ["PARSER", "add_arguments", "run"]

PARSER = {"help": "build the FMUs into a folder (default dist/)"}


def add_arguments(parser):
    parser.add_argument("names", nargs="*", metavar="NAME", help="FMUs to build (default all)")
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="the folder to build into (default dist/ in the current directory)")
    parser.add_argument("--native", action="store_true",
                        help="build the native FMUs (C, no Python) into <folder>/native/ (default dist/native/), "
                             "for linux64 and win64; docs/native.md")
    parser.add_argument("--platform", action="append", choices=build_fmus.toolchains.PLATFORMS,
                        help="with --native: build for this platform only (repeatable; default all: "
                             f"{', '.join(build_fmus.toolchains.PLATFORMS)})")
    parser.add_argument("--params", metavar="FILE",
                        help="parameter file (from identify or design) baked into the controller FMU as its start "
                             "values and named on its page "
                             "(default scenarios/bundled/parameters/identified_default.toml)")


def run(args):
    if args.platform and not args.native:
        raise ScenarioError(None, "--platform", "chooses the platforms of the native FMUs: add --native")
    dest = fmu_folder(args.fmu_dir)
    if args.native:
        dest = build_fmus.native_fmu_dir(dest)
    announce_fmu_folder(str(dest) if args.native else args.fmu_dir, how="building into it")
    try:
        if args.native:
            built = build_native_into(dest, args.names, args.params, args.platform)
        else:
            built = build_into(dest, args.names, args.params)
    except (build_fmus.NativeLayerError, build_fmus.NativeToolchainError) as error:  # e.g. no gcc: names the fix
        raise CommandFailed(f"building the FMUs failed: {error}") from error
    for path in built:
        print(f"built {path}")
    return EXIT_OK
