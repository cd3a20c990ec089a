"""The native FMUs (C) against the Python FMUs: the paper run and the robustness study, side by side.

Usage::

    python benchmarks/native_speed.py [--repeat 5] [--sweep-repeat 1] [--no-sweep]

Three measurements, each interleaved (Python FMUs, then native, then Python
again ...) so that both see the same load:

* *run*: ``servo-cosim run paper --runs fuzzy_observer --jobs 1 --no-plots``
  with and without ``--native`` (one process per repetition); the time is the
  run's own wall and CPU time from its ``summary.json`` (instantiation, the
  100 000 steps of 1 ms and the streamed CSV, not the process start);
* *master*: the same run by a direct call of the master in this process,
  ``Master(system, "fuzzy_observer", dirs).run()``, with no CSV (the loop and
  the FMUs alone);
* *sweep*: ``servo-cosim sweep robustness --no-plots`` with and without
  ``--native``, end to end (process start to exit: wall time, and the CPU time
  of the command and its worker processes), each into a fresh folder.

It prints min and median of each and the ratio Python / native (the median
of the ratios within one repetition, and min over min), checks that both
kinds of FMU wrote the same CSV bytes and the same study metrics, and writes
``benchmarks/results/native_speed.json``. Read the figures with the load
averages it prints: on a shared machine the wall times move with the other
processes, the CPU times much less.
"""
import argparse
import json
import os
from pathlib import Path
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
KINDS = ("python", "native")


def cpu_model():
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def load_average():
    return os.getloadavg()[0]


def command(*args):
    """``servo-cosim ARGS`` with this interpreter (the project as installed in it)."""
    return [sys.executable, "-m", "servo_cosim.scenarios.cli.main", *args]


def timed(argv):
    """Run a command to its end: (wall time [s], CPU time of it and its children [s])."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} ended with {done.returncode}:\n{done.stderr[-2000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def cli_run(kind, out):
    """The paper run ``fuzzy_observer`` by the command line: its summary.json entry and CSV bytes."""
    argv = ["run", "paper", "--runs", "fuzzy_observer", "--jobs", "1", "--no-plots", "--out", str(out)]
    timed(command(*argv, *(["--native"] if kind == "native" else [])))
    (entry,) = json.loads((out / "summary.json").read_text())["runs"]
    if entry["status"] != "ok":
        raise RuntimeError(f"{kind}: {entry['message']}")
    return {"wall": entry["wall_time"], "cpu": entry["cpu_time"]}, (out / entry["csv"]).read_bytes()


def master_runs(repeat):
    """Direct master calls, interleaved: {kind: [{"wall", "cpu"}, ...]} and the position signals."""
    from servo_cosim.scenarios.engine.fmus import Unpacked, load_system
    from servo_cosim.scenarios.engine.master import Master
    from servo_cosim.scenarios.language.scenario import load

    systems = {kind: load_system(load("paper", native=kind == "native")) for kind in KINDS}
    times, positions = {kind: [] for kind in KINDS}, {}
    with Unpacked(systems["python"]) as python_dirs, Unpacked(systems["native"]) as native_dirs:
        dirs = {"python": python_dirs.dirs, "native": native_dirs.dirs}
        for _ in range(repeat):
            for kind in KINDS:
                result = Master(systems[kind], "fuzzy_observer", dirs[kind]).run()
                if result.status != "ok":
                    raise RuntimeError(f"{kind}: {result.message}")
                times[kind].append({"wall": result.wall_time, "cpu": result.cpu_time})
                positions[kind] = result.signals["position"].tobytes()
    return times, positions["python"] == positions["native"]


def sweep_metrics(folder):
    """The study's metrics per case and run, without the wall time, message and key columns."""
    return [line.rsplit(",", 3)[0] for line in (folder / "cases.csv").read_text().splitlines()]


def summary(samples, key):
    values = [sample[key] for sample in samples]
    return {"min": min(values), "median": statistics.median(values)}


def ratios(times, key):
    """Python / native: the median of the ratios within a repetition, and min over min."""
    within = [p[key] / n[key] for p, n in zip(times["python"], times["native"])]
    return {"median": statistics.median(within),
            "min_over_min": min(p[key] for p in times["python"]) / min(n[key] for n in times["native"])}


def table(label, times):
    print(f"\n{label}")
    print(f"{'':<10}{'wall min':>10}{'median':>10}{'cpu min':>10}{'median':>10}")
    for kind in KINDS:
        wall, cpu = summary(times[kind], "wall"), summary(times[kind], "cpu")
        print(f"{kind:<10}{wall['min']:>10.3f}{wall['median']:>10.3f}{cpu['min']:>10.3f}{cpu['median']:>10.3f}")
    wall, cpu = ratios(times, "wall"), ratios(times, "cpu")
    print(f"{'ratio':<10}{wall['min_over_min']:>10.1f}{wall['median']:>10.1f}"
          f"{cpu['min_over_min']:>10.1f}{cpu['median']:>10.1f}   (min over min, median of ratios)")
    return {kind: times[kind] for kind in KINDS} | {"ratio_wall": wall, "ratio_cpu": cpu}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="repetitions of the paper run (default 5)")
    parser.add_argument("--sweep-repeat", type=int, default=1, help="repetitions of the study (default 1)")
    parser.add_argument("--no-sweep", action="store_true", help="leave out the robustness study")
    args = parser.parse_args(argv)
    out = {"cpu_model": cpu_model(), "python": platform.python_version(), "load_start": load_average()}
    print(f"{out['cpu_model']}, {os.cpu_count()} CPUs, Python {out['python']}, load average {out['load_start']:.1f}")

    times, csvs = {kind: [] for kind in KINDS}, {}
    with tempfile.TemporaryDirectory() as scratch:
        for kind in KINDS:  # untimed: builds stale FMUs of dist/ and dist/native/, warms the file cache
            cli_run(kind, Path(scratch) / f"{kind}_warm-up")
        for repetition in range(args.repeat):
            for kind in KINDS:
                sample, csvs[kind] = cli_run(kind, Path(scratch) / f"{kind}_{repetition}")
                times[kind].append(sample)
    out["run"] = table("servo-cosim run paper --runs fuzzy_observer (summary.json: the run's own time) [s]", times)
    out["run"]["same_csv_bytes"] = csvs["python"] == csvs["native"]
    print(f"the same CSV bytes: {out['run']['same_csv_bytes']}")

    times, same = master_runs(args.repeat)
    out["master"] = table("Master.run() of fuzzy_observer in this process, no CSV [s]", times)
    out["master"]["same_position"] = same
    print(f"the same position signal, bit for bit: {same}")

    if not args.no_sweep:
        times, metrics = {kind: [] for kind in KINDS}, {}
        with tempfile.TemporaryDirectory() as scratch:
            for repetition in range(args.sweep_repeat):
                for kind in KINDS:
                    folder = Path(scratch) / f"{kind}_{repetition}"
                    wall, cpu = timed(command("sweep", "robustness", "--no-plots", "--out", str(folder),
                                              *(["--native"] if kind == "native" else [])))
                    times[kind].append({"wall": wall, "cpu": cpu, "load": load_average()})
                    metrics[kind] = sweep_metrics(folder)
        out["sweep"] = table("servo-cosim sweep robustness --no-plots, end to end (CPU: the command and its "
                             "workers) [s]", times)
        out["sweep"]["same_metrics"] = metrics["python"] == metrics["native"]
        out["sweep"]["cases"] = len(metrics["python"]) - 1
        print(f"{out['sweep']['cases']} rows, the same metrics: {out['sweep']['same_metrics']}")

    out["load_end"] = load_average()
    print(f"\nload average at the end {out['load_end']:.1f}")
    path = ROOT / "benchmarks" / "results" / "native_speed.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print("wrote", path)


if __name__ == "__main__":
    main()
