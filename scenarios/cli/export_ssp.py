"""``servo-cosim export-ssp``: one run of a scenario as an SSP 1.0 package (``docs/cli.md#export-ssp``)."""
import argparse

from servo_cosim.scenarios.cli.common import add_fmu_dir, add_native, add_set_option, bound_system
from servo_cosim.scenarios.cli.exit_codes import EXIT_OK
from servo_cosim.scenarios.output.ssp import caveats, check_request, export_ssp
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.language.settings import apply_settings

__all__ = ["PARSER", "add_arguments", "run"]

PARSER = {
    "help": "write one run of a scenario as an SSP 1.0 package (e.g. for libcosim)",
    "formatter_class": argparse.RawDescriptionHelpFormatter,
    "description": "Write one run of a scenario as an SSP 1.0 package: SystemStructure.ssd (components, "
                   "connections, the fixed step as libcosim's osp:FixedStepAlgorithm), the FMUs and the "
                   "run's parameter values (.ssv) under resources/.",
    "epilog": "SSP has no step ordering and no connection delay. A fixed-step SSP master such as libcosim\n"
              "steps Jacobi (every component from the outputs of the previous communication point): a\n"
              "Gauss-Seidel scenario such as paper then runs as with --ordering jacobi (the plant applies\n"
              "each torque one step later), and a connection with a delay is connected directly. libcosim\n"
              "also counts time in whole nanoseconds: its run equals, bit for bit, servo-cosim's\n"
              "`run NAME --ordering jacobi --clock nanoseconds` (with the default clock the two differ\n"
              "by round-off, which the loop amplifies to about 1e-6 rad at slow velocity reversals).",
}


def add_arguments(parser):
    parser.add_argument("scenario", metavar="NAME_OR_FILE")
    parser.add_argument("--run", metavar="RUN", help="the run to export (default: the scenario's principal run)")
    parser.add_argument("--out", required=True, metavar="FILE.ssp", help="the package to write (replaced atomically)")
    add_fmu_dir(parser)
    add_native(parser)
    add_set_option(parser)


def run(args):
    scenario = apply_settings(load(args.scenario, native=args.native), args.settings)
    run_name = check_request(scenario, args.run, args.out)  # before any FMU is built
    system = bound_system(scenario, args.fmu_dir)
    out = export_ssp(system, args.out, run_name)
    experiment = system.experiment
    print(f"wrote {out}: scenario {scenario.name}, run {run_name}, {len(system.components)} components, "
          f"{len(scenario.connections)} connections, {experiment.start:g}-{experiment.stop:g} s at a fixed "
          f"step of {experiment.step:g} s")
    for note in caveats(system):
        print(f"note: {note}")
    return EXIT_OK
