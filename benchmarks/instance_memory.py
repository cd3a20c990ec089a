"""Resident memory over many fmi2Instantiate / fmi2FreeInstance cycles, in fmpy and in a plain C host.

Usage::

    python benchmarks/instance_memory.py [--cycles 10000] [--warmup 200] [--native] [NAME ...]

For each FMU (default all three, from ``dist/``, rebuilt when stale; with
``--native`` the native FMUs of ``dist/native/``, C with no Python) it
prints the resident set size (VmRSS) after ``--warmup`` cycles and after
``--cycles`` more, and the growth per cycle, measured

* in this Python process through fmpy's ``FMU2Slave`` (one object,
  ``instantiate`` and ``freeInstance`` repeated), and
* with ``--native``, in fmpy again, each cycle loading the FMU's library
  anew and unloading it (fmpy's ``freeInstance``), and
* in the C host ``tests/c_host/script_host.c`` (its ``cycles`` command),
  which has no Python of its own: the FMU's layer loads libpython (a
  native FMU loads nothing but the C library).

The figures go to ``benchmarks/results/instance_memory.json`` (with
``--native``: ``instance_memory_native.json``) too. An
FMU that kept something per instance (pythonfmu's sys.path entry, a
namespace or class per instantiation) grows by that much every cycle.
"""
import argparse
import json
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from servo_cosim import build_fmus
from servo_cosim.fmu_src import default_fmu_dir  # noqa: E402
from script_host import compile_host, run_script  # noqa: E402


def rss_kb():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def fmpy_cycles(md, folder, warmup, cycles):
    """(RSS after warmup, RSS after cycles more) in kB, in this process.

    One fmpy ``FMU2Slave``, its library loaded once: ``instantiate`` and
    ``fmi2FreeInstance`` repeated. fmpy's ``freeInstance`` unloads the library
    too; a native FMU's library really goes (a pythonfmu one stays mapped), so
    the library is unloaded once, at the end.
    """
    from fmpy.fmi2 import FMU2Slave
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="cycle")
    try:
        for _ in range(warmup):
            slave.instantiate()
            slave.fmi2FreeInstance(slave.component)
        start = rss_kb()
        for _ in range(cycles):
            slave.instantiate()
            slave.fmi2FreeInstance(slave.component)
        return start, rss_kb()
    finally:
        slave.freeLibrary()


def fmpy_load_cycles(md, folder, warmup, cycles):
    """Like :func:`fmpy_cycles`, but each cycle loads the library anew (a new ``FMU2Slave``) and unloads it."""
    from fmpy.fmi2 import FMU2Slave

    def cycle():
        slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName="cycle")
        slave.instantiate()
        slave.freeInstance()  # fmi2FreeInstance, then the library unloaded

    for _ in range(warmup):
        cycle()
    start = rss_kb()
    for _ in range(cycles):
        cycle()
    return start, rss_kb()


def c_host_cycles(host, md, folder, warmup, cycles):
    location = Path(folder, "resources").as_uri()
    run = run_script(host, [f"load {md.coSimulation.modelIdentifier} {folder}",
                            f"cycles {warmup} w {md.guid} {location}",
                            f"cycles {cycles} c {md.guid} {location}"], timeout=3600)
    if run.returncode != 0:
        raise RuntimeError(f"the C host ended with {run.returncode}:\n{run.stdout[-2000:]}")
    measured = run.by_command("cycles")[-1]
    before, after = measured.rest.split()[:2]
    return int(before), int(after)


def ensure_built(names, native=False):
    """The folder of the FMUs ``names`` (``dist/`` or, ``native``, ``dist/native/``), stale ones rebuilt."""
    if native:
        dist = build_fmus.native_fmu_dir()
        stale = [n for n in names if build_fmus.is_native_stale(n, dist)]
        if stale:
            build_fmus.build_native(stale, dist)
        return dist
    stale = [n for n in names if build_fmus.is_stale(n)]
    if stale:
        build_fmus.build(stale)
    return default_fmu_dir()


def cpu_model():
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help="FMUs (default all)")
    parser.add_argument("--cycles", type=int, default=10000, help="measured cycles (default 10000)")
    parser.add_argument("--warmup", type=int, default=200, help="cycles before the first reading (default 200)")
    parser.add_argument("--native", action="store_true", help="the native FMUs of dist/native/ (docs/native.md)")
    args = parser.parse_args(argv)
    from fmpy import extract, read_model_description
    names = args.names or list(build_fmus.FMUS)
    dist = ensure_built(names, args.native)
    print(f"{cpu_model()}, load average {Path('/proc/loadavg').read_text().split()[0]}; "
          f"{args.cycles} cycles after {args.warmup}")
    print(f"{'FMU':<26}{'host':<32}{'RSS start kB':>14}{'RSS end kB':>12}{'growth kB':>11}{'B/cycle':>9}")
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        host = compile_host(scratch)
        for name in names:
            path = str(dist / f"{name}.fmu")
            md = read_model_description(path)
            folder = extract(path, str(Path(scratch) / name))
            measures = [("fmpy", lambda: fmpy_cycles(md, folder, args.warmup, args.cycles)),
                        ("C host", lambda: c_host_cycles(host, md, folder, args.warmup, args.cycles))]
            if args.native:  # only a native FMU's library can be unloaded and loaded again
                measures.append(("fmpy, library loaded each cycle",
                                 lambda: fmpy_load_cycles(md, folder, args.warmup, args.cycles)))
            for label, measure in measures:
                start, end = measure()
                print(f"{name:<26}{label:<32}{start:>14}{end:>12}{end - start:>11}"
                      f"{1024 * (end - start) / args.cycles:>9.1f}")
                rows.append({"fmu": name, "host": label, "rss_start_kb": start, "rss_end_kb": end})
    out = Path(__file__).resolve().parent / "results" / f"instance_memory{'_native' * args.native}.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"cpu": cpu_model(), "load_average_1min": float(Path("/proc/loadavg").read_text().split()[0]),
                               "native": args.native, "cycles": args.cycles, "warmup": args.warmup, "results": rows},
                              indent=2))
    print("wrote", out)


if __name__ == "__main__":
    main()
