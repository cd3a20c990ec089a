"""``servo-cosim plot RESULTS [VARIABLE...]``: a result folder's figures again, or named variables (``docs/cli.md#plot``).

Argument parsing and printing only; the figures are :mod:`servo_cosim.scenarios.output.plots`.
"""
from pathlib import Path

from servo_cosim.scenarios.cli.exit_codes import EXIT_OK
from servo_cosim.scenarios.output.plots import plot_variables, redraw_figures
from servo_cosim.scenarios.output.results import claim_output_folder
from servo_cosim.scenarios.output.result_folder import open_result_folder

__all__ = ["PARSER", "add_arguments", "run"]

PARSER = {"help": "redraw a result folder's figures, or plot named variables with their units"}


def add_arguments(parser):
    parser.add_argument("results", metavar="RESULTS", help="a result folder (written by servo-cosim run)")
    parser.add_argument("variables", nargs="*", metavar="VARIABLE",
                        help="component.variable names to plot against time (default: redraw the run figures)")
    parser.add_argument("--runs", metavar="NAME[,NAME...]", help="only these runs")
    parser.add_argument("--out", metavar="PATH",
                        help="the figure of the variables (default RESULTS/plot.png), or the folder of the "
                             "redrawn figures (default RESULTS)")


def run(args):
    folder = open_result_folder(args.results)
    runs = folder.check_runs([n.strip() for n in args.runs.split(",") if n.strip()] if args.runs else None)
    if args.variables:
        target = Path(args.out) if args.out else folder.path / "plot.png"
        with claim_output_folder(target.parent, "--out" if args.out else "RESULTS"):  # not while a run writes there
            path = plot_variables(folder, args.variables, target, runs)
        print(f"drew {', '.join(args.variables)} of {len(runs)} run{'s' * (len(runs) > 1)}: {path}")
        return EXIT_OK
    with claim_output_folder(Path(args.out) if args.out else folder.path, "--out" if args.out else "RESULTS"):
        paths = redraw_figures(folder, Path(args.out) if args.out else None, runs)
    print(f"redrew {len(paths)} figures from the CSVs in {paths[0].parent}/")
    return EXIT_OK
