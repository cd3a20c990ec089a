"""A large study from the command line: time to the first progress line and peak memory of ``servo-cosim sweep``.

The study: ``--cases`` cases (a grid of two axes, default 600 x 500 =
300 000) of the bundled ``step`` scenario cut to one 1 ms step, run
``pd_only`` only, ``--jobs 1``, ``--no-plots``. The command runs for
``--seconds`` (default 120) and is then stopped with SIGINT (Ctrl-C, the
finished cases kept) or earlier when it ends. While it runs, its resident
memory (VmRSS of the process) is sampled every 0.2 s and every line it prints
is time-stamped. Printed: the seconds to the first line, to the first
progress line (``sweep: N/M cases``), the cases finished, the peak and the
last VmRSS [MB], and the load average. No assertion: compare two revisions
(or two ``--cases``) with the figures of one machine at one load.

    python benchmarks/sweep_scale.py                     # 300 000 cases, 120 s
    python benchmarks/sweep_scale.py --cases 20000 --seconds 60
"""
import argparse
import json
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

STUDY = """
description = "a large study of one-step cases"
scenario = "step"
runs = ["pd_only"]
stop = 0.001
[[axes]]
name = "sigma0"
variables = ["plant.sigma0"]
range = {{ start = 0.5, stop = 2.0, num = {first} }}
relative = true
[[axes]]
name = "noise"
variables = ["plant.position_noise_std"]
range = {{ start = 0.0, stop = 1e-5, num = {second} }}
"""
PROGRESS = re.compile(r"^sweep: ([0-9.]+)/([0-9]+) cases")


def rss_mb(pid):
    """The resident memory of process ``pid`` [MB], or None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=300_000, help="cases of the study (default 300 000)")
    parser.add_argument("--seconds", type=float, default=120.0, help="stop the sweep after this long [s]")
    args = parser.parse_args()
    second = 500 if args.cases >= 1000 else 2
    first = max(2, math.ceil(args.cases / second))
    print(f"load average at start {os.getloadavg()}; study: {first} x {second} = {first * second} cases")
    with tempfile.TemporaryDirectory(prefix="sweep-scale-") as tmp:
        study = Path(tmp) / "large.toml"
        study.write_text(STUDY.format(first=first, second=second))
        command = [sys.executable, "-m", "servo_cosim.scenarios.cli.main", "sweep", str(study), "--out",
                   str(Path(tmp) / "out"), "--jobs", "1", "--no-plots"]
        started = time.perf_counter()
        # SIGINT back to its default in the command: a shell's background job starts with it ignored
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                   preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        lines = []  # (seconds since the start, line)

        def read():
            for line in process.stdout:
                lines.append((time.perf_counter() - started, line.rstrip("\n")))
        reader = threading.Thread(target=read)
        reader.start()
        peak, last = 0.0, 0.0
        while process.poll() is None and time.perf_counter() - started < args.seconds:
            memory = rss_mb(process.pid)
            if memory is not None:
                peak, last = max(peak, memory), memory
            time.sleep(0.2)
        stopped = process.poll() is None
        if stopped:
            process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=120)
        except subprocess.TimeoutExpired:  # deaf to SIGINT (e.g. busy in C code): the figures stand as sampled
            process.kill()
            process.wait()
        reader.join()
        wall = time.perf_counter() - started
    first_line = lines[0][0] if lines else None
    progress = [(t, PROGRESS.match(text)) for t, text in lines if PROGRESS.match(text)]
    first_progress = progress[0][0] if progress else None
    done = float(progress[-1][1].group(1)) if progress else 0.0
    shown = lambda value: "none" if value is None else f"{value:.1f} s"
    print(f"{'stopped with SIGINT after' if stopped else 'ended after'} {wall:.1f} s (exit {process.returncode})")
    print(f"first line          {shown(first_line)}")
    print(f"first progress line {shown(first_progress)}")
    print(f"progress lines      {len(progress)}; cases done at the last one: {done:g}")
    print(f"VmRSS peak {peak:.0f} MB, last sample {last:.0f} MB")
    print(f"load average at the end {os.getloadavg()}")
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    results = {"cases": first * second, "seconds": args.seconds, "wall": wall, "first_line": first_line,
               "first_progress": first_progress, "progress_lines": len(progress), "cases_done": done,
               "rss_peak_mb": peak, "rss_last_mb": last, "exit": process.returncode}
    (out / "sweep_scale.json").write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
