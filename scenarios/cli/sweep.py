"""``servo-cosim sweep STUDY.toml``: argument parsing and printing only.

The work is :mod:`servo_cosim.scenarios.workflows.sweep`.
"""
import csv
from pathlib import Path
import sys
import time

from servo_cosim.scenarios.cli.common import CommandFailed, add_fmu_dir, add_native, bound_system, positive_int
from servo_cosim.scenarios.cli.exit_codes import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK
from servo_cosim.scenarios.output.results import check_output_folder
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.language.study import load_study
from servo_cosim.scenarios.workflows.run import available_cpus
from servo_cosim.scenarios.workflows.study_mat import write_cases_mat
from servo_cosim.scenarios.workflows.sweep import MAX_WORKERS, ClusterLost, check_workers, prepare, sweep

__all__ = ["PARSER", "add_arguments", "run", "format_cases", "TABLE_CASES"]

#: The most cases the table printed after a sweep shows (all of them are in cases.csv).
TABLE_CASES = 50

PARSER = {"help": "run a study: a scenario over a grid of values and random samples"}


def add_arguments(parser):
    parser.add_argument("study", metavar="STUDY", help="a study .toml file, or a bundled study (robustness)")
    parser.add_argument("--out", help="output folder (default results/<study>/); its finished cases are kept")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=positive_int, metavar="N",
                       help=f"worker processes on this computer, 1 to {MAX_WORKERS} (default: the CPUs available; "
                            f"1 runs here)")
    where.add_argument("--dask", metavar="ADDRESS",
                       help="run the cases on a Dask distributed cluster: its scheduler's address "
                            "(tcp://host:8786), or local:N to start a local cluster of N worker processes")
    add_fmu_dir(parser)
    add_native(parser)
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--mat", action="store_true",
                        help="also write the metrics of cases.csv as cases.mat, a MAT v4 result Dymola and OMEdit open")


def run(args):
    started = time.perf_counter()
    study = load_study(args.study)
    out_dir = Path(args.out) if args.out else Path("results") / study.name
    check_output_folder(out_dir)
    jobs = args.jobs or available_cpus()
    check_workers(jobs, args.dask)  # before anything is built or bound
    bound_system(load(study.scenario, stop=study.stop, step=study.step, native=args.native),
                 args.fmu_dir)  # builds stale FMUs
    prepared = prepare(study, fmu_dir=args.fmu_dir, echo=print, native=args.native)
    for warning in prepared.warnings:
        print(f"servo-cosim: warning: {prepared.scenario.path}: {warning}", file=sys.stderr)
    try:
        summary = sweep(prepared, out_dir, jobs=jobs, dask=args.dask, plots=not args.no_plots, echo=print)
    except ClusterLost as error:
        raise CommandFailed(str(error)) from None
    if args.mat:
        write_cases_mat(out_dir / "cases.csv", out_dir / "cases.mat", prepared)
    print()
    print(format_cases(out_dir / "cases.csv", prepared))
    print()
    statuses = ", ".join(f"{n} {s}" for s, n in sorted(summary["statuses"].items()))
    figures = f", {len(summary['figures'])} figures" if summary.get("figures") else ""
    figures = (", cases.mat" if args.mat else "") + figures
    files = summary["case_files"]
    invalid = (f", {files['invalid_run_again']} case files that held no finished result of their case run again"
               if files["invalid_run_again"] else "")
    print(f"cases: {files['kept']} already in {out_dir / 'cases'}, {files['run']} run{invalid}")
    print(f"wrote cases.csv ({statuses}), study.json{figures} to {out_dir}/ in {time.perf_counter() - started:.1f} s")
    if summary["interrupted"]:
        print("servo-cosim: interrupted; the finished cases are kept (run the same command again to resume)",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK if summary["complete"] else EXIT_FAILED


def format_cases(path, prepared, limit=TABLE_CASES):
    """The table printed after a sweep: one line per case (the first ``limit``), RMS error [rad] and ratio of each run."""
    labels = [axis.name for axis in prepared.study.axes] + (["sample"] if prepared.study.sample_count else [])
    with open(path, newline="", encoding="utf-8") as stream:
        cases = {}
        for row in csv.DictReader(stream):
            if row["case"] not in cases and len(cases) == limit:
                break
            cases.setdefault(row["case"], []).append(row)
    rows = [row for case_rows in cases.values() for row in case_rows]
    width = max([len(label) for label in labels] + [len(str(row.get(label, ""))) for row in rows for label in labels]
                + [4])
    runs = prepared.runs
    header = " ".join(f"{label:{width}s}" for label in labels) + "".join(
        f" {run[:17]:>17s} {'ratio':>6s}" for run in runs) + "  status"
    lines = [header, "-" * len(header)]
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
    if prepared.count > len(cases):
        lines.append(f"... the first {len(cases)} of {prepared.count} cases; every case is in {path}")
    return "\n".join(lines)
