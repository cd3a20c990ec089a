"""Throughput of ``servo-cosim sweep``: serially, in 2 worker processes and on a 2-worker Dask LocalCluster.

Two studies, each run three ways back to back (this process, ``--jobs 2``,
``--dask local:2``):

* *work*: ``--cases`` cases of the paper scenario (run ``pd_only`` only)
  cut to ``--stop`` seconds; the speed-up is the serial wall time over the
  parallel one;
* *scheduling*: ``--tiny`` and twice as many cases of a single 1 ms step;
  the difference of their wall times, times the workers, over ``--tiny`` is
  what one more case costs beyond its simulation (sending the task,
  binding, instantiating the FMUs, collecting and writing the result),
  without the one-off start of the pool or the cluster (printed apart),
  as a share of a case that takes 10 s.

The metrics of the three ways are compared too (they must be equal, bit for
bit). No assertion: the figures are printed with the CPU model and the load
average (a shared computer's other work takes CPU from the workers).

    python benchmarks/sweep_throughput.py                # 8 cases of 150 s simulated (about 10 s each)
    python benchmarks/sweep_throughput.py --cases 4 --stop 2   # a quick look
"""
import argparse
import json
import os
from pathlib import Path
import platform
import tempfile
import time

from servo_cosim.scenarios.language.study import load_study
from servo_cosim.scenarios.workflows.sweep import prepare, sweep

STUDY = """
description = "throughput"
scenario = "paper"
runs = ["pd_only"]
stop = {stop}
[[axes]]
name = "sigma0"
variables = ["plant.sigma0"]
range = {{ start = 0.5, stop = 2.0, num = {cases} }}
relative = true
"""


def cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def run_three_ways(folder, stop, cases):
    path = folder / f"study_{stop}_{cases}.toml"
    path.write_text(STUDY.format(stop=stop, cases=cases))
    prepared = prepare(load_study(path))
    out = {}
    for label, options in (("serial", {"jobs": 1}), ("jobs 2", {"jobs": 2}), ("dask local:2", {"dask": "local:2"})):
        load = os.getloadavg()[0]
        started = time.perf_counter()
        summary = sweep(prepared, folder / f"{label.replace(' ', '_').replace(':', '')}_{stop}_{cases}",
                        plots=False, stream=open(os.devnull, "w"), **options)
        wall = time.perf_counter() - started
        rows = (folder / f"{label.replace(' ', '_').replace(':', '')}_{stop}_{cases}" / "cases.csv").read_text()
        metrics = [line.rsplit(",", 4)[0] for line in rows.splitlines()]  # drop wall time, message, key
        out[label] = {"wall": wall, "load": load, "complete": summary["complete"], "metrics": metrics}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=8)
    parser.add_argument("--stop", type=float, default=150.0,
                        help="seconds simulated per case (default 150: a case of about 10 s on a quiet CPU)")
    parser.add_argument("--tiny", type=int, default=20, help="cases of the scheduling study, N (default 20; "
                                                                  "then 2N)")
    args = parser.parse_args()
    print(f"CPU: {cpu_model()}, {os.cpu_count()} CPUs; load average at start {os.getloadavg()}")
    with tempfile.TemporaryDirectory(prefix="sweep-bench-") as tmp:
        folder = Path(tmp)
        work = run_three_ways(folder, args.stop, args.cases)
        tiny = run_three_ways(folder, 0.001, args.tiny)
        double = run_three_ways(folder, 0.001, 2 * args.tiny)
    serial = work["serial"]["wall"]
    print(f"\nwork: {args.cases} cases of {args.stop:g} s (paper, pd_only)")
    print(f"{'way':14s} {'wall [s]':>9s} {'speed-up':>9s} {'load':>6s}  same metrics as serial")
    for label, entry in work.items():
        print(f"{label:14s} {entry['wall']:9.2f} {serial / entry['wall']:9.2f} {entry['load']:6.2f}  "
              f"{entry['metrics'] == work['serial']['metrics'] and entry['complete']}")
    per_case = serial / args.cases  # one case of the work study, serially [s]
    print(f"\nscheduling: {args.tiny} and {2 * args.tiny} cases of one 1 ms step; a case of the work study "
          f"takes {per_case:.2f} s serially; the share is of a case that takes 10 s")
    print(f"{'way':14s} {'wall N [s]':>10s} {'wall 2N [s]':>11s} {'start-up [s]':>12s} {'per case [s]':>13s} "
          f"{'of a 10 s case':>15s}")
    results = {"cpu": cpu_model(), "cases": args.cases, "stop": args.stop, "work": {}, "scheduling": {}}
    for label, entry in tiny.items():
        workers = 1 if label == "serial" else 2
        extra = double[label]["wall"] - entry["wall"]
        cost = extra * workers / args.tiny  # worker-seconds per case
        startup = entry["wall"] - extra
        share = cost / 10.0
        print(f"{label:14s} {entry['wall']:10.2f} {double[label]['wall']:11.2f} {startup:12.2f} {cost:13.3f} "
              f"{100 * share:14.1f}%")
        results["scheduling"][label] = {"wall_n": entry["wall"], "wall_2n": double[label]["wall"],
                                        "startup": startup, "per_case": cost, "share_of_10s_case": share,
                                        "load": entry["load"]}
    for label, entry in work.items():
        results["work"][label] = {"wall": entry["wall"], "speedup": serial / entry["wall"], "load": entry["load"],
                                  "same_metrics": entry["metrics"] == work["serial"]["metrics"]}
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    (out / "sweep_throughput.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"\nload average at the end {os.getloadavg()}; wrote {out / 'sweep_throughput.json'}")


if __name__ == "__main__":
    main()
