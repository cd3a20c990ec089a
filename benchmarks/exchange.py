"""The exchange packages checked as a receiving tool would: the cross-check folders and the container FMU.

Prints, and writes to ``benchmarks/results/exchange.json``:

* per FMI Cross-Check folder (``servo-cosim export-cross-check``): the problems
  fmpy's ``validate_test_fmu`` finds, the verdict of fmpy's ``validate_result``
  when the FMU is simulated again from the folder's ``_in.csv`` and
  ``_ref.opt``, and the largest deviation from ``_ref.csv``;
* per ordering (Gauss-Seidel, Jacobi), the container FMU of the paper's
  ``fuzzy_observer`` run (``servo-cosim export-container``): the problems of
  ``fmpy validate``, the exit status of ``fmutool -check``, and the largest
  difference of its position ``q`` under fmpy's ``simulate_fmu`` from the
  servo-cosim master's run with the same ordering, at every communication point
  of ``--stop-time`` seconds (default 10).

Run from the project root: ``python benchmarks/exchange.py [--stop-time T]``.
"""
import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile

import numpy as np
from fmpy import simulate_fmu
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
from fmpy.validation import validate_fmu

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from servo_cosim.scenarios.engine.fmus import load_system  # noqa: E402
from servo_cosim.scenarios.engine.master import simulate  # noqa: E402
from servo_cosim.scenarios.language.scenario import load  # noqa: E402
from servo_cosim.scenarios.workflows.container import export_container  # noqa: E402
from servo_cosim.scenarios.workflows.cross_check import export_cross_check, reproduce  # noqa: E402
from instance_memory import cpu_model  # noqa: E402  (benchmarks/ is the script's folder)


def cross_check_figures(folder):
    rows = []
    for entry in export_cross_check(folder):
        verdict, deviation = reproduce(entry.path)
        rows.append({"model": entry.model, "validate_test_fmu": validate_test_fmu(str(entry.path)),
                     "validate_result": verdict, "max_deviation": deviation})
    return rows


def container_figures(folder, stop):
    fmutool = shutil.which("fmutool") or str(Path(sys.executable).parent / "fmutool")
    rows = []
    for ordering in ("gauss-seidel", "jacobi"):
        system = load_system(load("paper", stop=stop, ordering=ordering))
        out = Path(folder) / f"paper_{ordering.replace('-', '_')}.fmu"
        export_container(system, out, "fuzzy_observer")
        check = subprocess.run([fmutool, "-input", str(out), "-check"], capture_output=True, text=True)
        ours = simulate(system, "fuzzy_observer")
        theirs = simulate_fmu(str(out), stop_time=stop, output=["q"], output_interval=system.experiment.step)
        same_grid = len(theirs) == len(ours.signals["time"]) and np.array_equal(theirs["time"], ours.signals["time"])
        rows.append({"ordering": ordering, "fmpy_validate": validate_fmu(str(out)),
                     "fmutool_check_status": check.returncode, "points": len(theirs), "same_time_grid": same_grid,
                     "max_abs_q_difference_rad": float(np.max(np.abs(theirs["q"] - ours.signals["position"])))
                     if same_grid else None})
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=10.0, help="container comparison length [s]")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        checks = cross_check_figures(Path(folder) / "cross-check")
        containers = container_figures(folder, args.stop_time)
    print(f"{'cross-check folder':26s} {'validate_test_fmu':>18s} {'validate_result':>16s} {'max deviation':>14s}")
    for row in checks:
        print(f"{row['model']:26s} {len(row['validate_test_fmu']):>9d} problems "
              f"{'passed' if row['validate_result'] is None else row['validate_result']:>16s} "
              f"{row['max_deviation']:>14.3g}")
    print()
    print(f"{'container':14s} {'fmpy validate':>14s} {'fmutool -check':>15s} {'points':>7s} "
          f"{'max |q - master q| [rad]':>25s}")
    for row in containers:
        difference = "-" if row["max_abs_q_difference_rad"] is None else f"{row['max_abs_q_difference_rad']:.3g}"
        print(f"{row['ordering']:14s} {len(row['fmpy_validate']):>5d} problems {'exit ' + str(row['fmutool_check_status']):>15s} "
              f"{row['points']:>7d} {difference:>25s}")
    print(f"({args.stop_time:g} s of paper/fuzzy_observer; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} CPUs, {cpu_model()})")
    results = ROOT / "benchmarks" / "results"
    results.mkdir(exist_ok=True)
    (results / "exchange.json").write_text(json.dumps({"cross_check": checks, "container": containers,
                                                        "stop_time": args.stop_time}, indent=2))


if __name__ == "__main__":
    main()
