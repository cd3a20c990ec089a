"""``servo-cosim export-container``: one run of a scenario as one FMI 2.0 co-simulation FMU
(``docs/cli.md#export-container``)."""
import argparse

from servo_cosim.scenarios.cli.common import add_fmu_dir, add_native, bound_system
from servo_cosim.scenarios.cli.exit_codes import EXIT_OK
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.workflows import container

__all__ = ["PARSER", "add_arguments", "run"]

PARSER = {
    "help": "write one run of a scenario as one FMI 2.0 co-simulation FMU (an fmu-manipulation-toolbox container)",
    "formatter_class": argparse.RawDescriptionHelpFormatter,
    "description": "Write the closed loop of one run as one FMI 2.0 co-simulation FMU built by "
                   "fmu-manipulation-toolbox: the scenario's FMUs, connections, step and the run's values as "
                   "start values; the recorded variables as outputs (with units), the unconnected inputs and the "
                   "reference's parameters as inputs and parameters.",
    "epilog": "Gauss-Seidel scenarios use the toolbox's sequential mode (declared order), Jacobi its default\n"
              "mode. A connection delay cannot be expressed: it is connected directly (a note says so).",
}


def add_arguments(parser):
    parser.add_argument("scenario", metavar="NAME_OR_FILE")
    parser.add_argument("--run", metavar="RUN", help="the run to export (default: the scenario's principal run)")
    parser.add_argument("--out", required=True, metavar="FILE.fmu", help="the FMU to write (replaced atomically)")
    add_fmu_dir(parser)
    add_native(parser)


def run(args):
    scenario = load(args.scenario, native=args.native)
    run_name = container.check_request(scenario, args.run, args.out)  # before any FMU is built
    system = bound_system(scenario, args.fmu_dir)
    rules = container.export_container(system, args.out, run_name)
    experiment = system.experiment
    mode = "sequential (Gauss-Seidel, declared order)" if rules.sequential else "parallel (Jacobi)"
    print(f"wrote {args.out}: scenario {scenario.name}, run {run_name}, {len(system.components)} FMUs, "
          f"{len(rules.links)} links, {len(rules.outputs)} outputs, {len(rules.inputs)} inputs and parameters, "
          f"step {experiment.step:g} s, {mode}")
    for note in container.caveats(system):
        print(f"note: {note}")
    return EXIT_OK
