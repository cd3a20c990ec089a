"""``servo-cosim sweep STUDY.toml``: argument parsing and printing only.

The work is :mod:`servo_cosim.scenarios.workflows.sweep`.
"""
import csv
from pathlib import Path
import sys
import time

from servo_cosim.scenarios.cli.common import add_fmu_dir, add_native, bound_system, positive_int
from servo_cosim.scenarios.cli.exit_codes import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK
from servo_cosim.scenarios.output.results import check_output_folder
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.language.study import load_study
from servo_cosim.scenarios.workflows.run import available_cpus
from servo_cosim.scenarios.workflows.sweep import check_dask_address, prepare, sweep

__all__ = ["PARSER", "add_arguments", "run", "format_cases"]

PARSER = {"help": "run a study: a scenario over a grid of values and random samples"}


def add_arguments(parser):
    parser.add_argument("study", metavar="STUDY", help="a study .toml file, or a bundled study (robustness)")
    parser.add_argument("--out", help="output folder (default results/<study>/); its finished cases are kept")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=positive_int, metavar="N",
                       help="worker processes on this computer (default: the CPUs available; 1 runs here)")
    where.add_argument("--dask", metavar="ADDRESS",
                       help="run the cases on a Dask distributed cluster: its scheduler's address "
                            "(tcp://host:8786), or local:N to start a local cluster of N worker processes")
    add_fmu_dir(parser)
    add_native(parser)
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")


def run(args):
    started = time.perf_counter()
    study = load_study(args.study)
    out_dir = Path(args.out) if args.out else Path("results") / study.name
    check_output_folder(out_dir)
    if args.dask:
        check_dask_address(args.dask)  # before anything is built or bound
    bound_system(load(study.scenario, stop=study.stop, step=study.step, native=args.native),
                 args.fmu_dir)  # builds stale FMUs
    prepared = prepare(study, fmu_dir=args.fmu_dir, echo=print, native=args.native)
    for warning in prepared.warnings:
        print(f"servo-cosim: warning: {prepared.scenario.path}: {warning}", file=sys.stderr)
    jobs = args.jobs or available_cpus()
    summary = sweep(prepared, out_dir, jobs=jobs, dask=args.dask, plots=not args.no_plots, echo=print)
    print()
    print(format_cases(out_dir / "cases.csv", prepared))
    print()
    statuses = ", ".join(f"{n} {s}" for s, n in sorted(summary["statuses"].items()))
    figures = f", {len(summary['figures'])} figures" if summary.get("figures") else ""
    print(f"wrote cases.csv ({statuses}), study.json{figures} to {out_dir}/ in {time.perf_counter() - started:.1f} s")
    if summary["interrupted"]:
        print("servo-cosim: interrupted; the finished cases are kept (run the same command again to resume)",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK if summary["complete"] else EXIT_FAILED


def format_cases(path, prepared):
    """The table printed after a sweep: one line per case, RMS error [rad] and ratio of each run."""
    with open(path, newline="", encoding="utf-8") as stream:
        rows = list(csv.DictReader(stream))
    labels = [axis.name for axis in prepared.study.axes] + (["sample"] if prepared.study.sample_count else [])
    width = max([len(label) for label in labels] + [len(str(row.get(label, ""))) for row in rows for label in labels]
                + [4])
    runs = prepared.runs
    header = " ".join(f"{label:{width}s}" for label in labels) + "".join(
        f" {run[:17]:>17s} {'ratio':>6s}" for run in runs) + "  status"
    lines = [header, "-" * len(header)]
    cases = {}
    for row in rows:
        cases.setdefault(row["case"], []).append(row)
    for case_rows in cases.values():
        by_run = {row["run"]: row for row in case_rows}
        text = " ".join(f"{case_rows[0].get(label, ''):{width}s}" for label in labels)
        for run in runs:
            row = by_run.get(run, {})
            rms, ratio = row.get("rms_error") or "", row.get("improvement_over_baseline") or ""
            text += f" {float(rms):17.3e}" if rms else f" {'-':>17s}"
            text += f" {float(ratio):6.3g}" if ratio else f" {'-':>6s}"
        bad = sorted({row["status"] for row in case_rows} - {"ok"})
        lines.append(text + "  " + (", ".join(bad) if bad else "ok"))
    return "\n".join(lines)
