"""Accuracy of the plant, every friction law, against stiff references.

Torque histories, piecewise constant over 1 ms, are replayed open loop into

* the plant (:class:`plant.FrictionJoint`, each of the five laws with the history's
  other parameters) stepped with communication steps of 0.1, 1 and 10 ms, and
* a reference, restarted on every interval where the input is constant (so the input
  jumps are exact). Bristle laws (Dahl, LuGre, local TS): the same ODE written again
  here with numpy and integrated by scipy's Radau (rtol 1e-11, atol 1e-15 rad /
  1e-14 rad/s / 1e-17 rad); an interval where Radau crawls (resting within 1e-17 rad/s
  of v = 0) is redone with BDF at the same tolerances (see RADAU_EVALUATION_BUDGET).
  Static (Karnopp) law and GMS: written again here (:class:`StaticReference`,
  :class:`GMSReference`), their mode switches (sticks, reversals, element slips)
  located as events by scipy's DOP853 (rtol 1e-12; GMS 1e-13).

Every row also replays the reference's own solver at the plant's tolerances (the
parameters' ``rel_tol``, ``abs_tol_q``, ``abs_tol_qd`` times the kernel's scale): its
error (``ref@tol``) shows what the history makes of an ordinary solver's tolerance-level
local errors. Where it is large, the history amplifies them (an open-loop replay deciding
a break-away or a stick from differences at the tolerance level).

Histories (:func:`record_history`):

* ``profile``: a PD loop, with the law under test on the plant, tracking a slow motion
  profile with pauses (sticking), velocity reversals with and without a pause,
  stick-slip at low speed and sliding at up to 0.5 rad/s (:data:`PROFILE`,
  :func:`record_torque`);
* ``paper``: the applied torque of the paper's closed loop (scenario ``paper``, run
  ``fuzzy_observer``, its LuGre joint, the cores stepped at 1 ms in the scenario's
  order), its first ``--paper-seconds`` (default 4 s: the start-up from z0, the
  break-away and the stick event near t = 2.81 s, where the Stribeck curve amplifies
  local errors about 1000-fold within a few ms; ``--paper-seconds 20`` for the whole
  first 20 s);
* the other bundled scenarios (``reversal``, ``step``, ``load_disturbance``: tau +
  tau_load of their principal run) over their reference windows
  (``python -m servo_cosim.scenarios.workflows.reference``).

A scenario history is the same torque for every law (the scenario's own loop); with
``--recorded-with law`` each law's is recorded with that law in the scenario's loop
instead. That is a stress test rather than a measure of the integrator: the closed loop
holds the joint at its break-away and stick thresholds, so the open-loop replay of the
local TS and GMS histories turns tolerance-level differences into different sticks
(their ``ref@tol`` is far beyond the bars too).

For the 10 ms step the torque is the history sampled and held every 10 ms (an input the
master could really send); the reference replays that same held input.

Run ``python benchmarks/plant_accuracy.py`` (``--histories profile paper``, ``--laws 3``,
``--quick`` for the profile and the paper history with LuGre only); it prints, per
history, law and communication step, max |dq| and max |dqd| as fractions of the bars
(1e-6 rad, 1e-4 rad/s), ``ref@tol``, the accepted and rejected sub-steps per
communication step, the reference's wall time and how much the joint moves (max |qd| of
the reference, the share of steps with |qd| > :data:`MOVING_SPEED`; a row whose joint
never moves measures nothing and is marked), then per law the worst fractions over all
rows against the acceptance of at most half the bars, and writes
``benchmarks/results/plant_accuracy.json``. The references are cached in
``benchmarks/results/reference_cache/`` (keyed by the input, the parameters and the
reference's settings), so a second run costs the plant replays only.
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

import copy  # noqa: E402
import hashlib  # noqa: E402

from servo_cosim.plant import DAHL, FRICTION_LAWS, FRICTION_MODEL_NAMES, GMS, LOCAL_TS, LUGRE, STATIC, FrictionJoint, JointParameters  # noqa: E402
from servo_cosim.plant.integrator import scaled_tolerances  # noqa: E402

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
        self.p = p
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


class DahlReference(LuGreReference):
    """z' = v - sigma0 |v| z / Fc (Fc of the sign of v), F = sigma0 z + sigma2 v."""

    def fc(self, v):
        return self.pos[0] if v >= 0.0 else self.neg[0]

    def rhs(self, t, y, tau):
        _, v, z = y
        zd = v - self.s0 * abs(v) * z / self.fc(v)
        return np.array([v, (tau - self.s0 * z - self.s2 * v) / self.J, zd])

    def jac(self, t, y, tau):
        _, v, z = y
        k = self.s0 / self.fc(v)
        sgn = 1.0 if v >= 0.0 else -1.0
        return np.array([[0.0, 1.0, 0.0], [0.0, -self.s2 / self.J, -self.s0 / self.J],
                         [0.0, 1.0 - sgn * k * z, -k * abs(v)]])


class LocalTSReference(LuGreReference):
    """z' = alpha(v) z + v, F = sigma0 z + d0 v: alpha interpolated linearly between the rules."""

    def __init__(self, p):
        super().__init__(p)
        self.vi = np.array(p.ts_rule_velocity[:p.ts_n_rules], dtype=float)
        self.ai = np.array(p.ts_rule_alpha[:p.ts_n_rules], dtype=float)

    def alpha(self, v):
        return float(np.interp(v, self.vi, self.ai))  # constant beyond the outer rules

    def slope(self, v):
        if v <= self.vi[0] or v >= self.vi[-1]:
            return 0.0
        i = int(np.searchsorted(self.vi, v, side="right"))
        return (self.ai[i] - self.ai[i - 1]) / (self.vi[i] - self.vi[i - 1])

    def rhs(self, t, y, tau):
        _, v, z = y
        return np.array([v, (tau - self.s0 * z - self.s2 * v) / self.J, self.alpha(v) * z + v])

    def jac(self, t, y, tau):
        _, v, z = y
        return np.array([[0.0, 1.0, 0.0], [0.0, -self.s2 / self.J, -self.s0 / self.J],
                         [0.0, 1.0 + self.slope(v) * z, self.alpha(v)]])


def side_level(p, v, side):
    """Stribeck level g(v) [N.m] with the levels of ``side`` (+1: Fc_pos, Fs_pos; -1: the negative ones)."""
    fc, fs = (p.Fc_pos, p.Fs_pos) if side > 0 else (p.Fc_neg, p.Fs_neg)
    return fc + (fs - fc) * math.exp(-(abs(v) / p.vs) ** p.stribeck_exponent)


class StaticReference:
    """Static (Karnopp) law with its mode switches located as events by scipy.

    Sliding in direction s: ``J v' = tau - s g_s(v) - sigma2 v`` (g_s with the levels of
    side s). A constant input either holds the joint (|tau| within the static level of
    the side it pushes to) or breaks it loose toward tau. Held: the joint sticks on
    entering the band |v| < Dv (or on reaching v = 0), and sticks at the start of an
    interval where it is inside the band. Not held: reaching v = 0 reverses the sliding
    direction. State [q, v, 0] (no internal state).
    """

    def __init__(self, p, rtol=None, atol=None):
        self.p = p
        self.rtol = STATIC_REFERENCE_RTOL if rtol is None else rtol
        # q [rad], v [rad/s]; a third (z) entry is not used: the law has no internal state
        self.atol = STATIC_REFERENCE_ATOL if atol is None else tuple(atol[:2])

    def replay(self, torques, hold):
        p = self.p
        band = p.karnopp_velocity
        q, v, stuck, side = p.q0, p.qd0, False, 1
        out = np.zeros((len(torques), 3))
        for k, tau in enumerate(torques):
            tau = float(tau)
            holds = abs(tau) <= (p.Fs_pos if tau >= 0.0 else p.Fs_neg)
            if not stuck and abs(v) < band and holds:
                stuck, v = True, 0.0
            if stuck and not holds:
                stuck, v, side = False, 0.0, (1 if tau > 0.0 else -1)
            t = 0.0
            while not stuck and t < hold:
                def rhs(_, y, s=side):
                    return [y[1], (tau - s * side_level(p, y[1], s) - p.sigma2 * y[1]) / p.J]

                def stops(_, y, s=side):
                    return s * y[1]

                def enters_band(_, y, s=side):
                    return s * y[1] - band

                for event in (stops, enters_band):
                    event.terminal, event.direction = True, -1
                sol = solve_ivp(rhs, (t, hold), [q, v], method="DOP853", rtol=self.rtol,
                                atol=self.atol, events=[stops, enters_band] if holds else [stops])
                if not sol.success:
                    raise RuntimeError(sol.message)
                (q, v), t = sol.y[:, -1], sol.t[-1]
                if sol.status == 1:  # an event ended the integration
                    if holds:
                        stuck, v = True, 0.0
                    else:
                        side, v = -side, 0.0
            out[k, :2] = q, (0.0 if stuck else v)
        return out


class GMSReference:
    """GMS law with its element switches located as events by scipy (DOP853).

    State ``[q, v, F_1 .. F_n]`` and a mode per element. Sticking: ``F_i' = k_i v``.
    Slipping: ``F_i' = C (s a_i - F_i / g(v))`` with s the direction of motion, fixed from
    the first slip until the next reversal. ``J v' = tau - sum F_i - sigma2 v``. A
    sticking element starts slipping when its force in the direction of motion reaches
    its share of the Stribeck level, ``sgn(v) F_i >= a_i g(v)`` (checked at the start of
    every segment too, and located as a rising event inside it); with any element
    slipping, v reaching 0 is a reversal and every element sticks. The elements start
    sticking with ``F_i = k_i z0`` limited to ``a_i min(Fs_pos, Fs_neg)``. Each segment
    between two events is a fresh DOP853 start. Returned states: ``[q, v, sum F_i / sigma0]``.
    """

    def __init__(self, p, rtol=None, atol=None):
        self.p = p
        self.rtol = GMS_REFERENCE_RTOL if rtol is None else rtol
        self.atol = GMS_REFERENCE_ATOL if atol is None else atol  # q [rad], v [rad/s], F_i / sigma0 [rad]
        self.n = p.gms_n_elements
        self.k = np.array(p.gms_stiffness[:self.n], dtype=float)
        self.a = np.array(p.gms_fraction[:self.n], dtype=float)

    def level(self, v):
        """Stribeck level g(v) [N.m], levels picked by the sign of v."""
        return side_level(self.p, v, 1 if v >= 0.0 else -1)

    def margin(self, i, v, force):
        """``sgn(v) F_i - a_i g(v)`` [N.m]: the element slips when this reaches 0 (never at rest)."""
        if v == 0.0:
            return -self.a[i] * self.level(0.0)
        return math.copysign(1.0, v) * force - self.a[i] * self.level(v)

    def replay(self, torques, hold):
        p, n = self.p, self.n
        g0 = min(p.Fs_pos, p.Fs_neg)
        forces = [max(-a * g0, min(a * g0, k * p.z0)) for a, k in zip(self.a, self.k)]
        y = np.array([p.q0, p.qd0] + forces, dtype=float)
        slipping = [False] * n
        direction = 0.0
        atol = np.array([self.atol[0], self.atol[1]] + [self.atol[2] * p.sigma0] * n)
        out = np.empty((len(torques), 3))
        for row, tau in enumerate(torques):
            tau = float(tau)
            t = 0.0
            for _ in range(GMS_REFERENCE_MAX_SEGMENTS):
                v = y[1]
                for i in range(n):
                    if not slipping[i] and self.margin(i, v, y[2 + i]) >= 0.0:
                        if not any(slipping):
                            direction = math.copysign(1.0, v)
                        slipping[i] = True
                if t >= hold:
                    break
                modes, s = tuple(slipping), direction
                any_slipping = any(modes)

                def rhs(_, yy, modes=modes, s=s, any_slipping=any_slipping):
                    vv = yy[1]
                    g = self.level(vv) if any_slipping else 1.0
                    rates = [p.gms_attraction * (s * self.a[i] - yy[2 + i] / g) if modes[i] else self.k[i] * vv
                             for i in range(n)]
                    return [vv, (tau - sum(yy[2:]) - p.sigma2 * vv) / p.J] + rates

                events = []
                for i in range(n):
                    if not modes[i]:
                        def slips(_, yy, i=i):
                            return self.margin(i, yy[1], yy[2 + i])
                        slips.terminal, slips.direction = True, 1
                        events.append(slips)
                if any_slipping:
                    def reverses(_, yy, s=s):
                        return s * yy[1]
                    reverses.terminal, reverses.direction = True, -1
                    events.append(reverses)
                sol = solve_ivp(rhs, (t, hold), y, method="DOP853", rtol=self.rtol, atol=atol,
                                events=events)
                if not sol.success:
                    raise RuntimeError(sol.message)
                y, t = sol.y[:, -1].copy(), float(sol.t[-1])
                if sol.status != 1:
                    t = hold
                    continue
                fired = [j for j, te in enumerate(sol.t_events) if len(te)]
                if any_slipping and fired[-1] == len(events) - 1:
                    slipping = [False] * n  # reversal: every element sticks
                    direction = 0.0
                else:
                    sticking = [i for i in range(n) if not modes[i]]
                    for j in fired:
                        if not any(slipping):
                            direction = math.copysign(1.0, y[1])
                        slipping[sticking[j]] = True
            else:
                raise RuntimeError(f"GMS reference: more than {GMS_REFERENCE_MAX_SEGMENTS} events in one interval")
            out[row] = y[0], y[1], math.fsum(y[2:]) / p.sigma0
        return out


REFERENCE_MODELS = {DAHL: DahlReference, LUGRE: LuGreReference, LOCAL_TS: LocalTSReference}
EVENT_REFERENCES = {STATIC: StaticReference, GMS: GMSReference}
STATIC_REFERENCE_RTOL = 1e-12
STATIC_REFERENCE_ATOL = (1e-16, 1e-15)  # q [rad], v [rad/s]
# An element slip is found only where a DOP853 step ends beyond it: at rtol 1e-12 the steps
# jumped over a brief slip in the load_disturbance history (7.8 of the 1e-6 rad bar). At
# rtol 1e-13 the reference agrees with rtol 1e-14 and with steps of at most 1e-5 s to 1e-8
# of the bar there.
GMS_REFERENCE_RTOL = 1e-13
GMS_REFERENCE_ATOL = (1e-17, 1e-16, 1e-18)  # q [rad], v [rad/s], F_i / sigma0 [rad]
GMS_REFERENCE_MAX_SEGMENTS = 10000  # events in one interval: a guard against chattering

REFERENCE_RTOL = 1e-11
REFERENCE_ATOL = (1e-15, 1e-14, 1e-17)  # q [rad], v [rad/s], z [rad]
# Radau, at these tolerances, can crawl when the joint rests within ~1e-17 rad/s of the
# kink at v = 0 (seen at the end of the replay: v ~ 4e-18 rad/s, each fresh 1 ms
# interval costing 1.15 times the evaluations of the previous one, up to hundreds of
# thousands). An interval that needs more than this many evaluations is redone with
# BDF at the same tolerances; on the first 1.5 s of the replay BDF and Radau agree to
# 4e-12 rad in q and 2e-10 rad/s in qd. The replays count these fallbacks.
RADAU_EVALUATION_BUDGET = 4000


class _OverBudget(Exception):
    """Raised from the right-hand side when Radau exceeds RADAU_EVALUATION_BUDGET."""


def reference_interval(model, y0, tau, duration, method="Radau", rtol=None, atol=None):
    """Integrate the reference over one constant-input interval (a fresh solver start).

    ``rtol``, ``atol`` (q [rad], v [rad/s], z [rad]): default :data:`REFERENCE_RTOL`,
    :data:`REFERENCE_ATOL`.
    """
    rtol = REFERENCE_RTOL if rtol is None else rtol
    atol = REFERENCE_ATOL if atol is None else atol
    y0 = np.asarray(y0, dtype=float)
    rhs = model.rhs
    if method == "Radau":
        # Stop Radau at the budget rather than after it: the BDF redo is decided by the
        # same count, and the evaluations beyond the budget were thrown away anyway (a
        # 10 ms interval of the lightly damped Dahl presliding took up to 12000).
        evaluations = [0]

        def rhs(t, y, tau):
            evaluations[0] += 1
            if evaluations[0] > RADAU_EVALUATION_BUDGET:
                raise _OverBudget
            return model.rhs(t, y, tau)
    try:
        sol = solve_ivp(rhs, (0.0, duration), y0, method=method, jac=model.jac, args=(tau,),
                        rtol=rtol, atol=np.array(atol))
    except _OverBudget:
        model.fallbacks += 1
        return reference_interval(model, y0, tau, duration, "BDF", rtol, atol)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y[:, -1].copy()


def reference_replay(p, torques, hold, info=None, tolerances=None):
    """Reference states [q, v, z] at the end of each hold interval of a piecewise-constant torque.

    z is the bristle deflection (GMS: sum F_i / sigma0; static law: 0). ``info``, a dict,
    receives the number of intervals redone with BDF ("bdf_fallbacks") and the kind of
    reference ("kind"). ``tolerances``: ``(rtol, atol_q, atol_qd, atol_z)`` for the
    reference's solver instead of its tight defaults (``scaled_tolerances(p)``: the ones
    the plant holds each sub-step to).
    """
    rtol, atol = (None, None) if tolerances is None else (tolerances[0], tuple(tolerances[1:]))
    out = np.empty((len(torques), 3))
    if p.friction_model in EVENT_REFERENCES:
        reference = EVENT_REFERENCES[p.friction_model](p, rtol, atol)
        if info is not None:
            info["bdf_fallbacks"] = 0
            info["kind"] = f"events, DOP853 rtol {reference.rtol:g}"
        return reference.replay(torques, hold)
    model = REFERENCE_MODELS[p.friction_model](p)
    y = np.array([p.q0, p.qd0, p.z0])
    for k, tau in enumerate(torques):
        y = reference_interval(model, y, float(tau), hold, rtol=rtol, atol=atol)
        out[k] = y
    if info is not None:
        info["bdf_fallbacks"] = model.fallbacks
        info["kind"] = f"Radau rtol {REFERENCE_RTOL if rtol is None else rtol:g}"
    return out


CACHE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "reference_cache")


def cached_reference(p, torques, hold, tolerances=None):
    """:func:`reference_replay`, cached on disk by input, parameters and reference settings."""
    key = hashlib.sha256(repr((sorted(vars(p).items()), np.asarray(torques, dtype=float).tobytes(), hold,
                               REFERENCE_RTOL, REFERENCE_ATOL, RADAU_EVALUATION_BUDGET)
                         + (() if tolerances is None else ("tolerances",) + tuple(tolerances))
                         + ((STATIC_REFERENCE_RTOL, STATIC_REFERENCE_ATOL) if p.friction_model == STATIC else ())
                         + ((GMS_REFERENCE_RTOL, GMS_REFERENCE_ATOL) if p.friction_model == GMS else ())
                         ).encode()).hexdigest()[:20]
    path = os.path.join(CACHE, key + ".npz")
    if os.path.exists(path):
        with np.load(path, allow_pickle=False) as data:
            return data["states"], {"bdf_fallbacks": int(data["fallbacks"]), "kind": str(data["kind"]),
                                    "cached": True}
    info = {}
    states = reference_replay(p, torques, hold, info, tolerances)
    os.makedirs(CACHE, exist_ok=True)
    np.savez(path, states=states, fallbacks=info["bdf_fallbacks"], kind=info["kind"])
    info["cached"] = False
    return states, info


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

    Returns (states [n x 3: q, qd, bristle_state], accepted sub-steps, wall time of the
    step calls, rejected sub-steps).
    """
    joint = FrictionJoint(p)
    joint.reset()
    per_hold = int(round(hold / comm_step))
    out = np.empty((len(torques), 3))
    substeps = rejected = 0
    wall = 0.0
    for k, tau in enumerate(torques):
        joint.tau = float(tau)
        t0 = time.perf_counter()
        for _ in range(per_hold):
            joint.step(comm_step)
            substeps += joint.n_substeps
            rejected += joint.n_rejected
        wall += time.perf_counter() - t0
        out[k] = (joint.q, joint.qd, joint.bristle_state)
    return out, substeps, wall, rejected


BARS = {"max_abs_dq_rad": 1e-6, "max_abs_dqd_rad_s": 1e-4}
#: A reference velocity above this counts the step as moving [rad/s]; a row with no
#: moving step measures nothing (the joint rests) and is marked.
MOVING_SPEED = 1e-3


def fraction_of_bars(states, ref):
    """``(max |dq| / 1e-6 rad, max |dqd| / 1e-4 rad/s)`` of states [n x 3] against the reference."""
    d = np.abs(states - ref)
    return float(d[:, 0].max()) / BARS["max_abs_dq_rad"], float(d[:, 1].max()) / BARS["max_abs_dqd_rad_s"]


def compare(p, recorded, comm_step):
    """Max |dq|, |dqd|, |dz| of the plant against the reference for one communication step.

    Also the larger of the same two figures for the reference's own solver run at the
    plant's tolerances (``same_tolerance_fraction_of_bar``): what the history makes of an
    ordinary solver's tolerance-level local errors. A history that amplifies them
    strongly (an open-loop replay that hovers at a break-away or stick event) shows it
    here.
    """
    hold = max(comm_step, RECORD_STEP)
    stride = int(round(hold / RECORD_STEP))
    torques = recorded[::stride]
    t0 = time.perf_counter()
    ref, info = cached_reference(p, torques, hold)
    t_ref = time.perf_counter() - t0
    same_tolerance = max(fraction_of_bars(cached_reference(p, torques, hold, scaled_tolerances(p))[0], ref))
    got, substeps, wall, rejected = plant_replay(p, torques, hold, comm_step)
    fractions = fraction_of_bars(got, ref)
    d = np.abs(got - ref)
    n_steps = len(torques) * int(round(hold / comm_step))
    worst = int(np.argmax(d[:, 1]))
    return {
        "comm_step_s": comm_step,
        "n_comm_steps": n_steps,
        "max_abs_dq_rad": float(d[:, 0].max()),
        "max_abs_dqd_rad_s": float(d[:, 1].max()),
        "max_abs_dz_rad": float(d[:, 2].max()),
        "dq_fraction_of_bar": fractions[0],
        "dqd_fraction_of_bar": fractions[1],
        "same_tolerance_fraction_of_bar": same_tolerance,
        "time_of_max_dqd_s": (worst + 1) * hold,
        "substeps_per_comm_step": substeps / n_steps,
        "rejected_per_comm_step": rejected / n_steps,
        "plant_us_per_comm_step": 1e6 * wall / n_steps,
        "reference": info["kind"],
        "reference_seconds": t_ref,
        "reference_cached": info["cached"],
        "reference_bdf_fallback_intervals": info["bdf_fallbacks"],
        "max_abs_qd_rad_s": float(np.abs(ref[:, 1]).max()),
        "moving_share": float(np.mean(np.abs(ref[:, 1]) > MOVING_SPEED)),
        "vacuous": bool(np.all(np.abs(ref[:, 1]) <= MOVING_SPEED)),
    }


def summarize(results):
    """Per law: the worst dq/bar and dqd/bar over the rows, where, the rows whose joint never
    moves, and the worst fraction of a bar of the reference's solver at the plant's tolerances."""
    out = {}
    for r in results:
        where = f"{r['history']} {r['comm_step_s'] * 1e3:g} ms"
        w = out.setdefault(r["law"], {"dq_fraction_of_bar": -1.0, "dqd_fraction_of_bar": -1.0, "vacuous_rows": [],
                                      "same_tolerance_fraction_of_bar": -1.0})
        for key, label in (("dq_fraction_of_bar", "dq_where"), ("dqd_fraction_of_bar", "dqd_where")):
            if r[key] > w[key]:
                w[key], w[label] = r[key], where
        if r["same_tolerance_fraction_of_bar"] > w["same_tolerance_fraction_of_bar"]:
            w["same_tolerance_fraction_of_bar"], w["same_tolerance_where"] = r["same_tolerance_fraction_of_bar"], where
        if r["vacuous"]:
            w["vacuous_rows"].append(where)
    for w in out.values():
        w["within_half_the_bars"] = max(w["dq_fraction_of_bar"], w["dqd_fraction_of_bar"]) <= 0.5
    return out


# ---------------------------------------------------------------------------
# Torque histories of the bundled scenarios: their cores stepped directly.
# ---------------------------------------------------------------------------

#: Scenario -> seconds replayed (the paper's default; the others: their reference windows).
SCENARIO_SECONDS = {"paper": 4.0, "reversal": 2.6, "step": 1.0, "load_disturbance": 2.5}


def scenario_torque(name, seconds, law=None):
    """Applied torque tau + tau_load of a bundled scenario's principal run, every 1 ms.

    The scenario's cores (plant, controller, trajectories; the parameters its FMU
    settings give) are stepped directly at the scenario's 1 ms step, each after its
    inputs are read from the current outputs of their sources in the scenario's
    component order (Gauss-Seidel, as the scenarios run). ``law`` (a friction law; None:
    the scenario's own) is set on the plant core before the run, so the history is
    recorded with that law in the closed loop. Returns the torques and the plant's
    parameters.
    """
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import speed  # the benchmark that maps scenario settings to the cores
    from servo_cosim.scenarios.engine.fmus import load_system
    from servo_cosim.scenarios.language.scenario import load

    scenario = load(name, stop=seconds)
    if scenario.experiment.step != RECORD_STEP or any(c.delay for c in scenario.connections):
        raise SystemExit(f"{name}: this benchmark replays 1 ms histories without delays")
    system = load_system(scenario)
    cores = speed.make_cores(system, scenario.principal_run)
    inputs = {}
    for connection in scenario.connections:
        source, target = str(connection.source).split("."), str(connection.target).split(".")
        inputs.setdefault(target[0], []).append((target[1], cores[source[0]], source[1]))
    plant_name = next(n for n, c in cores.items() if isinstance(c, FrictionJoint))
    joint = cores[plant_name]
    if law is not None and law != joint.parameters.friction_model:
        joint.parameters.friction_model = law
        joint.reset()  # the law takes effect at a reset
    n = system.experiment.n_steps
    torques = np.empty(n)
    for k in range(n):
        for name_, core in cores.items():
            for attribute, source, output in inputs.get(name_, ()):
                setattr(core, attribute, getattr(source, output))
            if core is joint:
                torques[k] = joint.tau + joint.tau_load
            core.step(RECORD_STEP)
    p = copy.deepcopy(joint.parameters)
    return torques, p


def record_history(name, law, paper_seconds, recorded_with="scenario"):
    """Torques every 1 ms and plant parameters of history ``name`` for ``law``.

    The profile is always recorded with ``law`` in its PD loop, so that every law sticks,
    breaks away and reverses in it (a LuGre recording stays below the static law's
    break-away level). A scenario history, by default (``recorded_with="scenario"``), is
    the applied torque of the scenario's own closed loop (its LuGre joint), the same
    torques for every law, the parameters then given ``law``. ``"law"``: recorded with
    ``law`` in the scenario's loop instead, a stress test: the controller holds the
    joint near its break-away and stick events, so that an open-loop replay decides
    them from tolerance-level differences (see the ``same_tolerance_fraction_of_bar`` of
    :func:`compare`).
    """
    if name == "profile":
        p = with_law(JointParameters(), law)
        return record_torque(p, profile_duration()), p
    seconds = paper_seconds if name == "paper" else SCENARIO_SECONDS[name]
    torques, p = scenario_torque(name, seconds, law if recorded_with == "law" else None)
    return torques, with_law(p, law)


def with_law(p, law):
    """A copy of the parameters with another friction law (the other fields kept)."""
    q = copy.deepcopy(p)
    q.friction_model = law
    return q


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--histories", nargs="*", default=["profile"] + list(SCENARIO_SECONDS),
                        help="profile and/or bundled scenario names (default: all)")
    parser.add_argument("--laws", type=int, nargs="*", default=list(FRICTION_LAWS), choices=list(FRICTION_LAWS),
                        help="friction laws: " + ", ".join(f"{n} {name}" for n, name in FRICTION_MODEL_NAMES.items())
                        + " (default: all)")
    parser.add_argument("--paper-seconds", type=float, default=SCENARIO_SECONDS["paper"],
                        help="seconds of the paper history (default 4: through the stick event at 2.81 s)")
    parser.add_argument("--steps", type=float, nargs="*", default=[1e-4, 1e-3, 1e-2],
                        help="communication steps [s]")
    parser.add_argument("--quick", action="store_true", help="profile and paper history, LuGre only")
    parser.add_argument("--recorded-with", choices=("scenario", "law"), default="scenario",
                        help="record the scenario histories with the scenario's own plant (LuGre), the same "
                             "torques for every law (default), or with the law under test in the loop (a stress "
                             "test); the profile is always recorded with the law under test")
    args = parser.parse_args(argv)
    if args.quick:
        args.histories, args.laws = ["profile", "paper"], [LUGRE]
    results = []
    print(f"plant vs reference (bristle laws: Radau rtol {REFERENCE_RTOL:g}; static: events, DOP853 rtol "
          f"{STATIC_REFERENCE_RTOL:g}; GMS: events, DOP853 rtol {GMS_REFERENCE_RTOL:g}), "
          "open-loop replays of 1 ms torque histories, "
          + "the profile recorded with the law under test in its PD loop, the scenario histories "
          + ("with the law under test in the scenario's loop (stress test)" if args.recorded_with == "law" else
             "with the scenario's own plant (LuGre), the same torques for every law")
          + "; errors as fractions of the bars 1e-6 rad, 1e-4 rad/s; ref@tol: the larger of the two for the "
          "reference's solver run at the plant's own tolerances; motion of the reference: max |qd| and the share "
          f"of steps with |qd| > {MOVING_SPEED:g} rad/s (load average {os.getloadavg()[0]:.1f})")
    print(f"{'history':>16} {'law':>9} {'step':>7} {'dq/bar':>8} {'dqd/bar':>8} {'ref@tol':>8} {'at t [s]':>9} "
          f"{'substeps':>9} {'rejected':>9} {'us/step':>8} {'ref s':>6} {'max|qd|':>8} {'moving':>7}")
    history_seconds = {}
    for name in args.histories:
        t_history = time.perf_counter()
        for law in args.laws:
            torques, p = record_history(name, law, args.paper_seconds, args.recorded_with)
            for h in args.steps:
                r = compare(p, torques, h)
                r.update(history=name, law=FRICTION_MODEL_NAMES[law], seconds=len(torques) * RECORD_STEP)
                results.append(r)
                print(f"{name:>16} {r['law']:>9} {h * 1e3:5.1f}ms {r['dq_fraction_of_bar']:8.3f} "
                      f"{r['dqd_fraction_of_bar']:8.3f} {r['same_tolerance_fraction_of_bar']:8.3g} "
                      f"{r['time_of_max_dqd_s']:9.3f} "
                      f"{r['substeps_per_comm_step']:9.2f} {r['rejected_per_comm_step']:9.3f} "
                      f"{r['plant_us_per_comm_step']:8.1f} {r['reference_seconds']:6.1f} {r['max_abs_qd_rad_s']:8.2g} "
                      f"{100 * r['moving_share']:6.1f}%{'  NEVER MOVES' if r['vacuous'] else ''}", flush=True)
        history_seconds[name] = time.perf_counter() - t_history
        print(f"{name:>16}: {history_seconds[name]:.0f} s (recordings, references, replays)", flush=True)
    summary = summarize(results)
    print("per law, worst over the histories and steps (acceptance: at most half the bars):")
    for law, w in summary.items():
        print(f"{law:>9}: dq/bar {w['dq_fraction_of_bar']:.3g} ({w['dq_where']}), dqd/bar "
              f"{w['dqd_fraction_of_bar']:.3g} ({w['dqd_where']}); within half the bars: "
              f"{'yes' if w['within_half_the_bars'] else 'NO'}; the reference's solver at the plant's tolerances: "
              f"{w['same_tolerance_fraction_of_bar']:.3g} ({w['same_tolerance_where']})"
              + (f"; rows where the joint never moves: {', '.join(w['vacuous_rows'])}" if w["vacuous_rows"] else ""))
    worst = max(max(r["dq_fraction_of_bar"], r["dqd_fraction_of_bar"]) for r in results)
    vacuous = [row for w in summary.values() for row in w["vacuous_rows"]]
    print(f"worst fraction of a bar: {worst:.3f}; bars met: {'yes' if worst <= 1.0 else 'NO'}; "
          f"within half the bars: {'yes' if worst <= 0.5 else 'NO'}; rows where the joint never moves: "
          f"{len(vacuous)}")
    out_dir = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, "plant_accuracy.json")
    with open(path, "w") as f:
        json.dump({"bars": BARS, "worst_fraction_of_bar": worst, "load_average_1min": os.getloadavg()[0],
                   "per_law": summary, "history_wall_seconds": history_seconds, "results": results}, f, indent=2)
    print("wrote", path)
    return 0 if worst <= 1.0 else 1


if __name__ == "__main__":
    sys.exit(main())
