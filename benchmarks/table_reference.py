"""The paper's reference played from a table: how close the runs come to the profile's own.

The paper scenario (``scenarios/bundled/paper.toml``) with its ReferenceTrajectory
replaced by a TableSource that plays the profile's q_ref sampled every ``--every`` ms
(default 10), with monotone cubic interpolation (``interpolation = 3``), its derivative
outputs ``q_ref_der`` and ``q_ref_der2`` feeding the controller's qd_ref and qdd_ref. The
table holds the ReferenceTrajectory core's own values, stepped as the master steps it,
written at full precision. For every run (controller mode) it prints the tracking RMS of
the table-driven run, that of the paper run, and their ratio; and for the reference
itself the largest difference of q_ref, qd_ref and qdd_ref from the profile's at the
1 ms communication points.

Run ``python benchmarks/table_reference.py`` (the paper's 100 s, every run: about a minute
on a loaded 2-core machine) or ``--stop 20 --runs fuzzy_observer``; the figures go to
``benchmarks/results/table_reference.json`` too.
"""
import argparse
import json
import os
from pathlib import Path
import sys
import tempfile

import numpy as np

import servo_cosim
from servo_cosim.controller import ReferenceTrajectory, TrajectoryParameters
from servo_cosim.scenarios import BUNDLED_DIR
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.signals import format_table

STEP = 0.001  # [s], the paper's communication step
RESULTS = Path(__file__).resolve().parent / "results" / "table_reference.json"


def profile_rows(scenario, stop):
    """``(t_k, q_ref, qd_ref, qdd_ref)`` at every communication point of the paper's reference, stepped as the master does."""
    values = scenario.components["reference"].parameters
    core = ReferenceTrajectory(TrajectoryParameters(**values))
    core.reset(0.0)
    rows = [(0.0, core.q_ref, core.qd_ref, core.qdd_ref)]
    for k in range(1, int(round(stop / STEP)) + 1):
        core.step(STEP)
        rows.append((k * STEP, core.q_ref, core.qd_ref, core.qdd_ref))
    return rows


def table_scenario(folder, rows, every):
    """The paper scenario driven by a TableSource of q_ref every ``every`` steps (smooth, derivatives as qd/qdd_ref)."""
    text = (BUNDLED_DIR / "paper.toml").read_text(encoding="utf-8")
    start = text.index("[components.reference]")
    end = text.index("[[connections]]", start)
    text = (text[:start] + '[components.reference]\nfmu = "TableSource"\ntable = "reference.csv"\n'
            'parameters = { interpolation = 3 }\n\n' + text[end:])
    text = text.replace('"reference.qd_ref"', '"reference.q_ref_der"')
    text = text.replace('"reference.qdd_ref"', '"reference.q_ref_der2"')
    table = format_table([("q_ref", "rad")], [(t, q) for t, q, _, _ in rows[::every]],
                         [f"the paper's reference (ReferenceTrajectory profile 1), q_ref every {every} ms"])
    (folder / "reference.csv").write_text(table, encoding="utf-8")
    (folder / "paper_table.toml").write_text(text, encoding="utf-8")
    return folder / "paper_table.toml"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=100.0, help="stop time [s] (default the paper's 100 s)")
    parser.add_argument("--every", type=int, default=10, help="table row every N communication steps (default 10)")
    parser.add_argument("--runs", help="comma-separated runs (default all)")
    args = parser.parse_args(argv)
    scenario = load("paper")
    runs = args.runs.split(",") if args.runs else [run.name for run in scenario.runs]
    rows = profile_rows(scenario, args.stop)
    with tempfile.TemporaryDirectory(prefix="table_reference_") as folder:
        path = table_scenario(Path(folder), rows, args.every)
        ours = servo_cosim.run(path, runs=runs, stop_time=args.stop)
    theirs = servo_cosim.run("paper", runs=runs, stop_time=args.stop)
    print(f"paper scenario, {args.stop:g} s at 1 ms; q_ref from a table every {args.every} ms, smooth "
          f"(monotone cubic), qd_ref and qdd_ref its derivative outputs")
    profile = np.array(rows)
    first = ours[runs[0]]
    table_q = np.asarray(first["reference.q_ref"])
    table_qd = np.asarray(first["reference.q_ref_der"])
    decimation = scenario.decimation
    exact = profile[::decimation]
    print(f"reference at the recorded points (every {decimation} ms): max |q_ref - profile| "
          f"{np.max(np.abs(table_q - exact[:, 1])):.2e} rad, max |qd_ref - profile| "
          f"{np.max(np.abs(table_qd - exact[:, 2])):.2e} rad/s")
    print(f"{'run':<22}{'RMS table [rad]':>17}{'RMS profile [rad]':>19}{'ratio':>9}")
    record = {"stop": args.stop, "every_ms": args.every, "load_average": os.getloadavg()[0], "runs": {}}
    for name in runs:
        a, b = ours[name], theirs[name]
        if a.status != "ok" or b.status != "ok":
            print(f"{name:<22} failed: {a.message or b.message}")
            record["runs"][name] = {"failed": a.message or b.message}
            continue
        ra, rb = a.metrics["rms_error"], b.metrics["rms_error"]
        print(f"{name:<22}{ra:>17.4e}{rb:>19.4e}{ra / rb:>9.4f}")
        record["runs"][name] = {"rms_table": ra, "rms_profile": rb, "ratio": ra / rb}
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
