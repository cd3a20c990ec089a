"""The CSV text of a run written in C and in Python: ``csv_rows`` with and without the master's library.

Prints, for the recorded rows of the paper's ``fuzzy_observer`` run (100 s at
1 ms, every 20th step recorded: 5001 rows of 11 columns, as ``servo-cosim run
paper`` writes them; the native FMUs compute them, bit-identical to the Python
ones), the best and median of ``--repeat`` wall times [ms] of

* :func:`servo_cosim.scenarios.output.results.csv_rows`: the C writer of the
  master's library (``servo_csv_rows``, stepping.c),
* :func:`servo_cosim.scenarios.output.results.repr_rows`: ``repr`` of every
  value in one ``%`` operation (what ``csv_rows`` does without the library),

interleaved, their ratio, and whether the two texts are the same bytes.

Run from the project root: ``python benchmarks/csv_text.py [--repeat 50]``.
"""
import argparse
import os
from pathlib import Path
import statistics
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from servo_cosim.scenarios.engine import stepping  # noqa: E402
from servo_cosim.scenarios.engine.fmus import load_system  # noqa: E402
from servo_cosim.scenarios.engine.master import simulate  # noqa: E402
from servo_cosim.scenarios.language.scenario import load  # noqa: E402
from servo_cosim.scenarios.output.results import csv_rows, repr_rows  # noqa: E402


def seconds(function):
    started = time.perf_counter()
    function()
    return time.perf_counter() - started


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=50, help="timings of each, interleaved (default 50)")
    args = parser.parse_args()
    if not stepping.ensure_built(print):
        sys.exit("the master's C library is needed: install gcc")
    result = simulate(load_system(load("paper", native=True)), "fuzzy_observer")
    if result.status != "ok":
        sys.exit(f"the run failed: {result.message}")
    data = np.ascontiguousarray(result.data)
    print(f"rows of paper/fuzzy_observer: {data.shape[0]} x {data.shape[1]}; load average {os.getloadavg()[0]:.2f}")
    writers = {"csv_rows, C (servo_csv_rows)": lambda: csv_rows(data), "repr_rows, Python (%r)": lambda: repr_rows(data)}
    times = {name: [] for name in writers}
    for _ in range(args.repeat):
        for name, function in writers.items():
            times[name].append(seconds(function))
    print(f"{'writer':32s} {'best [ms]':>10s} {'median [ms]':>12s}")
    for name, samples in times.items():
        print(f"{name:32s} {1e3 * min(samples):10.2f} {1e3 * statistics.median(samples):12.2f}")
    c, python = times.values()
    print(f"Python / C: {min(python) / min(c):.0f} (best over best), "
          f"{statistics.median(p / q for p, q in zip(python, c)):.0f} (median of the ratios)")
    text = csv_rows(data)
    print(f"the same text: {text == repr_rows(data)} ({len(text.encode())} bytes)")


if __name__ == "__main__":
    main()
