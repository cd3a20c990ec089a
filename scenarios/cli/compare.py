"""``servo-cosim compare A B``: two result folders of the same scenario, variable by variable (``docs/cli.md#compare``).

Argument parsing and printing only; the work is :mod:`servo_cosim.scenarios.workflows.compare`.
"""
from pathlib import Path
import sys

from servo_cosim.scenarios.cli.exit_codes import EXIT_FAILED, EXIT_OK
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.output.compare_plot import write_compare_figure
from servo_cosim.scenarios.output.result_folder import open_result_folder
from servo_cosim.scenarios.output.results import claim_output_folder
from servo_cosim.scenarios.workflows.compare import compare_folders

__all__ = ["PARSER", "add_arguments", "run", "format_differences"]

PARSER = {"help": "compare two result folders of a scenario (exit 0 equal, 1 a variable differs)"}


def add_arguments(parser):
    parser.add_argument("a", metavar="A", help="a result folder (written by servo-cosim run)")
    parser.add_argument("b", metavar="B", help="another result folder of the same scenario")
    parser.add_argument("--rtol", type=float, default=0.0, help="relative tolerance, of |A| (default 0: exact)")
    parser.add_argument("--atol", type=float, default=0.0,
                        help="absolute tolerance, in each variable's unit (default 0: exact)")
    parser.add_argument("--runs", metavar="NAME[,NAME...]", help="compare only these runs")
    parser.add_argument("--out", metavar="DIR",
                        help="where the overlay figures go, <run>.png (default results/<scenario>/compare/)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")


def run(args):
    for option, value in (("--rtol", args.rtol), ("--atol", args.atol)):
        if not value >= 0.0:
            raise ScenarioError(None, option, f"expected a tolerance >= 0; got {value!r}")
    a, b = open_result_folder(args.a, "A"), open_result_folder(args.b, "B")
    runs = [name.strip() for name in args.runs.split(",") if name.strip()] if args.runs else None
    comparison = compare_folders(a, b, rtol=args.rtol, atol=args.atol, runs=runs)
    print(format_differences(comparison))
    if not args.no_plots and comparison.runs:
        out = Path(args.out) if args.out else Path("results") / a.scenario / "compare"
        with claim_output_folder(out):  # one command at a time writes there
            paths = [write_compare_figure(comparison, name, out / f"{name}.png") for name in comparison.runs]
        print(f"drew A and B overlaid: {len(paths)} figure{'s' * (len(paths) > 1)} in {out}/")
    tolerance = f"rtol {args.rtol:g}, atol {args.atol:g}"
    if comparison.ok:
        print(f"compare {a.scenario}: equal, {len(comparison.differences)} variables of {len(comparison.runs)} runs "
              f"({tolerance})")
        return EXIT_OK
    for difference in comparison.mismatches:
        print(f"servo-cosim: compare: {difference.line()}", file=sys.stderr)
    print(f"servo-cosim: compare {a.scenario}: DIFFERENT, {len(comparison.mismatches)} of "
          f"{len(comparison.differences)} variables ({tolerance}): {a.path} and {b.path}", file=sys.stderr)
    return EXIT_FAILED


def format_differences(comparison):
    """The table printed by ``servo-cosim compare``: per run and variable the largest difference and when."""
    header = f"{'run':20s} {'variable':32s} {'largest |B - A|':>16s} {'unit':>8s} {'at t [s]':>10s}  verdict"
    lines = [header, "-" * len(header)]
    for d in comparison.differences:
        if d.note:
            lines.append(f"{d.run:20s} {d.variable:32s} {'-':>16s} {'':>8s} {'-':>10s}  {d.note}")
            continue
        at = f"{d.time:10.6g}" if d.largest > 0.0 else f"{'-':>10s}"
        lines.append(f"{d.run:20s} {d.variable:32s} {d.largest:16.3e} {d.unit:>8s} {at}  "
                     f"{'equal' if d.equal else 'DIFFERS'}")
    return "\n".join(lines)
