"""Cold starts of the three FMUs on threads of one plain C host: how many crash.

Usage::

    python benchmarks/cold_start.py [--runs 100] [--threads 3]

Each run is a fresh process of the C host ``tests/c_host/script_host.c``
(no Python of its own) with ``--threads`` threads started together; thread
k loads FMU k mod 3 (from ``dist/``, rebuilt when stale), instantiates it,
initializes it and makes five steps. A run fails when the process ends by a
signal or an exit status other than 0, or a thread's instance was not made
or a step not OK. It prints the number of failed runs, and the end of the
first failed run's output; the figures go to ``benchmarks/results/cold_start.json``.
"""
import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import fmi_fuzz  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100, help="host processes (default 100)")
    parser.add_argument("--threads", type=int, default=3, help="threads per process (default 3)")
    parser.add_argument("--dist", help="folder of the FMUs (default dist/, rebuilt when stale)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        host, targets, _ = fmi_fuzz.prepare(scratch, args.dist)
        failures, first = fmi_fuzz.cold_start_failures(host, targets, args.runs, args.threads)
    print(f"cold starts of {args.threads} threads: {failures} of {args.runs} runs failed "
          f"(load average {os.getloadavg()[0]:.1f})")
    results = ROOT / "benchmarks" / "results"
    results.mkdir(exist_ok=True)
    (results / "cold_start.json").write_text(json.dumps(
        {"runs": args.runs, "threads": args.threads, "failed": failures,
         "first_failure_status": first[0] if first else None}, indent=2) + "\n")
    if first:
        code, report = first
        print(f"first failure: exit status {code}\n{report}")


if __name__ == "__main__":
    main()
