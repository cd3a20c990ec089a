"""Accuracy of the LuGre plant against an independent stiff reference.

A torque sequence, piecewise constant over 1 ms, is recorded from a PD loop that tracks a
slow motion profile with pauses (sticking), velocity reversals with and without a
pause, stick-slip at low speed and sliding at up to 0.5 rad/s. The recording only
provides a realistic input; the comparison itself is open loop: the same torque
sequence is replayed into

* the plant (:class:`plant.FrictionJoint`, default LuGre parameters) stepped with
  communication steps of 0.1, 1 and 10 ms, and
* a reference: the same ODE written again here with numpy and integrated by
  scipy's Radau (rtol 1e-11, atol 1e-15 rad / 1e-14 rad/s / 1e-17 rad), restarted on
  every interval where the input is constant (so the input jumps are exact); an
  interval where Radau crawls (resting within 1e-17 rad/s of v = 0) is redone with
  BDF at the same tolerances (see RADAU_EVALUATION_BUDGET).

For the 10 ms step the torque is the recording sampled and held every 10 ms (an input
the master could really send); the reference replays that same held input.

Run ``python benchmarks/plant_accuracy.py`` (add ``--duration 2.5``); it prints max |dq|,
max |dqd| and the sub-steps per communication step, and writes
``benchmarks/results/plant_accuracy.json``.
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from plant import FrictionJoint, JointParameters  # noqa: E402

RECORD_STEP = 1e-3  # hold time of the recorded torque [s]


# ---------------------------------------------------------------------------
# Independent reference model (numpy), written from docs/method.md#plant.
# ---------------------------------------------------------------------------

class LuGreReference:
    """J v' = tau - F, z' = v - sigma0 |v| z / g(v), F = sigma0 z + sigma1 z' + sigma2 v.

    State vector y = [q, v, z]. The kink of |v| at v = 0 is left to Radau's step
    control (an event-restart variant was tried first: a v = 0 crossing that the
    event search misses inside one Radau step then runs with the wrong sign of |v|,
    which made that variant disagree with Radau, BDF and LSODA on the plain form).
    """

    def __init__(self, p):
        self.J = p.J
        self.s0, self.s1, self.s2 = p.sigma0, p.sigma1, p.sigma2
        self.pos = (p.Fc_pos, p.Fs_pos)
        self.neg = (p.Fc_neg, p.Fs_neg)
        self.vs, self.delta = p.vs, p.stribeck_exponent
        self.fallbacks = 0  # intervals redone with BDF (see RADAU_EVALUATION_BUDGET)

    def g_dg(self, v):
        """Stribeck level g(v) and slope dg/dv, levels picked by the sign of v."""
        fc, fs = self.pos if v >= 0.0 else self.neg
        x = abs(v) / self.vs
        ex = np.exp(-x ** self.delta)
        g = fc + (fs - fc) * ex
        dg = 0.0 if x == 0.0 else -(fs - fc) * ex * self.delta * x ** (self.delta - 1) * np.sign(v) / self.vs
        return g, dg

    def rhs(self, t, y, tau):
        _, v, z = y
        g, _ = self.g_dg(v)
        zd = v - self.s0 * abs(v) * z / g
        F = self.s0 * z + self.s1 * zd + self.s2 * v
        return np.array([v, (tau - F) / self.J, zd])

    def jac(self, t, y, tau):
        _, v, z = y
        g, dg = self.g_dg(v)
        sgn = 1.0 if v >= 0.0 else -1.0
        dzd_dv = 1.0 - self.s0 * z * (sgn * g - abs(v) * dg) / g ** 2
        dzd_dz = -self.s0 * abs(v) / g
        return np.array([
            [0.0, 1.0, 0.0],
            [0.0, -(self.s1 * dzd_dv + self.s2) / self.J, -(self.s0 + self.s1 * dzd_dz) / self.J],
            [0.0, dzd_dv, dzd_dz],
        ])


REFERENCE_RTOL = 1e-11
REFERENCE_ATOL = (1e-15, 1e-14, 1e-17)  # q [rad], v [rad/s], z [rad]
# Radau, at these tolerances, can crawl when the joint rests within ~1e-17 rad/s of the
# kink at v = 0 (seen at the end of the replay: v ~ 4e-18 rad/s, each fresh 1 ms
# interval costing 1.15 times the evaluations of the previous one, up to hundreds of
# thousands). An interval that needs more than this many evaluations is redone with
# BDF at the same tolerances; on the first 1.5 s of the replay BDF and Radau agree to
# 4e-12 rad in q and 2e-10 rad/s in qd. The replays count these fallbacks.
RADAU_EVALUATION_BUDGET = 4000


def reference_interval(model, y0, tau, duration, method="Radau"):
    """Integrate the reference over one constant-input interval (a fresh solver start)."""
    y0 = np.asarray(y0, dtype=float)
    sol = solve_ivp(model.rhs, (0.0, duration), y0, method=method, jac=model.jac, args=(tau,),
                    rtol=REFERENCE_RTOL, atol=np.array(REFERENCE_ATOL))
    if method == "Radau" and sol.nfev > RADAU_EVALUATION_BUDGET:
        model.fallbacks += 1
        return reference_interval(model, y0, tau, duration, method="BDF")
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y[:, -1].copy()


def reference_replay(p, torques, hold, info=None):
    """Reference states [q, v, z] at the end of each hold interval of a piecewise-constant torque.

    ``info``, a dict, receives the number of intervals redone with BDF ("bdf_fallbacks").
    """
    model = LuGreReference(p)
    y = np.array([p.q0, p.qd0, p.z0])
    out = np.empty((len(torques), 3))
    for k, tau in enumerate(torques):
        y = reference_interval(model, y, float(tau), hold)
        out[k] = y
    if info is not None:
        info["bdf_fallbacks"] = model.fallbacks
    return out


# ---------------------------------------------------------------------------
# Torque recording: a PD loop tracking a motion profile with pauses.
# ---------------------------------------------------------------------------

# (duration [s], peak velocity [rad/s], kind): "bump" = one sin^2 velocity lobe,
# "sine" = a full sine period of velocity (reversal without pause), "rest" = pause.
PROFILE = (
    (0.10, 0.0, "rest"),
    (0.40, 0.5, "bump"),
    (0.20, 0.0, "rest"),
    (0.40, -0.5, "bump"),
    (0.60, 0.04, "sine"),  # slow reversal: stick-slip and crossings at low speed
    (0.15, 0.0, "rest"),
    (0.50, 0.3, "sine"),
    (0.15, 0.0, "rest"),
)


def profile_reference(t):
    """Reference position, velocity and acceleration of :data:`PROFILE` at time t."""
    q = 0.0
    t0 = 0.0
    for duration, peak, kind in PROFILE:
        if t < t0 + duration or (t0 + duration >= profile_duration() - 1e-12):
            s = min(max(t - t0, 0.0), duration)
            w = math.pi / duration
            if kind == "rest":
                return q, 0.0, 0.0
            if kind == "bump":
                # v = peak sin^2(w s): integral peak (s/2 - sin(2 w s) / (4 w))
                return (q + peak * (s / 2.0 - math.sin(2.0 * w * s) / (4.0 * w)),
                        peak * math.sin(w * s) ** 2, peak * w * math.sin(2.0 * w * s))
            w2 = 2.0 * w
            return (q + peak * (1.0 - math.cos(w2 * s)) / w2, peak * math.sin(w2 * s),
                    peak * w2 * math.cos(w2 * s))
        if kind == "bump":
            q += peak * duration / 2.0
        t0 += duration
    return q, 0.0, 0.0


def profile_duration():
    return sum(d for d, _, _ in PROFILE)


def record_torque(p, duration, kp=3.6, kd=0.12):
    """Torque of a PD loop (with inertia feed-forward) on the plant, sampled every 1 ms.

    ``tau_k = J qr'' + kp (qr - q) + kd (qr' - qd)`` from the samples at t_k; default
    gains give a 60 rad/s, well damped loop whose friction-induced error is about
    Fs / kp ~ 0.02 rad (so the joint sticks and slips).
    """
    joint = FrictionJoint(p)
    joint.reset()
    n = int(round(duration / RECORD_STEP))
    torques = np.empty(n)
    for k in range(n):
        qr, vr, ar = profile_reference(k * RECORD_STEP)
        tau = p.J * ar + kp * (qr - joint.q) + kd * (vr - joint.qd)
        torques[k] = tau
        joint.tau = tau
        joint.step(RECORD_STEP)
    return torques


def plant_replay(p, torques, hold, comm_step):
    """Plant states at the end of each hold interval, stepped with ``comm_step``.

    Returns (states [n x 3: q, qd, z], total sub-steps, wall time of the step calls).
    """
    joint = FrictionJoint(p)
    joint.reset()
    per_hold = int(round(hold / comm_step))
    out = np.empty((len(torques), 3))
    substeps = 0
    wall = 0.0
    for k, tau in enumerate(torques):
        joint.tau = float(tau)
        t0 = time.perf_counter()
        for _ in range(per_hold):
            joint.step(comm_step)
            substeps += joint.n_substeps
        wall += time.perf_counter() - t0
        out[k] = (joint.q, joint.qd, joint.bristle_state)
    return out, substeps, wall


def compare(p, recorded, comm_step):
    """Max |dq|, |dqd|, |dz| of the plant against the reference for one communication step."""
    hold = max(comm_step, RECORD_STEP)
    stride = int(round(hold / RECORD_STEP))
    torques = recorded[::stride]
    t0 = time.perf_counter()
    info = {}
    ref = reference_replay(p, torques, hold, info)
    t_ref = time.perf_counter() - t0
    got, substeps, wall = plant_replay(p, torques, hold, comm_step)
    d = np.abs(got - ref)
    n_steps = len(torques) * int(round(hold / comm_step))
    return {
        "comm_step_s": comm_step,
        "n_comm_steps": n_steps,
        "max_abs_dq_rad": float(d[:, 0].max()),
        "max_abs_dqd_rad_s": float(d[:, 1].max()),
        "max_abs_dz_rad": float(d[:, 2].max()),
        "substeps_per_comm_step": substeps / n_steps,
        "plant_us_per_comm_step": 1e6 * wall / n_steps,
        "reference_seconds": t_ref,
        "reference_bdf_fallback_intervals": info["bdf_fallbacks"],
        "max_abs_qd_rad_s": float(np.abs(ref[:, 1]).max()),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=profile_duration(), help="replay length [s]")
    parser.add_argument("--steps", type=float, nargs="*", default=[1e-4, 1e-3, 1e-2],
                        help="communication steps [s]")
    args = parser.parse_args(argv)
    p = JointParameters()
    recorded = record_torque(p, args.duration)
    results = []
    print(f"LuGre plant vs Radau reference (rtol {REFERENCE_RTOL:g}), replay of {args.duration:.2f} s of recorded PD torque")
    print(f"{'comm step':>10} {'max|dq| rad':>12} {'max|dqd| rad/s':>15} {'max|dz| rad':>12} "
          f"{'substeps/step':>14} {'us/step':>8}")
    for h in args.steps:
        r = compare(p, recorded, h)
        results.append(r)
        print(f"{h * 1e3:8.1f}ms {r['max_abs_dq_rad']:12.3e} {r['max_abs_dqd_rad_s']:15.3e} "
              f"{r['max_abs_dz_rad']:12.3e} {r['substeps_per_comm_step']:14.2f} {r['plant_us_per_comm_step']:8.1f}")
    bars = {"max_abs_dq_rad": 1e-6, "max_abs_dqd_rad_s": 1e-4}
    ok = all(r[k] <= v for r in results for k, v in bars.items())
    print("bars |dq| <= 1e-6 rad, |dqd| <= 1e-4 rad/s:", "met" if ok else "NOT met")
    out_dir = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, "plant_accuracy.json")
    with open(path, "w") as f:
        json.dump({"duration_s": args.duration, "bars": bars, "bars_met": ok,
                   "max_abs_recorded_torque_N_m": float(np.abs(recorded).max()),
                   "results": results}, f, indent=2)
    print("wrote", path)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
