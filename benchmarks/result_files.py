"""What writing every digit costs: a run's rows as CSV with 12 digits and with every digit, and as MAT.

Prints, and writes to ``benchmarks/results/result_files.json``, for the rows of
the paper's ``fuzzy_observer`` run (``--stop-time`` seconds, default 10, every
1 ms step recorded: 10 001 rows of 11 columns): the best of ``--repeat`` wall
times [ms] and the size [bytes] of

* the CSV text as written before (``numpy.savetxt``, ``%.12g``),
* the CSV text as written now (:func:`servo_cosim.scenarios.output.results.csv_rows`,
  every double as its shortest repr),
* the MAT file of ``run --mat`` (:func:`servo_cosim.scenarios.output.mat_results.write_mat`),

the ratio now / before, and whether each reads back as the master's doubles.

Run from the project root: ``python benchmarks/result_files.py [--stop-time T] [--repeat N]``.
"""
import argparse
import io
import json
import os
from pathlib import Path
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from servo_cosim.scenarios.engine.fmus import load_system  # noqa: E402
from servo_cosim.scenarios.engine.master import simulate  # noqa: E402
from servo_cosim.scenarios.language.scenario import load  # noqa: E402
from servo_cosim.scenarios.output.mat_results import read_mat, write_mat  # noqa: E402
from servo_cosim.scenarios.output.results import csv_rows  # noqa: E402


def best_of(repeat, function):
    """The shortest of ``repeat`` wall times [s] of ``function()``."""
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return min(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=10.0, help="seconds of the paper run (default 10)")
    parser.add_argument("--repeat", type=int, default=5, help="timings per format; the best is kept (default 5)")
    args = parser.parse_args()
    scenario = load("paper", stop=args.stop_time)
    scenario.decimation = 1
    result = simulate(load_system(scenario), "fuzzy_observer")
    if result.status != "ok":
        sys.exit(f"the run failed: {result.message}")
    columns, data = list(result.columns), result.data
    print(f"rows of paper/fuzzy_observer: {data.shape[0]} x {data.shape[1]}; load average {os.getloadavg()[0]:.2f}")

    def twelve_digits():
        text = io.StringIO()
        np.savetxt(text, data, delimiter=",", fmt="%.12g")
        return text.getvalue()

    rows = {"csv %.12g (before)": twelve_digits, "csv shortest repr (now)": lambda: csv_rows(data)}
    table = {}
    for name, function in rows.items():
        text = function()
        back = np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2)
        table[name] = {"ms": 1e3 * best_of(args.repeat, function), "bytes": len(text.encode()),
                       "exact": bool(np.array_equal(back, data, equal_nan=True))}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.mat"
        seconds = best_of(args.repeat, lambda: write_mat(path, columns, data, {"time": "s"}))
        written = read_mat(path)["series"]
        table["mat (run --mat)"] = {"ms": 1e3 * seconds, "bytes": path.stat().st_size,
                                    "exact": all(np.array_equal(written[c], data[:, i], equal_nan=True)
                                                 for i, c in enumerate(columns))}
    print(f"{'format':26s} {'best [ms]':>10s} {'size [bytes]':>13s}  reads back exactly")
    for name, row in table.items():
        print(f"{name:26s} {row['ms']:10.1f} {row['bytes']:13d}  {row['exact']}")
    before, now = table["csv %.12g (before)"], table["csv shortest repr (now)"]
    print(f"csv now / before: time {now['ms'] / before['ms']:.2f}, size {now['bytes'] / before['bytes']:.2f}")
    out = ROOT / "benchmarks" / "results" / "result_files.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"stop_time": args.stop_time, "rows": data.shape[0], "columns": data.shape[1],
                               "load_average": os.getloadavg()[0], "formats": table}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
