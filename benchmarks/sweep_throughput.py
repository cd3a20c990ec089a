"""Throughput of ``servo-cosim sweep``: serially, in 2 worker processes and on a 2-worker Dask LocalCluster.

Two studies, each run three ways back to back (this process, ``--jobs 2``,
``--dask local:2``):

* *work*: ``--cases`` cases of the paper scenario (run ``pd_only`` only)
  cut to ``--stop`` seconds; the speed-up is the serial wall time over the
  parallel one;
* *scheduling*: ``--tiny`` cases of a single 1 ms step; their wall time per
  case is what a case costs beyond its simulation (sending the task and the
  FMUs, binding, instantiating the FMUs, collecting the result), printed as
  a share of a 10 s case.

The metrics of the three ways are compared too (they must be equal, bit for
bit). No assertion: the figures are printed with the CPU model and the load
average (a shared computer's other work takes CPU from the workers).

    python benchmarks/sweep_throughput.py                # 8 cases of 10 s
    python benchmarks/sweep_throughput.py --cases 4 --stop 2   # a quick look
"""
import argparse
import json
import os
from pathlib import Path
import platform
import tempfile
import time

from scenarios.spec.study import load_study
from scenarios.workflows.sweep import prepare, sweep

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
    parser.add_argument("--stop", type=float, default=10.0, help="seconds simulated per case (default 10)")
    parser.add_argument("--tiny", type=int, default=40, help="cases of the scheduling study (default 40)")
    args = parser.parse_args()
    print(f"CPU: {cpu_model()}, {os.cpu_count()} CPUs; load average at start {os.getloadavg()}")
    with tempfile.TemporaryDirectory(prefix="sweep-bench-") as tmp:
        folder = Path(tmp)
        work = run_three_ways(folder, args.stop, args.cases)
        tiny = run_three_ways(folder, 0.001, args.tiny)
    serial = work["serial"]["wall"]
    print(f"\nwork: {args.cases} cases of {args.stop:g} s (paper, pd_only)")
    print(f"{'way':14s} {'wall [s]':>9s} {'speed-up':>9s} {'load':>6s}  same metrics as serial")
    for label, entry in work.items():
        print(f"{label:14s} {entry['wall']:9.2f} {serial / entry['wall']:9.2f} {entry['load']:6.2f}  "
              f"{entry['metrics'] == work['serial']['metrics'] and entry['complete']}")
    per_case = serial / args.cases
    print(f"\nscheduling: {args.tiny} cases of one 1 ms step (start-up of the pool or cluster included); a {args.stop:g} s case takes {per_case:.2f} s serially")
    print(f"{'way':14s} {'wall [s]':>9s} {'per case [s]':>13s} {'of a 10 s case':>15s}")
    results = {"cpu": cpu_model(), "cases": args.cases, "stop": args.stop, "work": {}, "scheduling": {}}
    for label, entry in tiny.items():
        workers = 1 if label == "serial" else 2
        cost = entry["wall"] * workers / args.tiny  # worker-seconds per case
        share = cost / (per_case * 10.0 / args.stop)
        print(f"{label:14s} {entry['wall']:9.2f} {cost:13.3f} {100 * share:14.1f}%")
        results["scheduling"][label] = {"wall": entry["wall"], "per_case": cost, "share_of_10s_case": share}
    for label, entry in work.items():
        results["work"][label] = {"wall": entry["wall"], "speedup": serial / entry["wall"], "load": entry["load"],
                                  "same_metrics": entry["metrics"] == work["serial"]["metrics"]}
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    (out / "sweep_throughput.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"\nload average at the end {os.getloadavg()}; wrote {out / 'sweep_throughput.json'}")


if __name__ == "__main__":
    main()
