"""``servo-cosim export-cross-check``: the FMUs as FMI Cross-Check folders (``docs/cli.md#export-cross-check``)."""
from pathlib import Path

from servo_cosim.scenarios.cli.common import add_fmu_dir, add_native, announce_fmu_folder
from servo_cosim.scenarios.cli.exit_codes import EXIT_OK
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.workflows import cross_check

__all__ = ["PARSER", "add_arguments", "run"]

PARSER = {
    "help": "write the FMUs as FMI Cross-Check folders (FMU, inputs, reference outputs, options, readme)",
    "description": "Write one FMI Cross-Check folder per FMU, fmus/2.0/cs/<platform>/servo-cosim/<version>/<Model>/, "
                   "with <Model>.fmu, <Model>_in.csv, <Model>_ref.csv (computed by the FMU through fmpy's "
                   "simulate_fmu), <Model>_ref.opt and ReadMe.md.",
}


def add_arguments(parser):
    parser.add_argument("--out", default="cross-check", metavar="DIR",
                        help="the repository folder to write into (default cross-check/)")
    add_fmu_dir(parser)
    add_native(parser)


def run(args):
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ScenarioError(None, "--out", f"'{out}' is a file; give a folder")
    announce_fmu_folder(args.fmu_dir)
    for folder in cross_check.export_cross_check(out, echo=print, fmu_dir=args.fmu_dir, native=args.native):
        inputs = ", ".join(folder.inputs) if folder.inputs else "no inputs"
        print(f"wrote {folder.path}/: {inputs}; {len(folder.outputs)} outputs, "
              f"{folder.options['StartTime']:g}-{folder.options['StopTime']:g} s at {folder.options['StepSize']:g} s")
    return EXIT_OK
