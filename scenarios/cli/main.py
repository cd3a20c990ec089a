"""The ``servo-cosim`` command line: ``build``, ``list``, ``run``, ``export-ssp``, ``export-cross-check``,
``export-container``, ``identify``, ``design``.

Argument parsing and printing only; the work is done by
:mod:`scenarios.workflows` and the layers below it. The exit status of
every command is one of :mod:`scenarios.cli.exit_codes`.
"""
import argparse
from pathlib import Path
import signal
import sys
import time
import traceback

import build_fmus
from scenarios.cli import check, design, identify, sweep
from scenarios.cli.exit_codes import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from scenarios import bundled_scenarios
from scenarios.engine import stepping
from scenarios.engine.fmus import load_system
from scenarios.output.results import check_output_folder, default_output_folder
from scenarios.output.ssp import caveats, check_request, export_ssp
from scenarios.spec.errors import ScenarioError, closest
from scenarios.spec.clock import CLOCKS
from scenarios.spec.scenario import ORDERINGS, load
from scenarios.spec.periods import period_warning
from scenarios.spec.settings import apply_settings
from scenarios.workflows.run import run_scenario
from scenarios.workflows import container as fmu_container, cross_check

__all__ = ["main", "console", "format_table"]



def _parser():
    parser = argparse.ArgumentParser(
        prog="servo-cosim",
        description="Friction-compensation co-simulation: build the FMUs, list, run and export scenarios, "
                    "identify the friction model and design the observer gains.")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    build = commands.add_parser("build", parents=[common], help="build the FMUs into dist/")
    build.add_argument("names", nargs="*", metavar="NAME", help="FMUs to build (default all)")
    build.add_argument("--dest", help="output folder (default dist/ of the project)")
    build.add_argument("--params", metavar="FILE",
                       help="parameter file (from identify or design) baked into the controller FMU as its start "
                            "values and named on its page (default scenarios/bundled/parameters/identified_default.toml)")
    build.set_defaults(handler=_build)

    listing = commands.add_parser("list", parents=[common], help="list the bundled scenarios")
    listing.set_defaults(handler=_list)

    run = commands.add_parser("run", parents=[common], help="run a scenario (a bundled name or a .toml file)")
    run.add_argument("scenario", metavar="NAME_OR_FILE")
    run.add_argument("--out", help="output folder (default results/<scenario>/ in the current directory)")
    run.add_argument("--stop-time", type=float, metavar="T", help="override the stop time [s]")
    run.add_argument("--step", type=float, metavar="H", help="override the communication step [s]")
    run.add_argument("--ordering", choices=ORDERINGS, help="override the ordering")
    run.add_argument("--clock", choices=CLOCKS,
                     help="override the time base: seconds (t_k = start + k h) or nanoseconds (libcosim's)")
    run.add_argument("--jobs", type=_positive_int, metavar="N",
                     help="parallel processes (default min(runs, CPUs); 1 runs in this process)")
    run.add_argument("--runs", metavar="NAME[,NAME...]", help="run only these runs")
    _add_set_option(run)
    run.add_argument("--fmu-dir", help="folder of ready-built servo-cosim FMUs, used as they are "
                                       "(default dist/, built when stale)")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    run.add_argument("--verbose", action="store_true", help="print every FMU log message, not only warnings")
    run.set_defaults(handler=_run)

    export = commands.add_parser(
        "export-ssp", parents=[common], help="write one run of a scenario as an SSP 1.0 package (e.g. for libcosim)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Write one run of a scenario as an SSP 1.0 package: SystemStructure.ssd (components, "
                    "connections, the fixed step as libcosim's osp:FixedStepAlgorithm), the FMUs and the "
                    "run's parameter values (.ssv) under resources/.",
        epilog="SSP has no step ordering and no connection delay. A fixed-step SSP master such as libcosim\n"
               "steps Jacobi (every component from the outputs of the previous communication point): a\n"
               "Gauss-Seidel scenario such as paper then runs as with --ordering jacobi (the plant applies\n"
               "each torque one step later), and a connection with a delay is connected directly. libcosim\n"
               "also counts time in whole nanoseconds: its run equals, bit for bit, servo-cosim's\n"
               "`run NAME --ordering jacobi --clock nanoseconds` (with the default clock the two differ\n"
               "by round-off, which the loop amplifies to about 1e-6 rad at slow velocity reversals).")
    export.add_argument("scenario", metavar="NAME_OR_FILE")
    export.add_argument("--run", metavar="RUN", help="the run to export (default: the scenario's principal run)")
    export.add_argument("--out", required=True, metavar="FILE.ssp", help="the package to write (replaced atomically)")
    export.add_argument("--fmu-dir", help="folder of the servo-cosim FMUs (default dist/, built when stale)")
    _add_set_option(export)
    export.set_defaults(handler=_export_ssp)

    checks = commands.add_parser(
        "export-cross-check", parents=[common], help="write the FMUs as FMI Cross-Check folders (FMU, inputs, "
                                                     "reference outputs, options, readme)",
        description="Write one FMI Cross-Check folder per FMU, fmus/2.0/cs/<platform>/servo-cosim/<version>/<Model>/, "
                    "with <Model>.fmu, <Model>_in.csv, <Model>_ref.csv (computed by the FMU through fmpy's "
                    "simulate_fmu), <Model>_ref.opt and ReadMe.md.")
    checks.add_argument("--out", default="cross-check", metavar="DIR",
                        help="the repository folder to write into (default cross-check/)")
    checks.set_defaults(handler=_export_cross_check)

    packed = commands.add_parser(
        "export-container", parents=[common], help="write one run of a scenario as one FMI 2.0 co-simulation FMU "
                                                   "(an fmu-manipulation-toolbox container)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Write the closed loop of one run as one FMI 2.0 co-simulation FMU built by "
                    "fmu-manipulation-toolbox: the scenario's FMUs, connections, step and the run's values as "
                    "start values; the recorded variables as outputs (with units), the unconnected inputs and the "
                    "reference's parameters as inputs and parameters.",
        epilog="Gauss-Seidel scenarios use the toolbox's sequential mode (declared order), Jacobi its default\n"
               "mode. A connection delay cannot be expressed: it is connected directly (a note says so).")
    packed.add_argument("scenario", metavar="NAME_OR_FILE")
    packed.add_argument("--run", metavar="RUN", help="the run to export (default: the scenario's principal run)")
    packed.add_argument("--out", required=True, metavar="FILE.fmu", help="the FMU to write (replaced atomically)")
    packed.add_argument("--fmu-dir", help="folder of the servo-cosim FMUs (default dist/, built when stale)")
    packed.set_defaults(handler=_export_container)

    identify_parser = commands.add_parser(
        "identify", parents=[common], help="identify the friction model on a plant FMU (docs/method.md#identification)")
    identify.add_arguments(identify_parser)
    identify_parser.set_defaults(handler=identify.run)

    check_parser = commands.add_parser(
        "check", parents=[common], help="run a scenario and compare it with its reference CSV (exit 0 match, 1 mismatch)")
    check.add_arguments(check_parser)
    check_parser.set_defaults(handler=check.run)

    design_parser = commands.add_parser(
        "design", parents=[common], help="check or choose the observer gains by local stability (docs/method.md#stability)")
    design.add_arguments(design_parser)
    design_parser.set_defaults(handler=design.run)

    sweep_parser = commands.add_parser(
        "sweep", parents=[common], help="run a study: a scenario over a grid of values and random samples")
    sweep.add_arguments(sweep_parser, _positive_int)
    sweep_parser.set_defaults(handler=sweep.run)
    return parser


def _add_set_option(parser):
    parser.add_argument("--set", action="append", default=[], metavar="COMPONENT.VARIABLE=VALUE", dest="settings",
                        help="set a parameter for every run (repeatable; a TOML value such as 0.5, 3, true or "
                             "[1.0, 2.0]), checked like a scenario value and recorded in summary.json")


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def _build(args):
    dest = Path(args.dest) if args.dest else build_fmus.DIST
    unknown = [n for n in args.names if n not in build_fmus.FMUS]
    if unknown:
        raise ScenarioError(None, None, f"unknown FMU '{unknown[0]}'{closest(unknown[0], build_fmus.FMUS)}; "
                                        f"choose from {', '.join(build_fmus.FMUS)}")
    try:
        built = build_fmus.build(args.names or None, dest, args.params)
        if dest.resolve() == Path(build_fmus.DIST).resolve():
            stepping.build()  # the master's C stepping loop lives in dist/ too
    except ValueError as error:  # a parameter file that is unreadable or refused: names the file and value
        raise ScenarioError(None, None, str(error)) from None
    except build_fmus.NativeLayerError as error:  # e.g. no gcc: the message names the fix
        print(f"servo-cosim: error: building the FMUs failed: {error}", file=sys.stderr)
        return EXIT_FAILED
    for path in built:
        print(f"built {path}")
    return EXIT_OK


def _list(args):
    for name in bundled_scenarios():
        try:
            scenario = load(name)
            line = f"{scenario.description}  [{len(scenario.runs)} run{'s' * (len(scenario.runs) > 1)}, " \
                   f"{scenario.experiment.stop - scenario.experiment.start:g} s]"
        except ScenarioError as error:
            line = f"(broken: {error})"
        print(f"{name:18s} {line}")
    return EXIT_OK


def _fmt(value, spec=".3e"):
    return "-" if value is None else format(value, spec)


def format_table(summary):
    """The metrics table printed after ``servo-cosim run`` (errors in rad)."""
    baseline = (summary.get("metrics") or {}).get("baseline") or "baseline"
    header = (f"{'run':20s} {'mode':>5s} {'RMS error':>11s} {'max error':>11s} {'reversal pk':>11s} "
              f"{'RMS(' + baseline + ')/RMS':>18s}  status")
    lines = [header, "-" * len(header)]
    for entry in summary["runs"]:
        ratio = entry["improvement_over_baseline"]
        status = "ok" if entry["status"] == "ok" else f"{entry['status']} at step {entry['steps_done']}/{entry['n_steps']}"
        mode = "-" if entry["mode"] is None else str(entry["mode"])
        lines.append(f"{entry['name']:20s} {mode:>5s} {_fmt(entry['rms_error']):>11s} "
                     f"{_fmt(entry['max_error']):>11s} {_fmt(entry['reversal_peak_error']):>11s} "
                     f"{_fmt(ratio, '.2f'):>18s}  {status}")
    return "\n".join(lines)


def _selected_runs(scenario, text):
    """The run names of ``--runs`` (None: all), each checked."""
    if text is None:
        return None
    known = [run.name for run in scenario.runs]
    runs = [name.strip() for name in text.split(",") if name.strip()]
    if not runs:
        raise ScenarioError(scenario.path, "--runs", f"no run name given; runs: {', '.join(known)}")
    known_set, given = set(known), set()  # sets: linear in the number of runs
    for name in runs:
        if name not in known_set:
            raise ScenarioError(scenario.path, "--runs", f"no run named '{name}'{closest(name, known)}; "
                                                         f"runs: {', '.join(known)}")
        if name in given:
            raise ScenarioError(scenario.path, "--runs", f"'{name}' is listed twice; give each run once")
        given.add(name)
    return runs


def _failure_lines(outcome, path):
    """One stderr line per failure; runs that failed at set-up alike share one line."""
    lines, setup = [], {}
    for entry in outcome.summary["runs"]:
        result = outcome.results[entry["name"]]
        if result.status == "diverged":
            lines.append(f"servo-cosim: {result.message}")
        if result.status != "failed":
            continue
        if result.failure is None or result.failure.phase != "setup":
            lines.append(f"servo-cosim: {result.message}")
            continue
        setup.setdefault(result.failure.describe(), []).append(result.name)
    for text, names in setup.items():
        which = ("every run" if len(names) == len(outcome.results) > 1 else
                 f"run{'s' * (len(names) > 1)} {', '.join(repr(name) for name in names)}")
        lines.append(f"servo-cosim: error: {path}: {which}: {text} (at set-up, before the first step: "
                     f"check the parameter values)")
    return lines


def _run(args):
    started = time.perf_counter()
    scenario = load(args.scenario, stop=args.stop_time, step=args.step, ordering=args.ordering, clock=args.clock)
    apply_settings(scenario, args.settings)
    runs = _selected_runs(scenario, args.runs)
    out_dir = Path(args.out) if args.out else default_output_folder(scenario)
    check_output_folder(out_dir)  # before building or running anything
    system = _bound_system(scenario, args)
    for warning in dict.fromkeys(period_warning(system, run) for run in runs or [r.name for r in scenario.runs]):
        if warning:
            print(f"servo-cosim: warning: {scenario.path}: {warning}", file=sys.stderr)
    try:
        outcome = run_scenario(system, out_dir, jobs=args.jobs, runs=runs, plots=not args.no_plots,
                               forward_level=0 if args.verbose else 1, echo=print, started=started)
    except OSError as error:  # e.g. a full disk: the results could not be written
        if args.debug:
            traceback.print_exc()
        print(f"servo-cosim: error: cannot write the results: {error}", file=sys.stderr)
        return EXIT_FAILED
    print()
    print(format_table(outcome.summary))
    print()
    for line in _failure_lines(outcome, scenario.path):
        print(line, file=sys.stderr)
    figures = f", {len(outcome.figures)} figures" if outcome.figures else ""
    print(f"wrote {sum(1 for e in outcome.summary['runs'] if e['csv'])} CSV files, summary.json{figures} "
          f"to {out_dir}/ in {time.perf_counter() - started:.1f} s")
    if outcome.interrupted:
        print("servo-cosim: interrupted; the results are partial (summary.json: \"complete\": false)",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if any(result.status == "failed" and result.phase == "setup" for result in outcome.results.values()):
        return EXIT_USAGE  # the FMU refused the scenario's values: a configuration error
    return EXIT_FAILED if outcome.failed else EXIT_OK


class _BuildFailed(Exception):
    """Building an FMU failed (reported already): not the user's scenario, exit 1."""


def _bound_system(scenario, args):
    """The scenario bound to its FMUs (``--fmu-dir``), building stale servo-cosim FMUs first."""
    try:
        return load_system(scenario, fmu_dir=args.fmu_dir, echo=print)
    except ScenarioError:
        raise
    except Exception as error:
        if args.debug:
            traceback.print_exc()
        print(f"servo-cosim: error: building the FMUs failed: {error}", file=sys.stderr)
        raise _BuildFailed from None


def _export_ssp(args):
    scenario = apply_settings(load(args.scenario), args.settings)
    run = check_request(scenario, args.run, args.out)  # before any FMU is built
    system = _bound_system(scenario, args)
    out = export_ssp(system, args.out, run)
    experiment = system.experiment
    print(f"wrote {out}: scenario {scenario.name}, run {run}, {len(system.components)} components, "
          f"{len(scenario.connections)} connections, {experiment.start:g}-{experiment.stop:g} s at a fixed "
          f"step of {experiment.step:g} s")
    for note in caveats(system):
        print(f"note: {note}")
    return EXIT_OK


def _export_cross_check(args):
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ScenarioError(None, "--out", f"'{out}' is a file; give a folder")
    for folder in cross_check.export_cross_check(out, echo=print):
        inputs = ", ".join(folder.inputs) if folder.inputs else "no inputs"
        print(f"wrote {folder.path}/: {inputs}; {len(folder.outputs)} outputs, "
              f"{folder.options['StartTime']:g}-{folder.options['StopTime']:g} s at {folder.options['StepSize']:g} s")
    return EXIT_OK


def _export_container(args):
    scenario = load(args.scenario)
    run = fmu_container.check_request(scenario, args.run, args.out)  # before any FMU is built
    system = _bound_system(scenario, args)
    rules = fmu_container.export_container(system, args.out, run)
    experiment = system.experiment
    mode = "sequential (Gauss-Seidel, declared order)" if rules.sequential else "parallel (Jacobi)"
    print(f"wrote {args.out}: scenario {scenario.name}, run {run}, {len(system.components)} FMUs, "
          f"{len(rules.links)} links, {len(rules.outputs)} outputs, {len(rules.inputs)} inputs and parameters, "
          f"step {experiment.step:g} s, {mode}")
    for note in fmu_container.caveats(system):
        print(f"note: {note}")
    return EXIT_OK


def main(argv=None):
    """Entry point of the ``servo-cosim`` console script; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except ScenarioError as error:
        if args.debug:
            traceback.print_exc()
        print(f"servo-cosim: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except _BuildFailed:
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("servo-cosim: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def console():
    """The ``servo-cosim`` console script: :func:`main`, then exit with its status."""
    status = main()
    if status == EXIT_INTERRUPTED:
        # The partial results are written. Further Ctrl-C presses while the interpreter
        # shuts down (pythonfmu finalizes its Python) are ignored, so the status stays 130.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(status)


if __name__ == "__main__":
    console()
