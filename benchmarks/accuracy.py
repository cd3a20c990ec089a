"""Accuracy of the plant and of the closed loop at communication steps 0.1, 1 and 10 ms.

Part 1, the plant in open loop (the plant's accuracy target: q within 1e-6 rad and qd
within 1e-4 rad/s of a stiff reference at rtol <= 1e-10). The input is the torque
the paper's closed loop really applies (run ``fuzzy_observer`` of
``scenarios/bundled/paper.toml``, the cores stepped at 1 ms as in ``speed.py`` (b)), over
its first ``--segment`` seconds: the start-up from z0 = 3e-5 rad, the break-away,
stick-slip and the first velocity reversal. It is replayed into the plant
(``plant.FrictionJoint``, the paper's parameters) with communication steps of 0.1,
1 and 10 ms (10 ms: the torque sampled and held every 10 ms, an input the master
could send) and compared at the end of every hold interval with scipy's BDF at
rtol 1e-11 (``benchmarks/plant_accuracy.py``'s reference ODE and tolerances,
restarted on every interval), itself checked against Radau at the same
tolerances. The cost per step is the plant's CPU time per communication step and
its internal sub-steps. ``--full`` adds the plant engineer's own test profile
(``plant_accuracy.compare``: pauses, reversals, stick-slip up to 0.5 rad/s).

Part 2, the plant inside the closed loop at 1 ms: the cores' loop against the same
loop converged (the LuGre ODE integrated by Radau at rtol 1e-10, the controller law
written again; ``speed.ScipyLoop``), itself checked against BDF at rtol 1e-12, over
the first ``--window`` seconds; with the plant at its rel_tol 1e-6 and at 1e-8. At
the joint's break-away the closed loop amplifies any perturbation for a few
milliseconds (the two converged loops show how much), so the pointwise
differences there say more about the loop's conditioning than about the plant;
between those events the loops agree to far below 1e-6 rad.

Part 3, the closed loop through the master: the paper scenario, first
``--duration`` seconds (default 20), every controller mode, at communication
steps 0.1, 1 and 10 ms, each run in a worker process (as ``servo-cosim run``
does) with a wall-time budget (``10 s + 2 x duration``), stopped early when the
plant's position leaves 10 rad (diverged; the master itself would go on, ever
slower, as the plant's sub-steps shrink): RMS error, max error
after the 1 s transient, reversal peak, each compared with the 0.1 ms run (ratio
of RMS, max difference of the tracking error on the common time grid), status,
and the master's CPU time per step. Nothing is hidden: a run that fails or
diverges is reported as such (the controller is known to lose stability in the
presliding regime when the step exceeds about 2 ms with the default gains).

Run ``python benchmarks/accuracy.py`` (about 3-4 minutes on a loaded 2-core
machine), ``--quick`` (shorter segment, window and duration, about 1 minute) or
``--full`` (4 s segment cross-checked in full, the test profile, 4 s window, the
full 100 s scenario). It prints aligned tables and writes
``benchmarks/results/accuracy.json``. Nothing asserts.
"""
import argparse
import copy
import json
import multiprocessing
import os
import platform
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "benchmarks")
for _path in (ROOT, BENCH):
    if _path not in sys.path:
        sys.path.insert(0, _path)

import plant_accuracy  # noqa: E402  (the plant engineer's reference ODE; not edited here)
from servo_cosim.plant import FrictionJoint  # noqa: E402
import speed  # noqa: E402
from servo_cosim.scenarios.engine.fmus import Unpacked, load_system  # noqa: E402
from servo_cosim.scenarios.engine.master import Master  # noqa: E402
from servo_cosim.scenarios.output.metrics import run_metrics  # noqa: E402
from servo_cosim.scenarios.language.scenario import load  # noqa: E402

RESULTS = os.path.join(ROOT, "benchmarks", "results")
STEPS = (1e-4, 1e-3, 1e-2)
HOLD = 1e-3  # the paper's control period: the recorded torque is held this long
BARS = {"max_abs_dq_rad": 1e-6, "max_abs_dqd_rad_s": 1e-4}
DIVERGED = 10.0  # rad: |q| beyond this (the reference stays within 1 rad) is a diverged loop


# -- part 1: the plant in open loop -----------------------------------------------------------------

def paper_torque(seconds):
    """The torque of the paper's closed loop (run fuzzy_observer, cores at 1 ms) and the plant's parameters."""
    system = speed.paper_system(seconds, echo=None)
    cores = speed.make_cores(system, speed.RUN)
    c, p, r = cores["controller"], cores["plant"], cores["reference"]
    n = system.experiment.n_steps
    torques = np.empty(n)
    for k in range(n):
        c.q_ref, c.qd_ref, c.qdd_ref, c.q, c.qd = r.q_ref, r.qd_ref, r.qdd_ref, p.q_measured, p.qd
        c.step(HOLD)
        torques[k] = p.tau = c.tau
        p.step(HOLD)
        r.step(HOLD)
    return torques, p.parameters


def reference_replay(parameters, torques, hold, method):
    """Reference states at the end of each hold interval (plant_accuracy's ODE, rtol 1e-11), and its CPU time."""
    model = plant_accuracy.LuGreReference(parameters)
    y = np.array([parameters.q0, parameters.qd0, parameters.z0], dtype=float)
    out = np.empty((len(torques), 3))
    started = time.process_time()
    for k, tau in enumerate(torques):
        y = plant_accuracy.reference_interval(model, y, float(tau), hold, method=method)
        out[k] = y
    return out, time.process_time() - started


def plant_replay(parameters, torques, hold, step):
    """The plant stepped with ``step`` under the held torques: end-of-hold states, sub-steps, CPU time."""
    joint = FrictionJoint(parameters)
    joint.reset()
    per_hold = int(round(hold / step))
    out = np.empty((len(torques), 3))
    substeps = rejected = 0
    started = time.process_time()
    for k, tau in enumerate(torques):
        joint.tau = float(tau)
        for _ in range(per_hold):
            joint.step(step)
            substeps += joint.n_substeps
            rejected += joint.n_rejected
        out[k] = (joint.q, joint.qd, joint.bristle_state)
    cpu = time.process_time() - started  # the loop's own bookkeeping included (well under 1 us per step)
    n = len(torques) * per_hold
    return out, {"n_comm_steps": n, "substeps_per_step": substeps / n, "rejected_per_step": rejected / n,
                 "plant_cpu_us_per_step": 1e6 * cpu / n}


def open_loop_rows(parameters, torques, references, steps=STEPS):
    """Part 1 rows: the plant at each step against the reference of its hold (``references[hold]``)."""
    rows = []
    for step in steps:
        hold = max(step, HOLD)
        stride = int(round(hold / HOLD))
        held = torques[::stride]
        ref, ref_cpu = references[hold]
        got, cost = plant_replay(parameters, held, hold, step)
        d = np.abs(got - ref)
        row = {"comm_step_s": step, "hold_s": hold, "max_abs_dq_rad": float(d[:, 0].max()),
               "max_abs_dqd_rad_s": float(d[:, 1].max()), "max_abs_dz_rad": float(d[:, 2].max()),
               "t_of_max_dq_s": float((np.argmax(d[:, 0]) + 1) * hold),
               "max_abs_qd_rad_s": float(np.abs(ref[:, 1]).max()),
               "reference_cpu_ms_per_interval": 1e3 * ref_cpu / len(held)}
        row.update(cost)
        row["bar_met"] = all(row[key] <= bar for key, bar in BARS.items())
        row["plant_rel_tol"] = parameters.rel_tol
        rows.append(row)
    return rows


def tolerance_rows(parameters, torques, reference, rel_tols=(1e-7, 1e-8)):
    """Part 1 at 1 ms with the plant's tolerances tightened (rtol and both atol scaled together)."""
    rows = []
    for rel_tol in rel_tols:
        tight = copy.deepcopy(parameters)
        scale = rel_tol / tight.rel_tol
        tight.rel_tol, tight.abs_tol_q, tight.abs_tol_qd = rel_tol, tight.abs_tol_q * scale, tight.abs_tol_qd * scale
        rows += [dict(row, plant_rel_tol=rel_tol) for row in open_loop_rows(tight, torques, reference, steps=(HOLD,))]
    return rows


# -- part 2: the plant inside the closed loop -------------------------------------------------------

def converged_loop(seconds, method="Radau", rtol=1e-10):
    """The paper loop (mode 3) with the plant integrated by scipy at ``rtol``: q at every 1 ms sample."""
    system = speed.paper_system(seconds, echo=None)
    cores = speed.make_cores(system, speed.RUN)
    loop = speed.ScipyLoop(cores["plant"].parameters, cores["controller"].parameters,
                           cores["reference"].parameters, method, True,
                           tolerance_scale=rtol / cores["plant"].parameters.rel_tol)
    started = time.process_time()
    q, _, _ = loop.run(system.experiment.n_steps, system.experiment.step)
    return q, time.process_time() - started


def closed_loop_rows(seconds, converged):
    """Part 2 rows: the cores' loop with the plant at two tolerances against the converged loop."""
    system = speed.paper_system(seconds, echo=None)
    h, n = system.experiment.step, system.experiment.n_steps
    t = np.arange(n + 1) * h
    rows = []
    for rel_tol in (None, 1e-8):
        cores = speed.make_cores(system, speed.RUN)
        joint = cores["plant"]
        if rel_tol is not None:
            scale = rel_tol / joint.parameters.rel_tol
            joint.parameters.rel_tol = rel_tol
            joint.parameters.abs_tol_q *= scale
            joint.parameters.abs_tol_qd *= scale
            joint.reset()
        q, _, _ = speed.step_cores(cores, n, h)
        d = np.abs(q - converged)
        big = d > 1e-6
        events = []
        if big.any():  # the stretches where the loop is off by more than 1e-6 rad
            idx = np.flatnonzero(big)
            for group in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
                events.append({"from_s": float(t[group[0]]), "to_s": float(t[group[-1]]),
                               "peak_rad": float(d[group].max())})
        rows.append({"plant_rel_tol": joint.parameters.rel_tol, "max_abs_dq_rad": float(d.max()),
                     "t_of_max_s": float(t[np.argmax(d)]), "median_abs_dq_rad": float(np.median(d)),
                     "fraction_over_1e-6": float(big.mean()), "events_over_1e-6": events})
    return rows


# -- part 3: the closed loop through the master ------------------------------------------------------

def _master_task(duration, step, run, dirs, budget):
    """One run in a worker process: the master, stopped when over its wall-time budget or diverged.

    The stop request is polled about every 50 ms of simulated time; a run is
    stopped as diverged when the plant's position leaves ``DIVERGED`` rad or
    is not finite (the master itself does not watch values).
    """
    system = load_system(load("paper", stop=duration, step=step), build=False)
    deadline = time.perf_counter() + budget
    chunk = max(1, min(500, int(0.05 / step)))
    master = Master(system, run, dirs)
    why = []

    def should_stop():
        q = master.store_np[master.position[("plant", "q")]]
        if not abs(q) <= DIVERGED:
            why.append(f"diverged: |q| = {abs(q):.3g} rad")
            return True
        if time.perf_counter() > deadline:
            why.append(f"over the {budget:.0f} s budget")
            return True
        return False
    result = master.run(should_stop=should_stop, chunk=chunk)
    signals = result.signals
    metrics = None
    if result.steps_done > 0:
        metrics = run_metrics(signals, system.scenario.metrics)
    position = signals.get("position", np.zeros(0))
    return {"run": run, "step": step, "status": result.status, "stopped_because": why[-1] if why else None,
            "message": result.message, "steps_done": result.steps_done, "n_steps": result.n_steps,
            "wall": result.wall_time, "cpu": result.cpu_time, "metrics": metrics,
            "max_abs_q": float(np.nanmax(np.abs(position))) if position.size else None,
            "error": (signals["reference"] - position) if position.size else np.zeros(0)}


def master_rows(duration, budget, jobs):
    """Part 3: every run of the paper scenario at every step, in ``jobs`` worker processes."""
    system = load_system(load("paper", stop=duration))
    runs = [run.name for run in system.scenario.runs]
    modes = {name: speed.core_settings(system, name, "controller")[1].mode for name in runs}
    tasks = [(duration, step, run) for step in STEPS for run in runs]
    results = {}
    with Unpacked(system) as unpacked:
        context = multiprocessing.get_context("spawn")
        with context.Pool(processes=jobs) as pool:
            pending = {(step, run): pool.apply_async(_master_task, (duration, step, run, unpacked.dirs, budget))
                       for duration, step, run in tasks}
            for key, future in pending.items():
                try:
                    results[key] = future.get(timeout=budget + 120.0)
                except multiprocessing.TimeoutError:
                    results[key] = {"run": key[1], "step": key[0], "status": "hung",
                                    "message": f"no answer within {budget + 120:.0f} s (one step never ended)",
                                    "steps_done": None, "n_steps": None, "metrics": None, "max_abs_q": None,
                                    "cpu": None, "wall": None, "error": np.zeros(0)}
            pool.terminate()  # ends a worker stuck in a step, if any (our own processes)
    rows = []
    for run in runs:
        base = results[(STEPS[0], run)]
        for step in STEPS:
            r = results[(step, run)]
            m = r["metrics"] or {}
            row = {"run": run, "mode": modes[run], "comm_step_s": step, "status": r["status"],
                   "message": r["message"], "stopped_because": r.get("stopped_because"),
                   "steps_done": r["steps_done"], "n_steps": r["n_steps"],
                   "rms_error_rad": m.get("rms_error"), "max_error_rad": m.get("max_error"),
                   "reversal_peak_error_rad": m.get("reversal_peak_error"), "max_abs_q_rad": r["max_abs_q"],
                   "cpu_us_per_step": 1e6 * r["cpu"] / r["steps_done"] if r["steps_done"] else None,
                   "wall_s": r["wall"]}
            row["diverged"] = bool(r["max_abs_q"] is not None and r["max_abs_q"] > DIVERGED)
            b = base["metrics"] or {}
            if row["rms_error_rad"] is not None and b.get("rms_error"):
                row["rms_over_rms_0.1ms"] = row["rms_error_rad"] / b["rms_error"]
            stride = int(round(step / STEPS[0]))
            e, e0 = r["error"], base["error"][::stride]
            common = min(len(e), len(e0))
            row["max_abs_e_minus_e_0.1ms_rad"] = float(np.max(np.abs(e[:common] - e0[:common]))) if common else None
            row["common_samples"] = common
            rows.append(row)
    return rows


# -- printing ----------------------------------------------------------------------------------------

def fmt(value, spec=".2e"):
    return "-" if value is None else format(value, spec)


def print_open_loop(title, rows, check):
    print(f"\n{title}")
    header = (f"{'comm step':>9s} {'rel_tol':>8s} {'max|dq| rad':>12s} {'at t [s]':>9s} {'max|dqd| rad/s':>15s} "
              f"{'max|dz| rad':>12s} {'sub-steps/step':>15s} {'plant us/step':>14s} {'bar':>4s}")
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{1e3 * r['comm_step_s']:7.1f}ms {r.get('plant_rel_tol', 1e-6):8.0e} {r['max_abs_dq_rad']:12.2e} "
              f"{r['t_of_max_dq_s']:9.3f} {r['max_abs_dqd_rad_s']:15.2e} {r['max_abs_dz_rad']:12.2e} "
              f"{r['substeps_per_step']:15.2f} {r['plant_cpu_us_per_step']:14.1f} "
              f"{'met' if r['bar_met'] else 'NO':>4s}")
    if check:
        print(f"reference check (BDF vs Radau, rtol 1e-11, first {check['seconds']:g} s, 1 ms holds): max|dq| "
              f"{check['max_abs_dq_rad']:.1e} rad, max|dqd| {check['max_abs_dqd_rad_s']:.1e} rad/s; reference cost "
              f"{rows[1]['reference_cpu_ms_per_interval']:.1f} ms CPU per 1 ms interval (BDF)")


def print_closed_loop(rows, window, converged_cpu, check):
    print(f"\nPart 2: the plant inside the closed loop at 1 ms (run fuzzy_observer, first {window:g} s) against "
          f"the converged loop (Radau rtol 1e-10, {converged_cpu:.0f} s CPU)")
    print(f"conditioning: the converged loop against BDF at rtol 1e-12 differs by up to "
          f"{check['max_abs_dq_rad']:.1e} rad "
          f"(at t = {check['t_of_max_s']:.3f} s; median {check['median_abs_dq_rad']:.0e} rad)")
    header = (f"{'plant rel_tol':>14s} {'max|dq| rad':>12s} {'at t [s]':>9s} {'median rad':>11s} "
              f"{'time > 1e-6':>12s}  events > 1e-6 rad")
    print(header)
    print("-" * len(header))
    for r in rows:
        events = "; ".join(f"{e['from_s']:.3f}-{e['to_s']:.3f} s peak {e['peak_rad']:.1e}"
                           for e in r["events_over_1e-6"][:4]) or "none"
        print(f"{r['plant_rel_tol']:14.0e} {r['max_abs_dq_rad']:12.2e} {r['t_of_max_s']:9.3f} "
              f"{r['median_abs_dq_rad']:11.1e} {100 * r['fraction_over_1e-6']:11.1f}%  {events}")


def print_master(rows, duration, budget):
    print(f"\nPart 3: the closed loop through the master, paper scenario, first {duration:g} s "
          f"(budget {budget:.0f} s wall per run)")
    header = (f"{'run':19s} {'mode':>4s} {'step':>6s} {'status':>20s} {'RMS error':>10s} {'/RMS(0.1ms)':>11s} "
              f"{'max error':>10s} {'reversal pk':>11s} {'max|e-e0.1|':>11s} {'cpu us/step':>11s}")
    print(header)
    print("-" * len(header))
    for r in rows:
        status = r["status"]
        if r["status"] == "interrupted":
            status = "diverged, stopped" if r["diverged"] else "over budget"
        print(f"{r['run']:19s} {r['mode']:4d} {1e3 * r['comm_step_s']:4.1f}ms {status:>20s} "
              f"{fmt(r['rms_error_rad']):>10s} {fmt(r.get('rms_over_rms_0.1ms'), '.3g'):>11s} "
              f"{fmt(r['max_error_rad']):>10s} {fmt(r['reversal_peak_error_rad']):>11s} "
              f"{fmt(r['max_abs_e_minus_e_0.1ms_rad']):>11s} {fmt(r['cpu_us_per_step'], '.1f'):>11s}")
    print("RMS over the steps done; '/RMS(0.1ms)' and 'max|e-e0.1|' compare with the 0.1 ms run of the same mode "
          "on the common time grid")
    for r in rows:
        if r["status"] != "ok" or r["diverged"]:
            where = (f"{r['steps_done']}/{r['n_steps']} steps" if r["steps_done"] is not None else "")
            print(f"  {r['run']} at {1e3 * r['comm_step_s']:g} ms: {r['status']} after {where} "
                  f"(t = {r['steps_done'] * r['comm_step_s']:.2f} s), max|q| {fmt(r['max_abs_q_rad'], '.3g')} rad; "
                  f"{r['stopped_because'] or r['message'] or 'no message'}; {r['wall_s']:.1f} s wall"
                  if r["steps_done"] is not None else f"  {r['run']} at {1e3 * r['comm_step_s']:g} ms: {r['message']}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="short segment, window and duration (about 1 minute)")
    mode.add_argument("--full", action="store_true",
                      help="full cross-checks, the plant test profile and the 100 s scenario (long)")
    parser.add_argument("--segment", type=float, help="open-loop torque segment [s] (default 4, quick 1.5)")
    parser.add_argument("--window", type=float, help="part 2 window [s] (default 1, quick 0.6, full 4)")
    parser.add_argument("--duration", type=float, help="part 3 scenario length [s] (default 20, quick 5, full 100)")
    parser.add_argument("--out", default=os.path.join(RESULTS, "accuracy.json"), help="JSON output file")
    args = parser.parse_args(argv)
    segment = args.segment or (1.5 if args.quick else 4.0)
    window = args.window or (0.6 if args.quick else (4.0 if args.full else 1.0))
    duration = args.duration or (5.0 if args.quick else (100.0 if args.full else 20.0))
    check_seconds = segment if args.full else min(segment, 0.5)
    budget = 10.0 + 2.0 * duration
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    started = time.perf_counter()
    info = {"python": platform.python_version(), "cpus": cpus, "load_at_start": speed.load_average(),
            "mode": "quick" if args.quick else ("full" if args.full else "default"),
            "segment_s": segment, "window_s": window, "duration_s": duration, "budget_s": budget,
            "command": "python benchmarks/accuracy.py" + (" --quick" if args.quick else " --full" if args.full else ""),
            "sources": speed.source_fingerprint()}
    print(f"servo-cosim accuracy benchmark ({info['mode']}): {cpus} CPUs, load average {info['load_at_start']}")
    print("sources: " + ", ".join(f"{k} {v}" for k, v in info["sources"].items()))
    out = {"info": info}

    # parts 1 and 2: the slow scipy references run in parallel processes
    torques, parameters = paper_torque(segment)
    info["fmus"] = speed.fmu_fingerprint(speed.paper_system(1.0, echo=None))
    print("FMUs: " + ", ".join(f"{k} {v['sha256']}" + (" (native layer)" if v["native_layer"] else "")
                               for k, v in info["fmus"].items()))
    context = multiprocessing.get_context("spawn")
    print(f"part 1-2: references for a {segment:g} s torque segment and a {window:g} s closed loop "
          f"({cpus} processes) ...", flush=True)
    with context.Pool(processes=cpus) as pool:
        jobs = {HOLD: pool.apply_async(reference_replay, (parameters, torques, HOLD, "BDF")),
                10 * HOLD: pool.apply_async(reference_replay, (parameters, torques[::10], 10 * HOLD, "BDF")),
                "radau": pool.apply_async(reference_replay, (parameters, torques[:int(round(check_seconds / HOLD))],
                                                             HOLD, "Radau")),
                "loop": pool.apply_async(converged_loop, (window,)),
                "loop_check": pool.apply_async(converged_loop, (window, "BDF", 1e-12))}
        if args.full:
            recorded = plant_accuracy.record_torque(plant_accuracy.JointParameters(),
                                                    plant_accuracy.profile_duration())
            profile_jobs = [pool.apply_async(plant_accuracy.compare, (plant_accuracy.JointParameters(), recorded, h))
                            for h in STEPS]
        references = {HOLD: jobs[HOLD].get(), 10 * HOLD: jobs[10 * HOLD].get()}
        radau, _ = jobs["radau"].get()
        converged, converged_cpu = jobs["loop"].get()
        converged_check, _ = jobs["loop_check"].get()
        profile_rows = [job.get() for job in profile_jobs] if args.full else None
    d = np.abs(radau - references[HOLD][0][:len(radau)])
    check = {"seconds": check_seconds, "max_abs_dq_rad": float(d[:, 0].max()),
             "max_abs_dqd_rad_s": float(d[:, 1].max())}
    out["open_loop_paper_torque"] = {"segment_s": segment, "max_abs_torque_N_m": float(np.abs(torques).max()),
                                     "rows": open_loop_rows(parameters, torques, references),
                                     "tightened_rows": tolerance_rows(parameters, torques, references),
                                     "reference_check": check}
    if profile_rows is not None:
        for row in profile_rows:
            row["bar_met"] = all(row[key] <= bar for key, bar in BARS.items())
        out["open_loop_test_profile"] = {"rows": profile_rows}
    dc = np.abs(converged - converged_check)
    out["closed_loop_plant"] = {"window_s": window, "converged_cpu_s": converged_cpu,
                                "converged_check": {"max_abs_dq_rad": float(dc.max()),
                                                    "t_of_max_s": float(np.argmax(dc) * HOLD),
                                                    "median_abs_dq_rad": float(np.median(dc))},
                                "rows": closed_loop_rows(window, converged)}
    print(f"part 3: {len(STEPS) * 5} master runs of {duration:g} s in {cpus} processes ...", flush=True)
    out["master"] = {"duration_s": duration, "budget_s": budget, "rows": master_rows(duration, budget, cpus)}
    info["load_at_end"] = speed.load_average()
    info["benchmark_wall_s"] = time.perf_counter() - started

    print_open_loop(f"Part 1: the plant in open loop under the paper loop's torque (first {segment:g} s, "
                    f"max |tau| {out['open_loop_paper_torque']['max_abs_torque_N_m']:.3f} N.m) vs BDF rtol 1e-11; "
                    f"bars |dq| <= 1e-6 rad, |dqd| <= 1e-4 rad/s",
                    out["open_loop_paper_torque"]["rows"] + out["open_loop_paper_torque"]["tightened_rows"], check)
    if profile_rows is not None:
        for row in profile_rows:
            row.setdefault("t_of_max_dq_s", float("nan"))
            row["plant_cpu_us_per_step"] = row["plant_us_per_comm_step"]
            row["substeps_per_step"] = row["substeps_per_comm_step"]
        print_open_loop("Part 1b: plant_accuracy's test profile vs Radau rtol 1e-11 (plant us/step: wall)",
                        profile_rows, None)
    print_closed_loop(out["closed_loop_plant"]["rows"], window, converged_cpu,
                      out["closed_loop_plant"]["converged_check"])
    print_master(out["master"]["rows"], duration, budget)
    print(f"\nload average {info['load_at_start']} at start, {info['load_at_end']} at the end ({cpus} CPUs); "
          f"the benchmark took {info['benchmark_wall_s']:.0f} s")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2, default=speed._json_default)
    print("wrote", os.path.relpath(args.out, os.getcwd()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
