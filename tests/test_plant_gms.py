"""GMS friction element by element: which elements stick or slip after each event.

The joint's GMS law (plant/friction.py, plant/integrator.py) is compared with an
event-driven reference written here from the law's definition alone:

* sticking element i: ``F_i' = k_i v``; it starts slipping when its force in the
  direction of motion reaches its share of the Stribeck level, ``sgn(v) F_i >= a_i g(v)``;
* slipping element i: ``F_i' = C (sgn(v) a_i - F_i / g(v))``; every slipping element
  sticks when the velocity changes sign;
* ``J v' = tau - sum F_i - sigma2 v``.

The reference integrates with classical fixed-step RK4 (steps far below every time
constant) and switches modes at the end of the step where a condition first holds.
"""
import math

import pytest

from servo_cosim.plant import GMS, FrictionJoint, JointParameters

P = JointParameters(friction_model=GMS)
N = P.gms_n_elements
K = P.gms_stiffness[:N]
A = P.gms_fraction[:N]
H = 1e-4  # communication step of the joint [s]
REF_SUBSTEPS = 5  # reference RK4 steps per communication step


def g_ref(v):
    fc, fs = (P.Fc_pos, P.Fs_pos) if v >= 0 else (P.Fc_neg, P.Fs_neg)
    return fc + (fs - fc) * math.exp(-abs(v / P.vs) ** P.stribeck_exponent)


def reference_run(torque_of_t, n_steps):
    """Event-driven reference; returns the modes after each communication step and the event log."""
    v = 0.0
    forces = [0.0] * N
    slipping = [False] * N
    modes, events = [], []
    dt = H / REF_SUBSTEPS

    def rhs(vv, fs, tau, sgn, slip):
        g = g_ref(vv)
        rates = [P.gms_attraction * (sgn * A[i] - fs[i] / g) if slip[i] else K[i] * vv for i in range(N)]
        return (tau - sum(fs) - P.sigma2 * vv) / P.J, rates

    for k in range(n_steps):
        tau = torque_of_t(k * H)
        for j in range(REF_SUBSTEPS):
            sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
            slip = tuple(slipping)
            k1v, k1 = rhs(v, forces, tau, sgn, slip)
            k2v, k2 = rhs(v + 0.5 * dt * k1v, [f + 0.5 * dt * r for f, r in zip(forces, k1)], tau, sgn, slip)
            k3v, k3 = rhs(v + 0.5 * dt * k2v, [f + 0.5 * dt * r for f, r in zip(forces, k2)], tau, sgn, slip)
            k4v, k4 = rhs(v + dt * k3v, [f + dt * r for f, r in zip(forces, k3)], tau, sgn, slip)
            v_new = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
            forces = [f + dt / 6.0 * (a + 2 * b + 2 * c + d) for f, a, b, c, d in zip(forces, k1, k2, k3, k4)]
            t = k * H + (j + 1) * dt
            if any(slipping) and v * v_new < 0.0:
                slipping = [False] * N
                events.append((t, tuple(slipping)))
            elif v_new != 0.0:
                s = 1.0 if v_new > 0.0 else -1.0
                starts = [i for i in range(N) if not slipping[i] and s * forces[i] >= A[i] * g_ref(v_new)]
                for i in starts:
                    slipping[i] = True
                if starts:
                    events.append((t, tuple(slipping)))
            v = v_new
        modes.append(tuple(slipping))
    return modes, events


def joint_run(torque_of_t, n_steps):
    joint = FrictionJoint(P)
    modes, velocity = [], []
    for k in range(n_steps):
        joint.tau = torque_of_t(k * H)
        joint.step(H)
        modes.append(tuple(joint._slipping))
        velocity.append(joint.qd)
    return modes, velocity


def distinct(sequence):
    out = []
    for m in sequence:
        if not out or out[-1] != m:
            out.append(m)
    return out


def cycle(t):
    """One torque period of 0.4 s, amplitude 0.1 N.m: beyond both break-away levels."""
    return 0.1 * math.sin(2.0 * math.pi * t / 0.4)


N_STEPS = int(round(0.45 / H))


@pytest.fixture(scope="module")
def reference():
    """The reference run (it does not involve the plant, so one run serves every test)."""
    return reference_run(cycle, N_STEPS)


def test_reference_breaks_loose_element_by_element_in_both_directions(reference):
    """The reference itself: from rest the elements slip in the order of a_i / k_i, in each direction."""
    modes, events = reference
    stick = (False,) * N
    one_by_one = [tuple(i < m for i in range(N)) for m in range(N + 1)]  # 0, 1, ..., N slipping
    # positive break-away, the reversal sticks all, negative break-away, reversal, positive again
    assert distinct(modes) == one_by_one * 3
    assert one_by_one[0] == stick
    assert all(a / k < a2 / k2 for a, k, a2, k2 in zip(A, K, A[1:], K[1:]))  # the order above


def test_joint_modes_match_the_reference_after_every_event(reference):
    """At every communication step away from a reference event the joint's modes are the reference's.

    The joint runs here, in the test, not in a shared fixture, so that a tool that maps each
    test to the plant functions it calls (mutation testing) sees this test call the GMS kernel.
    """
    ref_modes, events = reference
    modes, _ = joint_run(cycle, N_STEPS)
    event_times = [t for t, _ in events]
    assert len(event_times) >= 3 * N
    compared = 0
    for k, (got, want) in enumerate(zip(modes, ref_modes)):
        t = (k + 1) * H
        if any(abs(t - te) < 2 * H for te in event_times):
            continue
        assert got == want, f"t = {t:.4f} s: joint slipping {got}, reference {want}"
        compared += 1
    assert compared > 0.9 * len(modes)
    # no mode the reference passes through is skipped, none added
    assert distinct(modes) == distinct(ref_modes)


def test_break_away_levels_of_each_side():
    """Each element starts slipping when its force reaches a_i g(v) of the side it moves to.

    Over the step where it starts slipping, its force goes from just below its share
    of the level of the side it moves to, to about that share (the two sides' levels
    differ by a third, so the bounds tell them apart).
    """
    joint = FrictionJoint(P)
    seen = set()
    for k in range(int(round(0.45 / H))):
        before, v_before, f_before = list(joint._slipping), joint.qd, list(joint._forces)
        joint.tau = cycle(k * H)
        joint.step(H)
        v = joint.qd
        for i in range(N):
            if joint._slipping[i] and not before[i]:
                seen.add((i, v > 0))
                assert v * v_before > 0.0
                assert 0.85 < f_before[i] / math.copysign(A[i] * g_ref(v_before), v_before) < 1.0
                assert 0.95 < joint._forces[i] / math.copysign(A[i] * g_ref(v), v) < 1.15
    assert seen == {(i, positive) for i in range(N) for positive in (True, False)}


def test_a_joint_at_rest_with_no_force_stays_at_rest_whatever_the_element_modes():
    """At v = 0 the slip law has no direction (sgn = 0): with no torque and no element force,
    slipping elements feel no pull either way, and nothing moves."""
    from servo_cosim.plant import integrator
    for slipping in ([True] * N, [i % 2 == 0 for i in range(N)], [False] * N):
        forces, modes = [0.0] * N, list(slipping)
        q, v = integrator.gms_advance(0.25, 0.0, forces, modes, 1e-4, 1e-2, 0.0, P)[:2]
        assert (q, v, forces, modes) == (0.25, 0.0, [0.0] * N, slipping)


def segment_modes_of_each_step(monkeypatch, step):
    """Run ``step()`` repeatedly (it returns False to stop); per communication step, the list of
    (slipping modes, direction) of the segments the GMS kernel integrated between its events."""
    from servo_cosim.plant import integrator
    rates = integrator.gms_element_rates
    steps = [[]]

    def recorded(v, forces, slipping, p, direction):
        segment = (tuple(slipping), direction)
        if not steps[-1] or steps[-1][-1] != segment:
            steps[-1].append(segment)
        return rates(v, forces, slipping, p, direction)
    monkeypatch.setattr(integrator, "gms_element_rates", recorded)
    while step():
        steps.append([])
    return [s for s in steps if s]


def test_within_a_step_only_a_reversal_sticks_slipping_elements(monkeypatch):
    """Event by event inside each communication step: a slip event adds slipping elements and
    keeps those already slipping; only a change of the direction of motion sticks them all."""
    joint = FrictionJoint(P)
    k = [0]

    def cycle_step():
        joint.tau = cycle(k[0] * 1e-3)
        joint.step(1e-3)
        k[0] += 1
        return k[0] < 450
    checked = {"slip": 0, "reversal": 0}
    for segments in segment_modes_of_each_step(monkeypatch, cycle_step):
        for (modes, sgn), (next_modes, next_sgn) in zip(segments, segments[1:]):
            if sgn * next_sgn < 0.0:
                assert next_modes == (False,) * N
                checked["reversal"] += 1
            else:
                assert all(n or not m for m, n in zip(modes, next_modes)) and next_modes != modes
                checked["slip"] += 1
    assert checked["slip"] >= 2 * N and checked["reversal"] >= 2
    # from rest with an element already marked slipping, setting off is not a reversal
    from servo_cosim.plant import integrator
    forces, slipping = [0.0] * N, [True] + [False] * (N - 1)

    def from_rest():
        integrator.gms_advance(0.0, 0.0, forces, slipping, 1e-4, 1e-2, 0.09, P)
        return False
    (segments,) = segment_modes_of_each_step(monkeypatch, from_rest)
    assert segments[0] == ((True,) + (False,) * (N - 1), 0.0) and len(segments) >= 3
    assert all(modes[0] for modes, _ in segments) and slipping[0]
