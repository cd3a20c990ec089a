"""``servo-cosim check``: run a scenario's checked run and compare it with its reference CSV.

Argument parsing and printing only; the work is :mod:`servo_cosim.scenarios.workflows.check`.
"""
from pathlib import Path
import sys

from servo_cosim.scenarios.cli.common import add_fmu_dir, add_native, bound_system
from servo_cosim.scenarios.cli.exit_codes import EXIT_FAILED, EXIT_OK
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.workflows.check import compare, read_reference, reference_path, simulate, write_reference
from servo_cosim.scenarios.output.check_plot import write_check_figure

__all__ = ["PARSER", "add_arguments", "run"]

PARSER = {"help": "run a scenario and compare it with its reference CSV (exit 0 match, 1 mismatch)"}


def add_arguments(parser):
    parser.add_argument("scenario", metavar="NAME_OR_FILE")
    parser.add_argument("--reference", metavar="FILE",
                        help="the reference CSV (default: [check] reference, else <name>_ref.csv beside the scenario)")
    parser.add_argument("--rtol", type=float, help="relative tolerance of every variable (default: [check])")
    parser.add_argument("--atol", type=float, help="absolute tolerance of every variable (default: [check])")
    parser.add_argument("--update", action="store_true",
                        help="write the run as the reference (atomically) instead of comparing")
    parser.add_argument("--out", metavar="DIR",
                        help="where a failed check draws the run against its reference band "
                             "(default results/<name>/check/)")
    add_fmu_dir(parser)
    add_native(parser)


def run(args):
    scenario = load(args.scenario, native=args.native)  # errors in the file before any run
    for option, value in (("--rtol", args.rtol), ("--atol", args.atol)):
        if value is not None and not value >= 0.0:
            raise ScenarioError(None, option, f"expected a tolerance >= 0; got {value!r}")
    reference = Path(args.reference) if args.reference else reference_path(scenario)
    if not args.update and not reference.is_file():
        given = f" --reference {args.reference}" if args.reference else ""
        raise ScenarioError(scenario.path, "--reference" if given else "check.reference",
                            f"no reference file {reference}; write it with `servo-cosim check "
                            f"{args.scenario}{given} --update`")
    if not args.update:
        read_reference(reference, "--reference" if args.reference else "check.reference", args.scenario)  # before any run
    bound_system(scenario, args.fmu_dir)  # stale FMUs built here: a failed build is not a failed check
    trajectory = simulate(scenario.path, fmu_dir=args.fmu_dir, native=args.native)
    window = (f"run {trajectory.run}, {trajectory.scenario.experiment.start:g}-"
              f"{trajectory.scenario.experiment.stop:g} s, every {trajectory.scenario.decimation} steps")
    if args.update:
        path = write_reference(trajectory, reference)
        print(f"wrote {path} ({len(trajectory.data)} rows, {window})")
        return EXIT_OK
    comparison = compare(trajectory, reference, rtol=args.rtol, atol=args.atol)
    if comparison.ok:
        print(f"check {scenario.name}: ok, {len(comparison.compared) - 1} variables within their tolerances "
              f"of {reference} ({window})")
        return EXIT_OK
    for line in comparison.report().splitlines():
        print(f"servo-cosim: check {scenario.name}: {line}", file=sys.stderr)
    out = Path(args.out) if args.out else Path("results") / scenario.name / "check"
    try:
        figure = write_check_figure(trajectory, comparison, out / f"{scenario.name}_check.png")
        print(f"drew the run against its reference band: {figure}", file=sys.stderr)
    except (OSError, ValueError) as error:
        print(f"servo-cosim: no figure: {error}", file=sys.stderr)
    print(f"servo-cosim: check {scenario.name}: FAILED, {len(comparison.mismatches)} of "
          f"{len(comparison.compared) - 1} variables outside their tolerances of {reference} ({window})",
          file=sys.stderr)
    return EXIT_FAILED
