"""The CSV text of a run written in C and in Python: ``csv_rows`` with and without the master's library.

Prints, for the recorded rows of the paper's ``fuzzy_observer`` run (100 s at
1 ms, every 10th step recorded: 10 001 rows of 11 columns, as ``servo-cosim
run paper`` writes them; the native FMUs compute them, bit-identical to the
Python ones; ``--rows N``: the first N rows), the best and median of
``--repeat`` wall times [ms] of

* :func:`servo_cosim.scenarios.output.results.csv_rows`: the C writer of the
  master's library (``servo_csv_rows``, stepping.c),
* :func:`servo_cosim.scenarios.output.results.repr_rows`: ``repr`` of every
  value in one ``%`` operation (what ``csv_rows`` does without the library),

each for all the rows at once and in blocks of ``--block`` rows (as a run
streams its CSV), interleaved; the ratios Python / C; and whether the two
texts are the same bytes. One text of megabytes in one piece costs the C
writer more than its blocks: the fresh memory of the string.

Run from the project root: ``python benchmarks/csv_text.py [--repeat 30] [--rows N] [--block 500]``.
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
    parser.add_argument("--repeat", type=int, default=30, help="timings of each, interleaved (default 30)")
    parser.add_argument("--rows", type=int, default=None, help="the first ROWS rows (default all)")
    parser.add_argument("--block", type=int, default=500, help="rows per block (default 500)")
    args = parser.parse_args()
    if not stepping.ensure_built(print):
        sys.exit("the master's C library is needed: install gcc")
    result = simulate(load_system(load("paper", native=True)), "fuzzy_observer")
    if result.status != "ok":
        sys.exit(f"the run failed: {result.message}")
    data = np.ascontiguousarray(result.data[:args.rows])
    print(f"rows of paper/fuzzy_observer: {data.shape[0]} x {data.shape[1]}; load average {os.getloadavg()[0]:.2f}")
    blocks = [data[k:k + args.block] for k in range(0, len(data), args.block)]
    writers = {"csv_rows, C": csv_rows, "repr_rows, Python": repr_rows}
    cases = {f"{name}, {how}": (lambda write=write, parts=parts: [write(part) for part in parts])
             for how, parts in (("whole", [data]), (f"blocks of {args.block}", blocks))
             for name, write in writers.items()}
    times = {case: [] for case in cases}
    for _ in range(args.repeat):
        for case, function in cases.items():
            times[case].append(seconds(function))
    print(f"{'writer':34s} {'best [ms]':>10s} {'median [ms]':>12s} {'best [ns/value]':>16s}")
    for case, samples in times.items():
        print(f"{case:34s} {1e3 * min(samples):10.2f} {1e3 * statistics.median(samples):12.2f} "
              f"{1e9 * min(samples) / data.size:16.1f}")
    for how in ("whole", f"blocks of {args.block}"):
        c, python = times[f"csv_rows, C, {how}"], times[f"repr_rows, Python, {how}"]
        print(f"Python / C, {how}: {min(python) / min(c):.1f} (best over best), "
              f"{statistics.median(p / q for p, q in zip(python, c)):.1f} (median of the ratios)")
    text = csv_rows(data)
    print(f"the same text: {text == repr_rows(data)} ({len(text.encode())} bytes)")

if __name__ == "__main__":
    main()
