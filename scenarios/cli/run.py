"""``servo-cosim run``: run every run of a scenario and write its results (``docs/cli.md#run``)."""
from pathlib import Path
import sys
import time

from servo_cosim.scenarios.cli.common import (CommandFailed, add_fmu_dir, add_native, add_set_option, bound_system,
                                              positive_int)
from servo_cosim.scenarios.cli.exit_codes import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from servo_cosim.scenarios.output.results import claim_output_folder, default_output_folder
from servo_cosim.scenarios.language.clock import CLOCKS
from servo_cosim.scenarios.language.periods import period_warning
from servo_cosim.scenarios.language.scenario import ORDERINGS, load
from servo_cosim.scenarios.language.settings import apply_settings
from servo_cosim.scenarios.workflows.run import run_scenario, select_runs

__all__ = ["PARSER", "add_arguments", "run", "format_table", "selected_runs"]

PARSER = {"help": "run a scenario (a bundled name or a .toml file)"}


def add_arguments(parser):
    parser.add_argument("scenario", metavar="NAME_OR_FILE")
    parser.add_argument("--out", help="output folder (default results/<scenario>/ in the current directory)")
    parser.add_argument("--stop-time", type=float, metavar="T", help="override the stop time [s]")
    parser.add_argument("--step", type=float, metavar="H", help="override the communication step [s]")
    parser.add_argument("--ordering", choices=ORDERINGS, help="override the ordering")
    parser.add_argument("--clock", choices=CLOCKS,
                        help="override the time base: seconds (t_k = start + k h) or nanoseconds (libcosim's)")
    parser.add_argument("--jobs", type=positive_int, metavar="N",
                        help="parallel processes (default min(runs, CPUs); 1 runs in this process)")
    parser.add_argument("--runs", metavar="NAME[,NAME...]", help="run only these runs")
    add_set_option(parser)
    add_fmu_dir(parser)
    add_native(parser)
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--mat", action="store_true",
                        help="also write each run as <run>.mat, the MAT v4 result Dymola and OMEdit plot")
    parser.add_argument("--verbose", action="store_true", help="print every FMU log message, not only warnings")


def run(args):
    started = time.perf_counter()
    scenario = load(args.scenario, stop=args.stop_time, step=args.step, ordering=args.ordering, clock=args.clock,
                    native=args.native)
    apply_settings(scenario, args.settings)
    runs = selected_runs(scenario, args.runs)
    out_dir = Path(args.out) if args.out else default_output_folder(scenario)
    with claim_output_folder(out_dir):  # before building or running anything: writable, and no other run there
        return _run(args, scenario, runs, out_dir, started)


def _run(args, scenario, runs, out_dir, started):
    system = bound_system(scenario, args.fmu_dir)
    for warning in dict.fromkeys(period_warning(system, run) for run in runs or [r.name for r in scenario.runs]):
        if warning:
            print(f"servo-cosim: warning: {scenario.path}: {warning}", file=sys.stderr)
    try:
        outcome = run_scenario(system, out_dir, jobs=args.jobs, runs=runs, plots=not args.no_plots,
                               mat=args.mat, forward_level=0 if args.verbose else 1, echo=print, started=started)
    except OSError as error:  # e.g. a full disk: the results could not be written
        raise CommandFailed(f"cannot write the results: {error}") from error
    print()
    print(format_table(outcome.summary))
    print()
    for line in _failure_lines(outcome, scenario.path):
        print(line, file=sys.stderr)
    figures = f", {len(outcome.figures)} figures" if outcome.figures else ""
    mats = sum(1 for e in outcome.summary["runs"] if (out_dir / f"{e['name']}.mat").is_file()) if args.mat else 0
    figures = (f", {mats} MAT files" if mats else "") + figures
    print(f"wrote {sum(1 for e in outcome.summary['runs'] if e['csv'])} CSV files, summary.json{figures} "
          f"to {out_dir}/ in {time.perf_counter() - started:.1f} s")
    if outcome.interrupted:
        print("servo-cosim: interrupted; the results are partial (summary.json: \"complete\": false)",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if any(result.status == "failed" and result.phase == "setup" for result in outcome.results.values()):
        return EXIT_USAGE  # the FMU refused the scenario's values: a configuration error
    return EXIT_FAILED if outcome.failed else EXIT_OK


def _fmt(value, spec=".3e"):
    return "-" if value is None else format(value, spec)


def format_table(summary):
    """The metrics table printed after ``servo-cosim run`` (errors in rad).

    The errors of a partial run (stopped before its last step) cover the
    steps it ran only: they are marked ``*`` and explained under the table;
    such a run has no ratio to the baseline.
    """
    baseline = (summary.get("metrics") or {}).get("baseline") or "baseline"
    header = (f"{'run':20s} {'mode':>5s} {'RMS error':>11s} {'max error':>11s} {'reversal pk':>11s} "
              f"{'RMS(' + baseline + ')/RMS':>18s}  status")
    lines, notes = [header, "-" * len(header)], []
    experiment = summary["experiment"]
    for entry in summary["runs"]:
        ratio = entry["improvement_over_baseline"]
        status = ("ok" if entry["status"] == "ok"
                  else f"{entry['status']} at step {entry['steps_done']}/{entry['n_steps']}")
        mode = "-" if entry["mode"] is None else str(entry["mode"])
        partial = entry["rms_error"] is not None and entry["steps_done"] < entry["n_steps"]
        mark = "*" if partial else ""
        if partial:
            end = experiment["start"] + entry["steps_done"] * experiment["step"]
            notes.append(f"* {entry['name']}: partial ({entry['status']}), errors over t = {experiment['start']:g} "
                         f"to {end:.6g} s only ({entry['steps_done']} of {entry['n_steps']} steps); no ratio")
        lines.append(f"{entry['name']:20s} {mode:>5s} {_fmt(entry['rms_error']) + mark:>11s} "
                     f"{_fmt(entry['max_error']) + mark:>11s} {_fmt(entry['reversal_peak_error']) + mark:>11s} "
                     f"{_fmt(ratio, '.2f'):>18s}  {status}")
    return "\n".join(lines + notes)


def selected_runs(scenario, text):
    """The run names of ``--runs`` (None: all), each checked (:func:`~servo_cosim.scenarios.workflows.run.select_runs`)."""
    if text is None:
        return None
    return select_runs(scenario, [name.strip() for name in text.split(",") if name.strip()])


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
