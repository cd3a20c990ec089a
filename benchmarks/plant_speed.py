"""Cost of the in-process LuGre plant per 1 ms communication step on the paper's run.

Closed loop, as in the paper's Fig. 7 (PD only): reference (eq. 13)
``q_d(t) = sin(2 pi f t) sin(2 pi f t / 10)``, f = 0.1 Hz, and the torque
``tau = J q_d'' + K r``, ``r = e' + lambda e``, ``e = q_d - q``, K = 0.1, lambda = 25,
computed here from the plant's q, qd sampled every 1 ms and held over the step.
Only the ``step()`` calls are timed (the torque computation is the benchmark's own):
per call with a wall clock in the closed loop, and as a whole loop (wall and process CPU
time) in an exact open-loop replay of the recorded torques, which retraces the same
trajectory bit for bit.

Run ``python benchmarks/plant_speed.py`` (``--durations 20 100``, ``--repeat 3``); it
prints microseconds per step (best of the repeats) and sub-steps per step, and writes
``benchmarks/results/plant_speed.json``. The bar is 30 us per step on average. On a
shared machine other processes inflate wall-clock figures; the CPU-time figure and the
load average printed with it tell how much.

Per regime (``--regimes``, on by default): the replay is timed again per call, for
this plant and for the plant of a git revision (``--baseline``, default the last
revision with the third-order kernel; loaded from ``git archive`` into a temporary
package), interleaved call by call so both see the same machine load, and every step
is put in one regime by its velocity at the start and end of the step: ``reversal``
(the sign changes), ``sliding`` (|v| >= 0.1 rad/s at both ends), ``presliding``
(|v| < 1e-3 rad/s at both ends) or ``low velocity`` (the rest). It prints sub-steps
(accepted + rejected) and us per step of both, and their ratio, per regime and overall.

``--instructions`` also counts the instructions of both plants' replays of that history
with valgrind (``--tool=cachegrind``, each plant in a process of its own, the set-up
counted once more without the steps and taken away): a figure that other load on the
machine does not move, where wall times on a shared machine move by tens of percent.
"""
import argparse
import importlib.util
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from servo_cosim.plant import FRICTION_MODEL_NAMES, FrictionJoint, JointParameters  # noqa: E402

STEP = 1e-3
F_REF = 0.1
K_GAIN = 0.1
LAMBDA = 25.0


def paper_reference(t):
    """q_d, q_d', q_d'' of the paper's eq. 13 at time t."""
    w1 = 2.0 * math.pi * F_REF
    w2 = w1 / 10.0
    s1, c1 = math.sin(w1 * t), math.cos(w1 * t)
    s2, c2 = math.sin(w2 * t), math.cos(w2 * t)
    return (s1 * s2,
            w1 * c1 * s2 + w2 * s1 * c2,
            -(w1 * w1 + w2 * w2) * s1 * s2 + 2.0 * w1 * w2 * c1 * c2)


def run(duration, parameters=None):
    """Closed-loop run, then an exact open-loop replay of its torques, both timed.

    The replay of the recorded torque sequence into a fresh joint retraces the closed-loop
    trajectory bit for bit (same inputs, same deterministic plant), so timing the replay
    loop as a whole measures the plant alone, without per-call clock reads.

    Returns
    -------
    dict
        ``closed_loop_us`` (sum of per-call wall-clock times of step()), ``replay_wall_us``
        and ``replay_cpu_us`` (process CPU time, less sensitive to other load on the
        machine), all per 1 ms step; ``substeps`` and ``rejected`` per step; ``rms_error``.
    """
    p = parameters if parameters is not None else JointParameters()
    joint = FrictionJoint(p)
    joint.reset()
    J = p.J
    n = int(round(duration / STEP))
    # Precompute the reference so the timed loop is the plant and a few multiplies.
    refs = [paper_reference(k * STEP) for k in range(n + 1)]
    step = joint.step
    clock = time.perf_counter
    spent = 0.0
    substeps = rejected = 0
    sq_err = 0.0
    torques = [0.0] * n
    for k in range(n):
        qd_, vd, ad = refs[k]
        e = qd_ - joint.q
        tau = J * ad + K_GAIN * ((vd - joint.qd) + LAMBDA * e)
        torques[k] = tau
        joint.tau = tau
        t0 = clock()
        step(STEP)
        spent += clock() - t0
        substeps += joint.n_substeps
        rejected += joint.n_rejected
        sq_err += (refs[k + 1][0] - joint.q) ** 2
    q_end = joint.q

    replay = FrictionJoint(p)
    replay.reset()
    step = replay.step
    h = STEP
    w0, c0 = time.perf_counter(), time.process_time()
    for tau in torques:
        replay.tau = tau
        step(h)
    w1, c1 = time.perf_counter(), time.process_time()
    if replay.q != q_end:
        raise AssertionError("the replay did not retrace the closed-loop run")
    return {"closed_loop_us": 1e6 * spent / n, "replay_wall_us": 1e6 * (w1 - w0) / n,
            "replay_cpu_us": 1e6 * (c1 - c0) / n, "substeps": substeps / n, "rejected": rejected / n,
            "rms_error": math.sqrt(sq_err / n)}


BASELINE = "4cc4798"  # the plant with the third-order (ROS3-type) kernel
SLIDING = 0.1  # [rad/s]
PRESLIDING = 1e-3  # [rad/s]
REGIMES = ("sliding", "low velocity", "presliding", "reversal")


def load_plant_revision(revision, folder):
    """The ``plant`` package of a git revision, imported as ``plant_<revision>``."""
    archive = subprocess.run(["git", "-C", ROOT, "archive", revision, "plant"], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", folder], input=archive, check=True)
    name = "plant_" + revision.replace("-", "_").replace("~", "_").replace("^", "_")
    return import_plant(os.path.join(folder, "plant"), name)


def import_plant(plant_folder, name):
    """The plant package in ``plant_folder``, imported under the module name ``name``."""
    spec = importlib.util.spec_from_file_location(name, os.path.join(plant_folder, "__init__.py"),
                                                  submodule_search_locations=[plant_folder])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def regime_of(v0, v1):
    """Regime of one step from its start and end velocities [rad/s]."""
    if v0 * v1 < 0.0:
        return "reversal"
    if abs(v0) >= SLIDING and abs(v1) >= SLIDING:
        return "sliding"
    if abs(v0) < PRESLIDING and abs(v1) < PRESLIDING:
        return "presliding"
    return "low velocity"


def pd_torques(duration, law):
    """Torques of this module's closed loop (PD on eq. 13) with this plant, every 1 ms, and its parameters."""
    p = JointParameters(friction_model=law)
    joint = FrictionJoint(p)
    n = int(round(duration / STEP))
    torques = []
    for k in range(n):
        qd_, vd, ad = paper_reference(k * STEP)
        joint.tau = p.J * ad + K_GAIN * ((vd - joint.qd) + LAMBDA * (qd_ - joint.q))
        torques.append(joint.tau)
        joint.step(STEP)
    return torques, p


def paper_run_torques(duration, law):
    """The applied torque of the paper scenario's run fuzzy_observer (cores at 1 ms) and its plant parameters.

    From ``benchmarks/plant_accuracy.py`` (:func:`scenario_torque`), with the friction law replaced.
    """
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import plant_accuracy
    torques, p = plant_accuracy.scenario_torque("paper", duration)
    p.friction_model = law
    return [float(t) for t in torques], p


def regimes(torques, p, baseline_module, repeat):
    """Per-regime sub-steps and us per step of this plant and the baseline's, interleaved.

    Both plants replay the torques open loop (the baseline's trajectory differs from
    this one by its own accuracy only). Each step's time is the best over ``repeat``
    replays; the regime is this plant's.
    """
    n = len(torques)

    def params(module_parameters):
        q = module_parameters()
        for name, value in vars(p).items():
            setattr(q, name, value)
        return q
    plants = {"new": (FrictionJoint, JointParameters)}
    if baseline_module is not None:
        plants["baseline"] = (baseline_module.FrictionJoint, baseline_module.JointParameters)
    best = {key: [math.inf] * n for key in plants}
    work = {key: [0] * n for key in plants}
    kind = [None] * n
    clock = time.perf_counter
    for _ in range(repeat):
        joints = {key: cls(params(parameters)) for key, (cls, parameters) in plants.items()}
        for k, tau in enumerate(torques):
            for key, j in joints.items():
                j.tau = tau
                v0 = j.qd
                t0 = clock()
                j.step(STEP)
                t1 = clock()
                if t1 - t0 < best[key][k]:
                    best[key][k] = t1 - t0
                work[key][k] = j.n_substeps + j.n_rejected
                if key == "new":
                    kind[k] = regime_of(v0, j.qd)
    # whole replays, CPU time, alternating: the ratio of each pair
    whole = {key: [] for key in plants}
    for _ in range(repeat):
        for key, (cls, parameters) in plants.items():
            j = cls(params(parameters))
            step = j.step
            c0 = time.process_time()
            for tau in torques:
                j.tau = tau
                step(STEP)
            whole[key].append(1e6 * (time.process_time() - c0) / n)
    out = {"whole_replay_cpu_us": whole}
    if "baseline" in plants:
        out["whole_replay_speedups"] = [b / a for a, b in zip(whole["new"], whole["baseline"])]
    for regime in REGIMES + ("all",):
        idx = [k for k in range(n) if regime == "all" or kind[k] == regime]
        row = {"share": len(idx) / n}
        for key in plants:
            if idx:
                row[key + "_us"] = 1e6 * sum(best[key][k] for k in idx) / len(idx)
                row[key + "_substeps"] = sum(work[key][k] for k in idx) / len(idx)
        if "baseline" in plants and idx:
            row["speedup"] = row["baseline_us"] / row["new_us"]
        out[regime] = row
    return out


def count_worker(plant_folder, torques_file, steps):
    """Inside valgrind: replay the first ``steps`` torques into the plant package in ``plant_folder``."""
    with open(torques_file) as f:
        data = json.load(f)
    module = import_plant(plant_folder, "plant_counted")
    p = module.JointParameters()
    for name, value in data["parameters"].items():
        setattr(p, name, value)
    joint = module.FrictionJoint(p)
    step = joint.step
    for tau in data["torques"][:steps]:
        joint.tau = tau
        step(STEP)


def instructions(plant_folder, torques, p):
    """Instructions per step of replaying ``torques`` into the plant in ``plant_folder`` (cachegrind).

    Two runs under ``valgrind --tool=cachegrind``, with and without the steps; their
    difference over the number of steps. None when valgrind is not installed.
    """
    import shutil
    if shutil.which("valgrind") is None:
        return None
    counts = []
    with tempfile.TemporaryDirectory(prefix="plant-speed-") as folder:
        torques_file = os.path.join(folder, "torques.json")
        with open(torques_file, "w") as f:
            json.dump({"torques": torques, "parameters": vars(p)}, f)
        for steps in (0, len(torques)):
            done = subprocess.run(
                ["valgrind", "--tool=cachegrind", "--cache-sim=no", "--cachegrind-out-file=/dev/null",
                 sys.executable, os.path.abspath(__file__), "--count-worker", plant_folder, torques_file,
                 str(steps)], capture_output=True, text=True)
            refs = [line for line in done.stderr.splitlines() if "I" in line and "refs:" in line]
            if done.returncode != 0 or not refs:
                raise RuntimeError(f"valgrind run failed: {done.stderr.strip()[-500:]}")
            counts.append(int(refs[-1].split("refs:")[1].replace(",", "").split()[0]))
    return (counts[1] - counts[0]) / len(torques)


def print_regimes(table, has_baseline):
    head = f"{'regime':>13} {'share':>6} {'substeps':>9} {'us/step':>8}"
    if has_baseline:
        head += f" {'baseline substeps':>18} {'baseline us/step':>17} {'speed-up':>9}"
    print(head)
    for regime, row in table.items():
        if regime.startswith("whole"):
            continue
        if "new_us" not in row:
            continue
        line = f"{regime:>13} {row['share']:6.1%} {row['new_substeps']:9.2f} {row['new_us']:8.1f}"
        if has_baseline:
            line += f" {row['baseline_substeps']:18.2f} {row['baseline_us']:17.1f} {row['speedup']:8.2f}x"
        print(line)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--durations", type=float, nargs="*", default=[20.0, 100.0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--friction-model", type=int, default=3, choices=list(FRICTION_MODEL_NAMES),
                        help=", ".join(f"{n} {name}" + (" (the bar)" if n == 3 else "")
                                       for n, name in FRICTION_MODEL_NAMES.items()))
    parser.add_argument("--baseline", default=BASELINE,
                        help=f"git revision whose plant is timed beside this one (default {BASELINE}; '' for none)")
    parser.add_argument("--regime-seconds", type=float, default=20.0,
                        help="seconds of the history for the per-regime table (0: skip it)")
    parser.add_argument("--regime-history", choices=("paper", "pd"), default="paper",
                        help="torque history of the per-regime table: the paper scenario's run fuzzy_observer "
                             "(default) or this module's PD loop")
    parser.add_argument("--instructions", action="store_true",
                        help="also count the instructions per step of both plants on the regime history (valgrind)")
    parser.add_argument("--count-worker", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.count_worker:
        count_worker(args.count_worker[0], args.count_worker[1], int(args.count_worker[2]))
        return 0
    params = JointParameters(friction_model=args.friction_model)
    results = []
    print(f"{FRICTION_MODEL_NAMES[args.friction_model]} plant, paper trajectory, PD K={K_GAIN} lambda={LAMBDA}, 1 ms steps "
          f"(Python {platform.python_version()})")
    for duration in args.durations:
        runs = [run(duration, params) for _ in range(args.repeat)]
        best = {key: min(r[key] for r in runs) for key in ("closed_loop_us", "replay_wall_us", "replay_cpu_us")}
        r = {"duration_s": duration, "runs": runs,
             "us_per_step_best": best["closed_loop_us"],
             "replay_wall_us_per_step_best": best["replay_wall_us"],
             "replay_cpu_us_per_step_best": best["replay_cpu_us"],
             "substeps_per_step": runs[0]["substeps"], "rejected_per_step": runs[0]["rejected"],
             "rms_tracking_error_rad": runs[0]["rms_error"]}
        results.append(r)
        closed_runs = ", ".join(f"{x['closed_loop_us']:.1f}" for x in runs)
        print(f"{duration:6.0f} s: {best['closed_loop_us']:6.1f} us/step closed loop, replay "
              f"{best['replay_wall_us']:.1f} us wall / {best['replay_cpu_us']:.1f} us CPU "
              f"(best of {args.repeat}; closed-loop runs {closed_runs}), "
              f"{r['substeps_per_step']:.2f} substeps/step, {r['rejected_per_step']:.3f} rejected/step, "
              f"RMS error {r['rms_tracking_error_rad']:.3e} rad")
    regime_table = None
    if args.regime_seconds > 0:
        with tempfile.TemporaryDirectory() as folder:
            baseline = load_plant_revision(args.baseline, folder) if args.baseline else None
            history = paper_run_torques if args.regime_history == "paper" else pd_torques
            torques, p = history(args.regime_seconds, args.friction_model)
            regime_table = regimes(torques, p, baseline, args.repeat)
            if args.instructions:
                print("counting instructions with valgrind (about a minute) ...", flush=True)
                counted = {"new": instructions(os.path.join(ROOT, "plant"), torques, p)}
                if args.baseline:
                    counted["baseline"] = instructions(os.path.join(folder, "plant"), torques, p)
                regime_table["instructions_per_step"] = counted
        print(f"\nper regime, {args.regime_history} history, first {args.regime_seconds:g} s, "
              f"best of {args.repeat} interleaved replays"
              + (f", baseline = plant of {args.baseline}" if args.baseline else "")
              + f" (load average {os.getloadavg()[0]:.1f})")
        print_regimes(regime_table, bool(args.baseline))
        whole = regime_table["whole_replay_cpu_us"]
        print("whole replays, CPU us per step: " + ", ".join(
            f"{key} " + " ".join(f"{x:.1f}" for x in values) for key, values in whole.items()))
        counted = regime_table.get("instructions_per_step")
        if counted and counted["new"] is not None:
            line = f"instructions per step (valgrind): this plant {counted['new'] / 1e3:.1f} k"
            if "baseline" in counted:
                line += (f", baseline {counted['baseline'] / 1e3:.1f} k: speed-up "
                         f"{counted['baseline'] / counted['new']:.3f}x")
            print(line)
        elif counted:
            print("instructions per step: valgrind is not installed")
        if args.baseline:
            ratios = sorted(regime_table["whole_replay_speedups"])
            print(f"speed-up (baseline / this plant, each pair back to back): median {ratios[len(ratios) // 2]:.2f}x, "
                  f"range {ratios[0]:.2f}-{ratios[-1]:.2f}x (load average {os.getloadavg()[0]:.1f})")
    ok = all(min(r["us_per_step_best"], r["replay_wall_us_per_step_best"]) <= 30.0 for r in results)
    print("bar 30 us/step:", "met" if ok else "NOT met",
          f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs: other processes inflate wall time)")
    out_dir = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    os.makedirs(out_dir, exist_ok=True)
    suffix = "" if args.friction_model == 3 else f"_model{args.friction_model}"
    path = os.path.join(out_dir, f"plant_speed{suffix}.json")
    with open(path, "w") as f:
        json.dump({"friction_model": args.friction_model, "bar_us_per_step": 30.0, "bar_met": ok, "python": platform.python_version(),
                   "machine": platform.machine(), "load_average_1min": os.getloadavg()[0],
                   "results": results, "baseline": args.baseline, "regimes": regime_table}, f, indent=2)
    print("wrote", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
