"""What a stop signal leaves behind: ``servo-cosim run`` (or ``sweep``) signalled after a few seconds.

For each way of stopping it (SIGTERM to the command, SIGTERM to its process
group as ``timeout`` sends it, SIGINT to the group as a terminal's Ctrl-C,
SIGKILL to the command), prints: the command's exit status and how long it
took to end after the signal, how many processes of its group are still
alive ``--after`` seconds after the signal (workers, the resource tracker),
when the last of them ended (at most 60 s; then they are killed),
the hidden ``.tmp`` files left in the output folder and what ``summary.json``
says (``complete``, the runs' statuses). Writes
``benchmarks/results/stop_signals.json``.

Run from the project root: ``python benchmarks/stop_signals.py [--command "run paper"] [--delay 3] [--after 5]``.
"""
import argparse
import json
import os
from pathlib import Path
import shlex
import signal
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from process_table import group_members  # noqa: E402

LONGEST = 60.0  # [s] after the signal: processes still alive then are counted as never ending (and killed)
WAYS = {  # name -> (signal, to the whole process group)
    "SIGTERM to the command": (signal.SIGTERM, False),
    "SIGTERM to its group": (signal.SIGTERM, True),
    "SIGINT to its group": (signal.SIGINT, True),
    "SIGKILL to the command": (signal.SIGKILL, False),
}


def probe(command, way, delay, after, folder, fmu_dir=None):
    number, to_group = WAYS[way]
    out = Path(folder) / way.replace(" ", "_")
    fmus = ["--fmu-dir", fmu_dir] if fmu_dir else []
    process = subprocess.Popen([sys.executable, "-m", "servo_cosim.scenarios.cli.main", *shlex.split(command),
                                "--out", str(out), "--no-plots", *fmus], cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True)
    time.sleep(delay)
    (os.killpg if to_group else os.kill)(process.pid, number)
    signalled = time.monotonic()
    ended = gone = alive = None
    while True:  # every 50 ms: has the command ended, are all its processes gone, how many at `after`
        now = time.monotonic() - signalled
        if ended is None and process.poll() is not None:
            ended = round(now, 2)
        members = group_members(process.pid)
        if gone is None and not members:
            gone = round(now, 2)
        if alive is None and now >= after:
            alive = members
        if alive is not None and (gone is not None or now >= LONGEST):
            break
        time.sleep(0.05)
    for pid in group_members(process.pid):  # measured: now clean up
        os.kill(pid, signal.SIGKILL)
    if process.poll() is None:
        process.kill()
        process.wait()
    summary = {}
    for name in ("summary.json", "study.json"):
        if (out / name).is_file():
            summary = json.loads((out / name).read_text())
    statuses = sorted({run.get("status") for run in summary.get("runs", []) if isinstance(run, dict)})
    return {"way": way, "exit": process.returncode, "ended_after_s": ended, "alive_after": len(alive),
            "all_gone_after_s": gone,
            "tmp_files": len(list(out.rglob(".*.tmp"))), "complete": summary.get("complete"),
            "statuses": statuses or summary.get("statuses")}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--command", default="run paper", help="the servo-cosim command (default: run paper)")
    parser.add_argument("--delay", type=float, default=3.0, help="[s] from the start to the signal")
    parser.add_argument("--after", type=float, default=5.0, help="[s] from the signal to the count")
    parser.add_argument("--ways", default=",".join(WAYS), help="comma-separated, of: " + ", ".join(WAYS))
    parser.add_argument("--fmu-dir", help="passed on to the command (FMUs used as they are)")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for way in args.ways.split(","):
            rows.append(probe(args.command, way, args.delay, args.after, folder, args.fmu_dir))
            print(f"{way:24s} exit {rows[-1]['exit']!s:>5s}  ended after {rows[-1]['ended_after_s']!s:>5s} s  "
                  f"alive {args.after:g} s later: {rows[-1]['alive_after']}  all gone after "
                  f"{rows[-1]['all_gone_after_s']!s:>5s} s  .tmp files: {rows[-1]['tmp_files']}  "
                  f"summary complete: {rows[-1]['complete']}  statuses: {rows[-1]['statuses']}", flush=True)
    print(f"(`servo-cosim {args.command}`, signal after {args.delay:g} s; load average "
          f"{os.getloadavg()[0]:.1f})")
    results = ROOT / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    (results / "stop_signals.json").write_text(json.dumps({"command": args.command, "delay": args.delay,
                                                           "after": args.after, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
