"""Physics of the joint and its friction laws (docs/method.md#plant)."""
import json
import math
import random

import pytest

from servo_cosim.plant import DAHL, GMS, LOCAL_TS, LUGRE, STATIC, FrictionJoint, JointParameters
from servo_cosim.plant.friction import ts_alpha, ts_memberships

ALL_LAWS = [STATIC, DAHL, LUGRE, LOCAL_TS, GMS]
P0 = JointParameters()


def g_ref(v, p=P0):
    """Stribeck level, written again here from docs/method.md#plant."""
    fc, fs = (p.Fc_pos, p.Fs_pos) if v >= 0 else (p.Fc_neg, p.Fs_neg)
    return fc + (fs - fc) * math.exp(-abs(v / p.vs) ** p.stribeck_exponent)


def joint_of(law, **kw):
    return FrictionJoint(JointParameters(friction_model=law, **kw))


def run(joint, torque_of_t, duration, h=1e-3, t0=0.0):
    """Step with tau = torque_of_t(t) held over each step; return the list of (t, q, qd, F)."""
    out = []
    n = int(round(duration / h))
    for k in range(n):
        joint.tau = torque_of_t(t0 + k * h)
        joint.step(h)
        out.append((t0 + (k + 1) * h, joint.q, joint.qd, joint.friction_torque))
    return out


# --------------------------------------------------------------------- presliding

@pytest.mark.parametrize("law, tau", [(LUGRE, 0.005), (LUGRE, -0.03), (DAHL, 0.005), (DAHL, -0.01)])
def test_static_equilibrium_below_breakaway(law, tau):
    """A slow smooth ramp to a sub-break-away torque, then hold: the joint rests at z = tau/sigma0.

    The displacement follows the quasi-static presliding curve dz/dq = 1 - sigma0 z / L,
    q = -(L/sigma0) ln(1 - tau/L) with L = Fs (LuGre at v ~ 0) or Fc (Dahl): tau/sigma0
    to first order in tau/L.
    """
    joint = joint_of(law)
    # smooth (C1) ramp over 0.5 s: no kink to ring the lightly damped Dahl presliding mode
    run(joint, lambda t: tau * 0.5 * (1.0 - math.cos(math.pi * min(t / 0.5, 1.0))), 1.5)
    assert abs(joint.qd) < 1e-9
    assert joint.bristle_state == pytest.approx(tau / P0.sigma0, rel=1e-7)
    assert joint.friction_torque == pytest.approx(tau, rel=1e-6)
    if law == LUGRE:
        level = P0.Fs_pos if tau > 0 else P0.Fs_neg
    else:
        level = P0.Fc_pos if tau > 0 else P0.Fc_neg
    expected = -math.copysign(level, tau) / P0.sigma0 * math.log(1.0 - abs(tau) / level)
    assert joint.q == pytest.approx(expected, rel=2e-3)
    if abs(tau) / level <= 0.1:
        assert joint.q == pytest.approx(tau / P0.sigma0, rel=0.06)  # the small-torque limit


# --------------------------------------------------------------------- sliding

SLIDING_TORQUES = [0.03, 0.05, 0.1, -0.035, -0.05, -0.1]


@pytest.mark.parametrize("law", [STATIC, LUGRE, GMS])
@pytest.mark.parametrize("tau", SLIDING_TORQUES)
def test_sliding_under_a_constant_torque_is_on_the_stribeck_curve(law, tau):
    joint = joint_of(law, qd0=math.copysign(0.5, tau))
    run(joint, lambda t: tau, 1.0)
    v = joint.qd
    assert abs(joint.qdd) < 1e-6  # steady
    assert abs(v) > 0.1
    expected = math.copysign(g_ref(v), v) + P0.sigma2 * v
    assert joint.friction_torque == pytest.approx(expected, rel=1e-8, abs=1e-12)
    assert joint.friction_torque == pytest.approx(tau, rel=1e-7)


@pytest.mark.parametrize("tau", SLIDING_TORQUES)
def test_dahl_slides_at_the_coulomb_level(tau):
    joint = joint_of(DAHL, qd0=math.copysign(0.5, tau))
    run(joint, lambda t: tau, 1.0)
    v = joint.qd
    fc = P0.Fc_pos if v > 0 else P0.Fc_neg
    assert joint.friction_torque == pytest.approx(math.copysign(fc, v) + P0.sigma2 * v, rel=1e-8)


def test_asymmetry_of_the_levels():
    # Same torque magnitude, opposite signs: different steady velocities (Fc_neg > Fc_pos) ...
    speeds = {}
    for sign in (1.0, -1.0):
        joint = joint_of(LUGRE, qd0=0.5 * sign)
        run(joint, lambda t: 0.05 * sign, 1.0)
        speeds[sign] = joint.qd
    assert speeds[1.0] == pytest.approx((0.05 - P0.Fc_pos) / P0.sigma2, rel=1e-4)  # 0.7 rad/s
    assert speeds[-1.0] == pytest.approx(-(0.05 - P0.Fc_neg) / P0.sigma2, rel=1e-4)  # -0.6 rad/s
    # ... and a torque between the two break-away levels frees the joint one way only.
    for sign, moves in ((1.0, True), (-1.0, False)):
        joint = joint_of(STATIC)
        run(joint, lambda t: 0.07 * sign, 0.2)
        assert (abs(joint.q) > 1e-3) == moves


def test_lugre_presliding_stiffness_is_symmetric_but_breakaway_is_not():
    # LuGre under 0.065 N.m: beyond Fs_pos (0.06) it breaks away, below Fs_neg (0.08) it holds.
    joint = joint_of(LUGRE)
    run(joint, lambda t: 0.065 * min(t / 0.3, 1.0), 0.8)
    assert joint.qd > 0.1
    joint = joint_of(LUGRE)
    run(joint, lambda t: -0.065 * min(t / 0.3, 1.0), 0.8)
    assert abs(joint.qd) < 1e-6


# --------------------------------------------------------------------- energy

def stored_energy(joint):
    p = joint.parameters
    if p.friction_model == STATIC:
        return 0.0
    if p.friction_model == GMS:
        return sum(f * f / (2.0 * k) for f, k in zip(joint._forces, p.gms_stiffness))
    return 0.5 * p.sigma0 * joint.bristle_state ** 2


@pytest.mark.parametrize("law", ALL_LAWS)
@pytest.mark.parametrize("amplitude", [0.03, 0.1])
def test_friction_never_creates_energy(law, amplitude):
    """Dissipation over a torque cycle ending at rest is at least the energy left in the bristles.

    The friction work is measured two ways: from the input, sum tau_k (q_k+1 - q_k) minus the
    kinetic energy change (exact for a piecewise-constant torque), and as the quadrature of the
    friction_torque output times qd; both must agree, and it must be >= the stored energy.
    """
    joint = joint_of(law)
    h = 1e-4
    e0 = stored_energy(joint)
    work_in = 0.0
    friction_work = 0.0
    prev_fv = 0.0
    for k in range(int(1.5 / h)):
        t = k * h
        tau = amplitude * math.sin(2 * math.pi * 2.0 * t) if t < 1.0 else 0.0
        q_old = joint.q
        joint.tau = tau
        joint.step(h)
        work_in += tau * (joint.q - q_old)
        fv = joint.friction_torque * joint.qd
        friction_work += 0.5 * (prev_fv + fv) * h
        prev_fv = fv
    kinetic = 0.5 * joint.parameters.J * joint.qd ** 2
    dissipated = work_in - kinetic
    assert dissipated >= stored_energy(joint) - e0 - 1e-13
    assert friction_work == pytest.approx(dissipated, rel=2e-2, abs=1e-9)
    if amplitude > 0.08:
        assert dissipated > 1e-3  # sliding dissipates clearly


def test_dissipation_random_torque_sequences():
    """Random piecewise-constant torques: the friction work is never below the stored energy."""
    rng = random.Random(7)
    for law in ALL_LAWS:
        joint = joint_of(law)
        work_in = 0.0
        for _ in range(40):
            tau = rng.uniform(-0.12, 0.12)
            for _ in range(rng.randint(1, 30)):
                q_old = joint.q
                joint.tau = tau
                joint.step(1e-3)
                work_in += tau * (joint.q - q_old)
                dissipated = work_in - 0.5 * joint.parameters.J * joint.qd ** 2
                assert dissipated >= stored_energy(joint) - 1e-13


# --------------------------------------------------------------------- Karnopp

def test_karnopp_holds_exactly_below_breakaway_and_breaks_away_above():
    for tau in (0.059, -0.079, 0.0):
        joint = joint_of(STATIC, q0=0.25)
        run(joint, lambda t: tau, 0.5)
        assert joint.q == 0.25 and joint.qd == 0.0 and joint.qdd == 0.0
        assert joint.friction_torque == tau
    for tau in (0.061, -0.081):
        joint = joint_of(STATIC, q0=0.25)
        run(joint, lambda t: tau, 0.05)
        assert math.copysign(1.0, joint.qd) == math.copysign(1.0, tau)
        assert abs(joint.q - 0.25) > 1e-6


def test_karnopp_sticks_when_sliding_stops():
    joint = joint_of(STATIC)
    run(joint, lambda t: 0.1 if t < 0.1 else 0.01, 1.0)  # slide, then a torque below Fc_pos
    assert joint.qd == 0.0
    q_stop = joint.q
    assert q_stop > 0.01
    run(joint, lambda t: -0.07, 0.5)  # still below Fs_neg: stays exactly where it stopped
    assert joint.q == q_stop and joint.qd == 0.0
    run(joint, lambda t: -0.1, 0.1)  # above: moves back
    assert joint.qd < 0.0


@pytest.mark.parametrize("band, h, duration", [(0.01, 1e-5, 1e-3), (2.0, 1e-4, 0.05)])
def test_karnopp_sticks_on_entering_the_band_with_its_outputs(band, h, duration):
    """Sliding down under a holding torque, the joint sticks as it enters |v| < Dv (it never
    reports a velocity inside the band), and from then on F = tau and qdd = 0."""
    for qd0 in (2 * band, -2 * band):
        joint = joint_of(STATIC, karnopp_velocity=band, qd0=qd0)
        speeds = [abs(o[2]) for o in run(joint, lambda t: 0.0, duration, h=h)]
        stuck_at = speeds.index(0.0)
        assert 10 < stuck_at and min(speeds[:stuck_at]) >= band and max(speeds[stuck_at:]) == 0.0
        assert joint.qdd == 0.0 and joint.friction_torque == 0.0 and joint.state_by_name()["stuck"] is True


def test_karnopp_step_in_which_the_joint_sticks_gives_the_stuck_outputs():
    """The step in which the joint sticks already gives the stuck outputs."""
    joint = joint_of(STATIC, qd0=0.3)
    out = run(joint, lambda t: 0.01, 1.0, h=1e-2)
    stop = next(k for k, o in enumerate(out) if o[2] == 0.0)
    joint = joint_of(STATIC, qd0=0.3)
    run(joint, lambda t: 0.01, (stop + 1) * 1e-2, h=1e-2)  # up to the step in which it sticks
    assert joint.qd == 0.0 and joint.qdd == 0.0 and joint.friction_torque == 0.01


def test_karnopp_joint_inside_the_band_sticks_at_once():
    """A joint that starts a step inside the band under a holding torque sticks where it is,
    with no integration; at exactly the band velocity it is still sliding and sticks just after."""
    for qd0 in (5e-5, -5e-5):
        joint = joint_of(STATIC, qd0=qd0, q0=0.25)
        joint.tau = 0.03
        joint.step(1e-3)
        assert (joint.q, joint.qd, joint.n_substeps, joint.n_rejected) == (0.25, 0.0, 0, 0)
    joint = joint_of(STATIC, qd0=P0.karnopp_velocity)
    joint.tau = 0.0
    joint.step(1e-3)
    assert joint.qd == 0.0
    assert 0.0 < joint.q < P0.karnopp_velocity * 1e-7  # slid for at most a few event brackets


def test_karnopp_reversal_under_a_large_torque_does_not_stick():
    joint = joint_of(STATIC, qd0=0.5)
    out = run(joint, lambda t: -0.15, 0.1, h=1e-2)  # decelerates through 0 and goes on
    assert joint.qd < -0.1
    assert max(o[1] for o in out) > joint.q + 1e-3  # it turned around


# --------------------------------------------------------------------- GMS

def test_gms_presliding_hysteresis():
    """A triangle torque within +-0.75 Fs: position against torque is a hysteresis loop."""
    joint = joint_of(GMS)
    h, period, amp = 1e-3, 2.0, 0.045

    def tri(t):
        x = (t / period) % 1.0
        return amp * (4 * x if x < 0.25 else (2 - 4 * x if x < 0.75 else 4 * x - 4))

    out = run(joint, tri, 2 * period, h)
    cycle = [(tri(t - h), q) for (t, q, _, _) in out[int(period / h):]]  # second cycle
    # q at tau ~ 0 on the falling and the rising branch differ: memory of the direction
    falling = [q for k, (tau, q) in enumerate(cycle) if abs(tau) < 2e-4 and cycle[k - 1][0] > tau]
    rising = [q for k, (tau, q) in enumerate(cycle) if abs(tau) < 2e-4 and cycle[k - 1][0] < tau]
    assert falling and rising
    assert min(falling) - max(rising) > 5e-6
    # loop area (work of the torque over a cycle) is positive: presliding dissipates
    area = sum(0.5 * (cycle[k][0] + cycle[k - 1][0]) * (cycle[k][1] - cycle[k - 1][1]) for k in range(1, len(cycle)))
    assert area > 1e-8
    # but it stays in presliding: displacements of the order of Fs / sigma0
    assert max(abs(q) for _, q in cycle) < 5 * P0.Fs_pos / P0.sigma0
    # initial stiffness: all elements stick, slope sigma0
    joint = joint_of(GMS)
    run(joint, lambda t: 1e-3, 0.5)
    assert joint.q == pytest.approx(1e-3 / P0.sigma0, rel=1e-6)
    assert joint.bristle_state == pytest.approx(1e-3 / P0.sigma0, rel=1e-6)


def test_gms_elements_stick_on_reversal():
    joint = joint_of(GMS, qd0=0.3)
    run(joint, lambda t: 0.03, 0.3)
    assert all(joint._slipping)
    run(joint, lambda t: -0.2, 0.1)
    assert joint.qd < 0 and all(joint._slipping)
    assert joint.friction_torque == pytest.approx(-g_ref(joint.qd) + P0.sigma2 * joint.qd, rel=1e-3)


# --------------------------------------------------------------------- local TS

def test_ts_default_rules_are_the_papers():
    p = P0
    n = p.ts_n_rules
    assert p.ts_rule_velocity[:n] == [-1.0, -0.2, -0.002, 0.0, 0.002, 0.2, 1.0]
    for v, alpha in zip(p.ts_rule_velocity[:n], p.ts_rule_alpha[:n]):
        assert alpha == pytest.approx(-p.sigma0 * abs(v) / g_ref(v), rel=1e-12)
    assert p.ts_rule_alpha[3] == 0.0
    # paper's identified levels (Appendix A): about 0.02, 0.08, 0.06, 0.015 N.m at -0.2, -0.002, 0.002, 0.2
    for v, level in ((-0.2, 0.02), (-0.002, 0.08), (0.002, 0.06), (0.2, 0.015)):
        i = p.ts_rule_velocity.index(v)
        assert -p.sigma0 * abs(v) / p.ts_rule_alpha[i] == pytest.approx(level, rel=0.01)


def test_ts_memberships_interpolate():
    p = P0
    vel, n = p.ts_rule_velocity, p.ts_n_rules
    for v in (-3.0, -1.0, -0.5, -0.002, -0.001, 0.0, 0.0015, 0.1, 0.9, 2.0):
        mu = ts_memberships(v, vel, n)
        assert sum(mu) == pytest.approx(1.0) and min(mu) >= 0.0
        assert sum(1 for m in mu if m > 0) <= 2
        alpha = sum(m * a for m, a in zip(mu, p.ts_rule_alpha))
        assert ts_alpha(v, vel, p.ts_rule_alpha, n)[0] == pytest.approx(alpha, rel=1e-12, abs=1e-12)
    assert ts_memberships(-1.0, vel, n)[0] == 1.0 and ts_memberships(0.2, vel, n)[5] == 1.0


@pytest.mark.parametrize("tau", [0.025, 0.04, 0.07, -0.03, -0.045, -0.09])
def test_ts_steady_sliding_friction(tau):
    joint = joint_of(LOCAL_TS, qd0=math.copysign(0.5, tau))
    run(joint, lambda t: tau, 1.0)
    v = joint.qd
    alpha = ts_alpha(v, P0.ts_rule_velocity, P0.ts_rule_alpha, P0.ts_n_rules)[0]
    expected = P0.sigma0 * (-v / alpha) + P0.sigma2 * v
    assert joint.friction_torque == pytest.approx(expected, rel=1e-7)
    assert joint.friction_torque == pytest.approx(tau, rel=1e-7)


def test_ts_matches_the_stribeck_level_at_rule_velocities():
    for v in (-1.0, -0.2, 0.2, 1.0):
        joint = joint_of(LOCAL_TS, qd0=v)
        tau = math.copysign(g_ref(v), v) + P0.sigma2 * v
        run(joint, lambda t: tau, 0.5)
        assert joint.qd == pytest.approx(v, rel=1e-6)


# --------------------------------------------------------------------- encoder, steps, state

def test_encoder_quantization():
    res = 1e-3
    joint = joint_of(LUGRE, encoder_resolution=res)
    seen = set()
    for k in range(2000):
        joint.tau = 0.08 * math.sin(2 * math.pi * k * 1e-3)
        joint.step(1e-3)
        assert abs(joint.q_measured - joint.q) <= res / 2 * (1 + 1e-9)
        ticks = joint.q_measured / res
        assert ticks == pytest.approx(round(ticks), abs=1e-9)
        seen.add(round(ticks))
    assert len(seen) > 20
    ideal = joint_of(LUGRE)
    run(ideal, lambda t: 0.08, 0.1)
    assert ideal.q_measured == ideal.q


@pytest.mark.parametrize("law", ALL_LAWS)
def test_variable_steps_give_consistent_results(law):
    """Torque constant on 20 ms segments; random step sizes inside them match 1 ms steps."""
    rng = random.Random(law)
    torques = [rng.uniform(-0.1, 0.1) for _ in range(40)]
    ref = joint_of(law)
    var = joint_of(law)
    for tau in torques:
        ref.tau = var.tau = tau
        for _ in range(20):
            ref.step(1e-3)
        left = 0.02
        while left > 1e-12:
            h = min(left, rng.choice((1e-5, 3e-4, 1e-3, 7e-3, 0.02)))
            var.step(h)
            left -= h
        assert var.q == pytest.approx(ref.q, abs=1e-6)
        assert var.qd == pytest.approx(ref.qd, abs=1e-4)


@pytest.mark.parametrize("law", ALL_LAWS)
def test_state_round_trip_is_bit_exact(law):
    joint = joint_of(law)
    torque = lambda t: 0.09 * math.sin(2 * math.pi * 1.5 * t) + 0.02  # noqa: E731
    run(joint, torque, 0.6)
    saved = json.loads(json.dumps(joint.get_state()))
    continued = run(joint, torque, 0.4, t0=0.6)
    other = joint_of(law)
    other.set_state(saved)
    replayed = run(other, torque, 0.4, t0=0.6)
    assert replayed == continued
    assert other.get_state() == joint.get_state()


def test_set_state_rejects_foreign_states():
    lugre, gms = joint_of(LUGRE), joint_of(GMS)
    with pytest.raises(ValueError):
        lugre.set_state(gms.get_state())
    with pytest.raises(ValueError):
        lugre.set_state((1, 2, 3))


def test_outputs_at_reset_and_step_validation():
    joint = joint_of(LUGRE, q0=0.1, qd0=0.2, z0=1e-5)
    joint.tau = 0.0
    joint.reset()
    assert (joint.q, joint.qd, joint.bristle_state) == (0.1, 0.2, 1e-5)
    zd = 0.2 - P0.sigma0 * 0.2 * 1e-5 / g_ref(0.2)
    F = P0.sigma0 * 1e-5 + P0.sigma1 * zd + P0.sigma2 * 0.2
    assert joint.friction_torque == pytest.approx(F, rel=1e-12)
    assert joint.qdd == pytest.approx(-F / P0.J, rel=1e-12)
    for h in (0.0, -1e-3, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            joint.step(h)
    for tau in (float("nan"), float("inf")):
        joint.tau = tau
        with pytest.raises(ValueError):
            joint.step(1e-3)


def test_load_torque_adds_to_the_motor_torque():
    a, b = joint_of(LUGRE), joint_of(LUGRE)
    a.tau = 0.09
    b.tau, b.tau_load = 0.12, -0.03
    for _ in range(100):
        a.step(1e-3)
        b.step(1e-3)
    assert a.q == pytest.approx(b.q, rel=1e-12) and a.friction_torque == pytest.approx(b.friction_torque, rel=1e-9)


# --------------------------------------------------------------------- validate

@pytest.mark.parametrize("changes, name", [
    ({"J": -1.0}, "J"),
    ({"J": 0.0}, "J"),
    ({"sigma0": 0.0}, "sigma0"),
    ({"sigma1": -0.1}, "sigma1"),
    ({"Fc_neg": -0.01}, "Fc_neg"),
    ({"Fs_pos": 0.01}, "Fs_pos"),
    ({"Fs_neg": 0.019}, "Fs_neg"),
    ({"vs": 0.0}, "vs"),
    ({"vs": float("nan")}, "vs"),
    ({"sigma2": float("inf")}, "sigma2"),
    ({"friction_model": 6}, "friction_model"),
    ({"friction_model": 0}, "friction_model"),
    ({"friction_model": 3.0}, "friction_model"),
    ({"stribeck_exponent": 0.0}, "stribeck_exponent"),
    ({"karnopp_velocity": 0.0}, "karnopp_velocity"),
    ({"encoder_resolution": -1e-3}, "encoder_resolution"),
    ({"ts_n_rules": 1}, "ts_n_rules"),
    ({"ts_n_rules": 16}, "ts_n_rules"),
    ({"gms_n_elements": 0}, "gms_n_elements"),
    ({"gms_n_elements": 9}, "gms_n_elements"),
    ({"gms_attraction": 0.0}, "gms_attraction"),
    ({"rel_tol": 0.5}, "rel_tol"),
    ({"abs_tol_q": 0.0}, "abs_tol_q"),
    ({"friction_model": LUGRE, "Fc_pos": 0.0}, "Fc_pos"),
])
def test_validate_rejects(changes, name):
    p = JointParameters(**changes)
    with pytest.raises(ValueError, match=rf"^{name}\b.* is out of range"):
        p.validate()
    with pytest.raises(ValueError):
        FrictionJoint(p)


def test_validate_rejects_bad_lists():
    p = JointParameters()
    p.ts_rule_velocity[2] = p.ts_rule_velocity[1]
    with pytest.raises(ValueError, match=r"ts_rule_velocity\[3\] = -0.2 is out of range: .*strictly increasing"):
        p.validate()
    p = JointParameters()
    p.ts_rule_alpha[0] = 5.0
    with pytest.raises(ValueError, match=r"ts_rule_alpha\[1\]"):
        p.validate()
    p = JointParameters()
    p.gms_fraction[0] = 0.5
    with pytest.raises(ValueError, match=r"gms_fraction .*sum to 1"):
        p.validate()
    p = JointParameters()
    p.gms_stiffness[1] = -1.0
    with pytest.raises(ValueError, match=r"gms_stiffness\[2\]"):
        p.validate()
    p = JointParameters()
    p.ts_rule_velocity = [0.0] * 3
    with pytest.raises(ValueError, match=r"ts_rule_velocity"):
        p.validate()


def test_validate_message_names_value_and_range():
    with pytest.raises(ValueError) as info:
        JointParameters(J=-1).validate()
    assert str(info.value) == "J = -1 is out of range: the joint inertia must be > 0 kg.m2"


def test_parameter_metadata_for_the_fmu():
    from dataclasses import fields
    for f in fields(JointParameters):
        assert f.metadata["unit"] and f.metadata["description"]
        default = getattr(P0, f.name)
        if isinstance(default, list):
            assert len(default) == f.metadata["size"]
            assert all(isinstance(x, float) for x in default)
        else:
            assert f.type is type(default), f.name  # Real fields have float defaults, Integer int
    for law in ALL_LAWS:
        joint_of(law)  # defaults are valid for every law
