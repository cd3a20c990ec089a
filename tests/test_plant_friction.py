"""The friction laws of plant/friction.py as functions: levels, rates, Jacobians, GMS margins.

Every expected value is written again here from the laws' definitions (docs/method.md#plant);
every analytic Jacobian is checked against central finite differences, on both sides of v = 0.
"""
import math

import pytest

from servo_cosim.plant import DAHL, FRICTION_LAWS, GMS, LOCAL_TS, LUGRE, JointParameters
from servo_cosim.plant import friction

P = JointParameters()
VELOCITIES = [-1.3, -0.2, -P.vs, -0.013, -1e-3, 0.0, 1e-3, 0.013, P.vs, 0.05, 0.2, 1.3]


def g_ref(v, side=None):
    """Stribeck level of the default plant; ``side`` (+1 / -1) forces one side's levels."""
    positive = v >= 0 if side is None else side > 0
    fc, fs = (P.Fc_pos, P.Fs_pos) if positive else (P.Fc_neg, P.Fs_neg)
    return fc + (fs - fc) * math.exp(-abs(v / P.vs) ** P.stribeck_exponent)


def central_difference(f, x, dx):
    return (f(x + dx) - f(x - dx)) / (2.0 * dx)


def dv_of(v):
    """A finite-difference step that stays on the side of v (the laws have a kink at v = 0)."""
    return 1e-7 if v == 0.0 else 1e-4 * abs(v)


# --------------------------------------------------------------------- Stribeck levels

@pytest.mark.parametrize("v", VELOCITIES)
def test_stribeck_level_of_each_side(v):
    args = (P.Fc_pos, P.Fs_pos, P.Fc_neg, P.Fs_neg, P.vs, P.stribeck_exponent)
    assert friction.stribeck_level(v, *args) == pytest.approx(g_ref(v), rel=1e-14)
    assert friction.stribeck_level_of(v, P) == pytest.approx(g_ref(v), rel=1e-14)
    level, slope = friction.stribeck_level_and_slope(v, *args)
    assert level == pytest.approx(g_ref(v), rel=1e-14)
    if v != 0.0:
        assert slope == pytest.approx(central_difference(g_ref, v, dv_of(v)), rel=1e-6)
    else:
        assert slope == 0.0  # right-hand slope at v = 0, zero for delta = 2


def test_stribeck_levels_at_landmarks():
    """Fs at rest, the negative side's own levels, Fc far out; another exponent too."""
    args = (0.015, 0.06, 0.02, 0.08, 0.02, 2.0)
    assert friction.stribeck_level(0.0, *args) == 0.06
    assert friction.stribeck_level(-1e-12, *args) == pytest.approx(0.08, rel=1e-12)
    assert friction.stribeck_level(-0.02, *args) == pytest.approx(0.02 + 0.06 / math.e, rel=1e-14)
    assert friction.stribeck_level(0.02, *args) == pytest.approx(0.015 + 0.045 / math.e, rel=1e-14)
    assert friction.stribeck_level(-5.0, *args) == pytest.approx(0.02, rel=1e-14)
    odd = (0.015, 0.06, 0.02, 0.08, 0.02, 1.5)
    for v in (-0.04, 0.04):
        fc, fs = (0.015, 0.06) if v > 0 else (0.02, 0.08)
        expected = fc + (fs - fc) * math.exp(-abs(v / 0.02) ** 1.5)
        assert friction.stribeck_level(v, *odd) == pytest.approx(expected, rel=1e-14)
        level, slope = friction.stribeck_level_and_slope(v, *odd)
        assert level == pytest.approx(expected, rel=1e-14)
        assert slope == pytest.approx(central_difference(lambda x: friction.stribeck_level(x, *odd), v, 1e-6),
                                      rel=1e-6)


@pytest.mark.parametrize("side", [1, -1])
@pytest.mark.parametrize("v", VELOCITIES)
def test_stribeck_level_on_a_given_side(v, side):
    """The side's levels whatever the sign of v (a stage may overshoot v = 0), and dg/dv."""
    level, slope = friction.stribeck_level_and_slope_on_side(v, side, P)
    assert level == pytest.approx(g_ref(v, side), rel=1e-14)
    if v != 0.0:
        assert slope == pytest.approx(central_difference(lambda x: g_ref(x, side), v, dv_of(v)), rel=1e-6)
    else:
        assert slope == 0.0


# --------------------------------------------------------------------- static law

def test_breakaway_holds_up_to_the_level_of_the_side_pushed_to():
    for tau, holds in ((0.0, True), (P.Fs_pos, True), (P.Fs_pos * (1 + 1e-12), False), (0.07, False),
                       (-0.07, True), (-P.Fs_neg, True), (-P.Fs_neg * (1 + 1e-12), False)):
        assert friction.breakaway_holds(tau, P) is holds, tau


def test_static_friction_stuck_sliding_and_at_break_away():
    assert friction.static_friction(0.0, True, 1, 0.037, P) == 0.037
    assert friction.static_friction(0.3, True, -1, -0.05, P) == -0.05
    for v in (-0.3, -0.01, 0.01, 0.3):
        for direction in (1, -1):  # the sign of v decides while moving
            expected = math.copysign(g_ref(v), v) + P.sigma2 * v
            assert friction.static_friction(v, False, direction, 0.5, P) == pytest.approx(expected, rel=1e-14)
    assert friction.static_friction(0.0, False, 1, 0.0, P) == P.Fs_pos
    assert friction.static_friction(0.0, False, -1, 0.0, P) == -P.Fs_neg


@pytest.mark.parametrize("direction", [1.0, -1.0])
@pytest.mark.parametrize("v", VELOCITIES)
def test_static_sliding_rates_and_jacobian(v, direction):
    tau = 0.07

    def acceleration(x):
        return (tau - direction * g_ref(x, direction) - P.sigma2 * x) / P.J

    vd, dvd = friction.static_sliding_rates(v, direction, tau, P)
    assert vd == pytest.approx(acceleration(v), rel=1e-12)
    assert dvd == pytest.approx(central_difference(acceleration, v, dv_of(v)), rel=1e-6)


# --------------------------------------------------------------------- bristle laws

def lugre_reference(v, z, tau):
    g = g_ref(v)
    zd = v - P.sigma0 * abs(v) * z / g
    F = P.sigma0 * z + P.sigma1 * zd + P.sigma2 * v
    return (tau - F) / P.J, zd, F


def dahl_reference(v, z, tau):
    fc = P.Fc_pos if v >= 0 else P.Fc_neg
    zd = v - P.sigma0 * abs(v) * z / fc
    F = P.sigma0 * z + P.sigma2 * v
    return (tau - F) / P.J, zd, F


def ts_reference(v, z, tau):
    vel, alphas, n = P.ts_rule_velocity[:P.ts_n_rules], P.ts_rule_alpha[:P.ts_n_rules], P.ts_n_rules
    if v <= vel[0]:
        alpha = alphas[0]
    elif v >= vel[-1]:
        alpha = alphas[-1]
    else:
        i = max(k for k in range(n) if vel[k] <= v)
        w = (v - vel[i]) / (vel[i + 1] - vel[i])
        alpha = (1 - w) * alphas[i] + w * alphas[i + 1]
    zd = alpha * z + v
    F = P.sigma0 * z + P.sigma2 * v
    return (tau - F) / P.J, zd, F


BRISTLE = [(LUGRE, friction.lugre_rates, lugre_reference),
           (DAHL, friction.dahl_rates, dahl_reference),
           (LOCAL_TS, friction.local_ts_rates, ts_reference)]
TS_INNER = [-0.5, -0.1, -0.0015, -5e-4, 5e-4, 0.0015, 0.1, 0.5]  # between the TS rule velocities


@pytest.mark.parametrize("law, rates, reference", BRISTLE)
@pytest.mark.parametrize("v", [v for v in VELOCITIES if v != 0.0] + TS_INNER)
@pytest.mark.parametrize("z", [-7e-5, 2e-5, 9e-5])
def test_bristle_rates_and_jacobian(law, rates, reference, v, z):
    tau = 0.04
    assert FRICTION_LAWS[law].rates is rates  # the joint runs these
    vd, zd, dvd_dv, dvd_dz, dzd_dv, dzd_dz, F = rates(v, z, tau, P)
    want_vd, want_zd, want_F = reference(v, z, tau)
    assert (vd, zd, F) == pytest.approx((want_vd, want_zd, want_F), rel=1e-12, abs=1e-18)
    dv, dz = dv_of(v), 1e-4 * abs(z)
    # the TS law bends at its rule velocities: there its Jacobian is the right-hand one
    at_kink = law == LOCAL_TS and v in P.ts_rule_velocity[:P.ts_n_rules]
    for got, component, wrt in ((dvd_dv, 0, "v"), (dvd_dz, 0, "z"), (dzd_dv, 1, "v"), (dzd_dz, 1, "z")):
        if wrt == "v":
            fd = central_difference(lambda x: reference(x, z, tau)[component], v + dv if at_kink else v, dv)
        else:
            fd = central_difference(lambda x: reference(v, x, tau)[component], z, dz)
        assert got == pytest.approx(fd, rel=1e-6, abs=1e-9 * max(1.0, abs(fd))), (component, wrt)


@pytest.mark.parametrize("law, rates, reference", BRISTLE)
def test_bristle_rates_at_rest(law, rates, reference):
    """At v = 0 the rates use the right-hand side (v >= 0) of the laws."""
    z = 3e-5
    vd, zd, dvd_dv, dvd_dz, dzd_dv, dzd_dz, F = rates(0.0, z, 0.01, P)
    assert (vd, zd, F) == pytest.approx(reference(0.0, z, 0.01), rel=1e-12, abs=1e-18)
    assert dzd_dz == 0.0  # no bristle relaxation at rest (alpha = 0 at the rule v = 0)
    right = central_difference(lambda x: reference(x, z, 0.01)[1], 5e-8, 5e-8)
    assert dzd_dv == pytest.approx(right, rel=1e-6)


def test_ts_alpha_slopes_and_ends():
    vel, alphas, n = P.ts_rule_velocity, P.ts_rule_alpha, P.ts_n_rules
    for v in TS_INNER:
        alpha, slope = friction.ts_alpha(v, vel, alphas, n)
        assert alpha == pytest.approx(ts_reference(v, 1.0, 0.0)[1] - v, rel=1e-12)  # z' - v at z = 1
        fd = central_difference(lambda x: friction.ts_alpha(x, vel, alphas, n)[0], v, 1e-9)
        assert slope == pytest.approx(fd, rel=1e-6)
    # at an inner rule velocity: that rule's alpha, the slope of the interval above
    i = 4
    alpha, slope = friction.ts_alpha(vel[i], vel, alphas, n)
    assert alpha == alphas[i]
    assert slope == pytest.approx((alphas[i + 1] - alphas[i]) / (vel[i + 1] - vel[i]), rel=1e-12)
    # at and beyond the outer rules: constant, zero slope
    for v in (vel[0], vel[0] - 1.0, vel[n - 1], vel[n - 1] + 1.0):
        alpha, slope = friction.ts_alpha(v, vel, alphas, n)
        assert (alpha, slope) == (alphas[0] if v < 0 else alphas[n - 1], 0.0)
    assert friction.ts_memberships(vel[0], vel, n) == [1.0] + [0.0] * (n - 1)
    assert friction.ts_memberships(vel[n - 1], vel, n) == [0.0] * (n - 1) + [1.0]


# --------------------------------------------------------------------- GMS

def gms_reference(v, forces, slipping, direction):
    g = g_ref(v)
    return [P.gms_attraction * (direction * a - f / g) if s else k * v
            for f, s, a, k in zip(forces, slipping, P.gms_fraction, P.gms_stiffness)]


@pytest.mark.parametrize("direction", [1.0, -1.0, 0.0])
@pytest.mark.parametrize("v", [-0.3, -0.01, 0.004, 0.05])
def test_gms_element_rates_and_jacobian(v, direction):
    p = JointParameters(friction_model=GMS)
    n = p.gms_n_elements
    forces = [0.004, -0.01, 0.02, -0.003]
    slipping = [True, False, True, False]
    rates, d_dv, d_dF = friction.gms_element_rates(v, forces, slipping, p, direction)
    assert len(rates) == len(d_dv) == len(d_dF) == n
    assert rates == pytest.approx(gms_reference(v, forces, slipping, direction), rel=1e-12)
    for i in range(n):
        fd_v = central_difference(lambda x: gms_reference(x, forces, slipping, direction)[i], v, dv_of(v))
        assert d_dv[i] == pytest.approx(fd_v, rel=1e-6, abs=1e-12)

        def rate_of_own_force(f, i=i):
            changed = list(forces)
            changed[i] = f
            return gms_reference(v, changed, slipping, direction)[i]

        assert d_dF[i] == pytest.approx(central_difference(rate_of_own_force, forces[i], 1e-6), rel=1e-6, abs=1e-12)


def test_gms_slip_margin_in_the_direction_of_motion():
    a = 0.3
    assert friction.gms_slip_margin(0.0, 0.05, a, P) == -a * P.Fs_pos  # at rest nothing slips
    for v in (-0.05, -0.001, 0.001, 0.05):
        for force in (-0.02, 0.0, 0.015):
            expected = math.copysign(1.0, v) * force - a * g_ref(v)
            assert friction.gms_slip_margin(v, force, a, P) == pytest.approx(expected, rel=1e-14, abs=1e-18)
    # an element left at -a Fs_neg by a negative slip sticks when the motion turns positive
    assert friction.gms_slip_margin(1e-4, -a * P.Fs_neg, a, P) < 0.0
    assert friction.gms_slip_margin(-1e-4, -a * P.Fs_neg, a, P) == pytest.approx(0.0, abs=1e-6)
