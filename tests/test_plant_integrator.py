"""The Rosenbrock method of servo_cosim.plant.integrator: order, L-stability, kernel agreement, step sizes."""
import math
import random

import pytest

from servo_cosim.plant import DAHL, FRICTION_LAWS, GMS, LOCAL_TS, LUGRE, STATIC, FrictionJoint, JointParameters
from servo_cosim.plant import integrator
from servo_cosim.plant.friction import gms_element_rates, lugre_rates, static_sliding_rates

I = integrator


def tableau_standard_form():
    """The method in the standard form of Hairer & Wanner: alpha_ij, gamma_ij (gamma on the diagonal), b, b_hat.

    From the "u" form: Gamma^-1 = diag(1/gamma) - C, alpha = A Gamma, b = m Gamma,
    b_hat = (m - e) Gamma.
    """
    g = I.GAMMA
    C = [[0.0] * 4 for _ in range(4)]
    C[1][0], C[2][0], C[2][1], C[3][0], C[3][1], C[3][2] = I.C21, I.C31, I.C32, I.C41, I.C42, I.C43
    ginv = [[(1.0 / g if i == j else 0.0) - C[i][j] for j in range(4)] for i in range(4)]
    # invert the lower-triangular Gamma^-1 by forward substitution
    gam = [[0.0] * 4 for _ in range(4)]
    for j in range(4):
        for i in range(4):
            s = (1.0 if i == j else 0.0) - sum(ginv[i][k] * gam[k][j] for k in range(i))
            gam[i][j] = s / ginv[i][i]
    A = [[0.0] * 4 for _ in range(4)]
    A[1][0], A[2][0], A[2][1], A[3][0], A[3][1] = I.A21, I.A31, I.A32, I.A31, I.A32
    alpha = [[sum(A[i][k] * gam[k][j] for k in range(4)) for j in range(4)] for i in range(4)]
    m = (I.M1, I.M2, I.M3, I.M4)
    e = (I.E1, I.E2, I.E3, I.E4)
    b = [sum(m[k] * gam[k][j] for k in range(4)) for j in range(4)]
    b_hat = [sum((m[k] - e[k]) * gam[k][j] for k in range(4)) for j in range(4)]
    return alpha, gam, b, b_hat


def order_residuals(alpha, gam, b):
    """Residuals of the order conditions up to order 4 (Hairer & Wanner, Table IV.7.1), in order."""
    g = gam[0][0]
    beta = [[alpha[i][j] + (gam[i][j] if j < i else 0.0) for j in range(4)] for i in range(4)]
    a = [sum(alpha[i]) for i in range(4)]
    bp = [sum(beta[i]) for i in range(4)]
    dot = lambda x, y: sum(p * q for p, q in zip(x, y))  # noqa: E731
    mat = lambda M, x: [dot(row, x) for row in M]  # noqa: E731
    return [
        sum(b) - 1.0,
        dot(b, bp) - (0.5 - g),
        dot(b, [x * x for x in a]) - 1.0 / 3.0,
        dot(b, mat(beta, bp)) - (1.0 / 6.0 - g + g * g),
        dot(b, [x ** 3 for x in a]) - 0.25,
        dot(b, [a[i] * mat(alpha, bp)[i] for i in range(4)]) - (1.0 / 8.0 - g / 3.0),
        dot(b, mat(beta, [x * x for x in a])) - (1.0 / 12.0 - g / 3.0),
        dot(b, mat(beta, mat(beta, bp))) - (1.0 / 24.0 - g / 2.0 + 1.5 * g * g - g ** 3),
    ]


def stability_function(z, alpha, gam, b):
    """R(z) = 1 + z b^T (I - z B)^-1 1 with B = alpha + Gamma (complex z)."""
    B = [[alpha[i][j] + gam[i][j] for j in range(4)] for i in range(4)]
    x = []
    for i in range(4):  # (I - z B) x = 1, lower triangular
        x.append((1.0 + z * sum(B[i][j] * x[j] for j in range(i))) / (1.0 - z * B[i][i]))
    return 1.0 + z * sum(b[i] * x[i] for i in range(4))


def test_tableau_satisfies_the_order_conditions():
    alpha, gam, b, b_hat = tableau_standard_form()
    assert all(gam[i][i] == pytest.approx(I.GAMMA, abs=1e-15) for i in range(4))
    # the structure: stages 3 and 4 evaluate f at the same point; b_3 = 0, b_hat_4 = 0
    assert alpha[3] == pytest.approx(alpha[2], abs=1e-15)
    assert b[2] == pytest.approx(0.0, abs=1e-14) and b_hat[3] == pytest.approx(0.0, abs=1e-14)
    assert max(map(abs, order_residuals(alpha, gam, b))) < 1e-14  # order 4
    hat = order_residuals(alpha, gam, b_hat)
    assert max(map(abs, hat[:4])) < 1e-14  # embedded: order 3 ...
    assert max(map(abs, hat[4:])) > 1e-3  # ... and not 4, or the estimate would be blind
    # gamma is the root of the 4-stage L-stability polynomial
    g = I.GAMMA
    assert abs(24 * g ** 4 - 96 * g ** 3 + 72 * g ** 2 - 16 * g + 1) < 1e-14


def test_stability_function_is_l_stable():
    alpha, gam, b, b_hat = tableau_standard_form()
    assert abs(stability_function(-1e12, alpha, gam, b)) < 1e-9  # R(inf) = 0
    assert stability_function(-1e12, alpha, gam, b_hat) == pytest.approx(-0.5525, abs=1e-3)
    for k in range(-300, 601):  # A-stability: |R(iy)| <= 1 on the imaginary axis
        y = 10.0 ** (k / 100.0)
        assert abs(stability_function(1j * y, alpha, gam, b)) <= 1.0 + 1e-13
    z = -0.01  # consistency with exp(z) to order 4
    assert stability_function(z, alpha, gam, b) == pytest.approx(math.exp(z), abs=1e-11)


def test_q_weights_integrate_the_quadrature():
    assert I.P_WEIGHTS[0] == pytest.approx(1.0, abs=1e-15)  # constant v: q += h v exactly
    assert I.Q_WEIGHTS[0] == pytest.approx(0.0, abs=1e-15)  # ... and no error estimated
    # what the inlined LuGre kernel leaves out: b_hat_4 = 0 (the embedded solution uses
    # three stages, so its weights differ from the increment's in the first three only),
    # and with it P_3 = 0 and P_4 = Q_4
    assert I.E4 == I.M4
    assert I.M_HAT == (I.M1 - I.E1, I.M2 - I.E2, I.M3 - I.E3)
    assert I.P_WEIGHTS[3] == pytest.approx(0.0, abs=1e-15)
    assert I.P_WEIGHTS[4] == pytest.approx(I.Q_WEIGHTS[4], rel=1e-15)


def van_der_pol(mu=1.0):
    """Van der Pol as an arrowhead system: x' = v, v' = mu (1 - x^2) v - x."""
    def rhs(v, xs):
        x = xs[0]
        return (mu * (1.0 - x * x) * v - x, [v], mu * (1.0 - x * x), [-2.0 * mu * x * v - 1.0], [1.0], [0.0])
    return rhs


def integrate_fixed(rhs, n, T=1.0):
    v, xs, q = 0.0, [2.0], 0.0
    worst_estimate = 0.0
    for _ in range(n):
        v, xs, q, ev, ex, eq = integrator._arrow_ros4(v, xs, q, T / n, rhs)
        worst_estimate = max(worst_estimate, abs(ev), abs(ex[0]), abs(eq))
    return v, xs[0], q, worst_estimate


def test_rosenbrock_is_fourth_order_with_third_order_embedded_estimate():
    rhs = van_der_pol()
    # Reference: the method itself at a very small step.
    v_ref, x_ref, q_ref, _ = integrate_fixed(rhs, 20000)
    errors, estimates = [], []
    for n in (40, 80, 160):
        v, x, q, est = integrate_fixed(rhs, n)
        errors.append(max(abs(v - v_ref), abs(x - x_ref), abs(q - q_ref)))
        estimates.append(est)
    for coarse, fine in zip(errors, errors[1:]):
        assert 3.8 < math.log2(coarse / fine) < 4.4  # global order 4 (q included)
    for coarse, fine in zip(estimates, estimates[1:]):
        assert 3.6 < math.log2(coarse / fine) < 4.3  # local error of the order-3 solution: h^4


def test_rosenbrock_is_l_stable():
    # y' = lambda y with h lambda = -1e8: the solution after one step must be ~0 (R(inf) = 0).
    lam = -1e8

    def rhs(v, xs):
        return lam * v, [], lam, [], [], []
    v1 = integrator._arrow_ros4(1.0, [], 0.0, 1.0, rhs)[0]
    assert abs(v1) < 1e-6
    # and a stiff oscillator is damped, not amplified, for any step
    for h in (1e-3, 1.0, 1e3):
        def osc(v, xs):
            return -1e6 * xs[0] - 10.0 * v, [v], -10.0, [-1e6], [1.0], [0.0]
        v, xs, _ = integrator._arrow_ros4(1.0, [0.0], 0.0, h, osc)[:3]
        energy = 0.5 * v * v + 0.5e6 * xs[0] ** 2
        assert energy <= 0.5 * (1 + 1e-12)


def test_inlined_lugre_kernel_matches_the_readable_kernel():
    p = JointParameters()
    c = integrator.bristle_constants(p)
    rng = random.Random(1)
    for _ in range(200):
        v = rng.uniform(-0.6, 0.6) * rng.choice((1.0, 1e-3, 1e-6))
        z = rng.uniform(-1.0, 1.0) * p.Fs_neg / p.sigma0
        tau = rng.uniform(-0.12, 0.12)
        h = rng.choice((1e-5, 1e-4, 1e-3, 1e-2))
        fast = integrator.lugre_advance(0.0, v, z, 1e-4, h, tau, c)
        slow = integrator.bristle_advance(0.0, v, z, 1e-4, h, tau, lugre_rates, p)
        assert fast[4:6] == slow[4:6]  # same sub-steps accepted and rejected
        assert fast[0] == pytest.approx(slow[0], rel=1e-9, abs=1e-15)
        assert fast[1] == pytest.approx(slow[1], rel=1e-9, abs=1e-13)
        assert fast[2] == pytest.approx(slow[2], rel=1e-9, abs=1e-15)
        assert fast[3] == pytest.approx(slow[3], rel=1e-4)  # next sub-step (err is a difference: rounding)
        assert fast[6] == pytest.approx(slow[6], rel=1e-9, abs=1e-12)  # F at the end
        assert fast[7] == pytest.approx(slow[7], rel=1e-9, abs=1e-9)  # qdd at the end


def test_stribeck_term_carried_between_steps_changes_no_bit():
    """The end-of-step Stribeck term is reused only for the same velocity, and gives the same bits."""
    p = JointParameters(stribeck_exponent=1.7)
    c = integrator.bristle_constants(p)
    rng = random.Random(3)
    carried = (0.0, 0.01, 1e-5, 1e-4, None)
    for k in range(300):
        tau = rng.uniform(-0.09, 0.09)
        q, v, z, h_sub, start = carried
        with_start = integrator.lugre_advance(q, v, z, h_sub, 1e-3, tau, c, start)
        fresh = integrator.lugre_advance(q, v, z, h_sub, 1e-3, tau, c)
        assert with_start == fresh
        # a start from another velocity must be ignored, not used
        assert integrator.lugre_advance(q, v, z, h_sub, 1e-3, tau, c, (v + 0.1, 5.0, -7.0)) == fresh
        carried = with_start[:4] + (with_start[8],)


def test_a_carried_stribeck_term_is_really_used_for_the_same_velocity():
    """A start for this velocity replaces the kernel's own Stribeck evaluation (a wrong one shows)."""
    p = JointParameters()
    c = integrator.bristle_constants(p)
    v, z = 0.01, 2e-5
    fresh = integrator.lugre_advance(0.0, v, z, 1e-4, 1e-3, 0.03, c)
    wrong = integrator.lugre_advance(0.0, v, z, 1e-4, 1e-3, 0.03, c, (v, 0.0, 0.0))
    assert wrong[:8] != fresh[:8]


def test_q_weights_from_the_tableau_match_exact_arithmetic():
    """_q_weights against the same recursion in exact rational arithmetic."""
    from fractions import Fraction as F
    g = F(I.GAMMA)
    stage_v = ((1, 0, 0, 0, 0), (1, F(I.A21), 0, 0, 0), (1, F(I.A31), F(I.A32), 0, 0), (1, F(I.A31), F(I.A32), 0, 0))
    c = ((), (F(I.C21),), (F(I.C31), F(I.C32)), (F(I.C41), F(I.C42), F(I.C43)))
    u = []
    for i in range(4):
        u.append([g * (stage_v[i][k] + (1 if k == i + 1 else 0) + sum(c[i][j] * u[j][k] for j in range(i)))
                  for k in range(5)])
    for m, got in (((I.M1, I.M2, I.M3, I.M4), I._q_weights((I.M1, I.M2, I.M3, I.M4))),
                   ((I.E1, I.E2, I.E3, I.E4), I._q_weights((I.E1, I.E2, I.E3, I.E4)))):
        exact = [float(sum(F(m[i]) * u[i][k] for i in range(4))) for k in range(5)]
        assert got == pytest.approx(exact, rel=1e-14, abs=1e-15)
    assert I.P_WEIGHTS == I._q_weights((I.M1, I.M2, I.M3, I.M4))
    assert I.Q_WEIGHTS == I._q_weights((I.E1, I.E2, I.E3, I.E4))


def test_a_step_from_rest_takes_the_right_sides_jacobian():
    """At v = 0 exactly the kernel takes the levels of v >= 0, as lugre_rates does."""
    for p, scale in ((JointParameters(), 1.0),  # and a plant whose Stribeck term at rest is 1 N.m
                     (JointParameters(Fc_pos=0.5, Fs_pos=1.5, Fc_neg=0.75, Fs_neg=1.75), 20.0)):
        c = integrator.bristle_constants(p)
        for tau in (0.03 * scale, -0.03 * scale, 0.07 * scale):
            fast = integrator.lugre_advance(0.0, 0.0, 1e-5, 1e-4, 1e-3, tau, c)
            slow = integrator.bristle_advance(0.0, 0.0, 1e-5, 1e-4, 1e-3, tau, lugre_rates, p)
            assert fast[4:6] == slow[4:6]
            for i in (0, 1, 2):
                assert fast[i] == pytest.approx(slow[i], rel=1e-12, abs=1e-18)


def test_too_many_sub_steps_raise_a_clear_error(monkeypatch):
    monkeypatch.setattr(integrator, "MAX_SUBSTEPS", 3)
    p = JointParameters()
    with pytest.raises(FloatingPointError, match=r"more than 3 internal sub-steps in one communication step of 0\.01 s"):
        integrator.lugre_advance(0.0, 0.0, 0.0, 1e-5, 1e-2, 0.05, integrator.bristle_constants(p))
    with pytest.raises(FloatingPointError, match=r"more than 3 internal sub-steps in one communication step of 0\.01 s "
                                                 r"\(v = \d.*use a smaller step or stabilize the controller"):
        integrator.bristle_advance(0.0, 0.0, 0.0, 1e-5, 1e-2, 0.05, lugre_rates, p)


def test_bristle_kernels_allow_exactly_max_substeps(monkeypatch):
    p = JointParameters()
    c = integrator.bristle_constants(p)
    needed = integrator.lugre_advance(0.0, 0.0, 0.0, 1e-5, 1e-2, 0.05, c)[4]
    assert needed == integrator.bristle_advance(0.0, 0.0, 0.0, 1e-5, 1e-2, 0.05, lugre_rates, p)[4] > 5
    monkeypatch.setattr(integrator, "MAX_SUBSTEPS", needed)
    assert integrator.lugre_advance(0.0, 0.0, 0.0, 1e-5, 1e-2, 0.05, c)[4] == needed
    assert integrator.bristle_advance(0.0, 0.0, 0.0, 1e-5, 1e-2, 0.05, lugre_rates, p)[4] == needed


class Tolerances:
    """Just the tolerances a kernel reads from JointParameters (scaled by TOLERANCE_SCALE)."""
    def __init__(self, rel_tol, abs_tol_q, abs_tol_qd):
        self.rel_tol, self.abs_tol_q, self.abs_tol_qd = rel_tol, abs_tol_q, abs_tol_qd


def jump_rates(v, z, tau_app, p):
    """A right-hand side that jumps by 1e250 just above v = 0: no sub-step is ever accurate."""
    fv = 1.0 if v <= 0.0 else 1e250
    return fv, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


def counting_rates(rates):
    def counted(*args):
        counted.calls += 1
        return rates(*args)
    counted.calls = 0
    return counted


# 4.9999999999999995e-14 * FAC_MIN is H_MIN exactly: a sub-step of H_MIN is still tried, the
# one after it (2e-15 s) is not: 2 tries of 2 stage evaluations, one evaluation of the state.
BELOW_FLOOR_START = 4.9999999999999995e-14
assert BELOW_FLOOR_START * integrator.FAC_MIN == integrator.H_MIN


def test_bristle_kernel_gives_up_below_the_smallest_sub_step():
    p = Tolerances(1e-6, 1e-11, 1e-9)
    with pytest.raises(FloatingPointError, match=r"sub-step fell below 1e-14 s at v = 0\.0, z = 0\.0"):
        integrator.bristle_advance(0.0, 0.0, 0.0, 1e-3, 1e-2, 0.0, jump_rates, p)
    rates = counting_rates(jump_rates)
    with pytest.raises(FloatingPointError, match="fell below"):
        integrator.bristle_advance(0.0, 0.0, 0.0, BELOW_FLOOR_START, 1e-2, 0.0, rates, p)
    assert rates.calls == 1 + 2 * 2


def test_hybrid_kernel_gives_up_below_the_smallest_sub_step():
    def jump(v, xs):
        return jump_rates(v, 0.0, 0.0, None)[0], [], 0.0, [], [], []
    rhs = counting(jump)
    with pytest.raises(FloatingPointError, match=r"sub-step fell below 1e-14 s at v = 0\.0"):
        integrator._hybrid_advance(0.0, [], 0.0, BELOW_FLOOR_START, 1e-2, rhs, never_switched, (1e-6, 1e-9, 1e-9, 1.0))
    assert rhs.calls == 1 + 2 * 2


def test_bristle_kernel_stops_on_a_step_that_is_not_finite():
    def overflowing(v, z, tau_app, p):
        return math.inf, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    with pytest.raises(FloatingPointError, match=r"bristle step is not finite at v = 0\.5, z = 1e-05, tau = 0\.03"):
        integrator.bristle_advance(0.0, 0.5, 1e-5, 1e-3, 1e-2, 0.03, overflowing, Tolerances(1e-6, 1e-11, 1e-9))


def test_bristle_sub_step_with_error_at_the_tolerance_is_accepted():
    """The error norm is accepted when <= 1: a q error of exactly the q tolerance passes."""
    def decay(v, z, tau_app, p):
        return -v * v, 0.0, -2.0 * v, 0.0, 0.0, 0.0, 0.0
    # the q error estimate of one sub-step of 0.1 s from v = 1 (z stays 0, the v error is let through)
    ros = integrator._arrow_ros4(1.0, [], 0.0, 0.1, lambda v, xs: (-v * v, [], -2.0 * v, [], [], []))
    eq = abs(ros[5])
    atol_q = eq / integrator.TOLERANCE_SCALE
    while integrator.TOLERANCE_SCALE * atol_q != eq:  # the tolerance that scales to eq exactly
        atol_q = math.nextafter(atol_q, math.inf if integrator.TOLERANCE_SCALE * atol_q < eq else 0.0)
    loose_v = Tolerances(0.0, atol_q, 1e300)
    assert integrator.bristle_advance(0.0, 1.0, 0.0, 0.1, 0.1, 0.0, decay, loose_v)[4:6] == (1, 0)
    tighter = Tolerances(0.0, 0.999 * atol_q, 1e300)
    assert integrator.bristle_advance(0.0, 1.0, 0.0, 0.1, 0.1, 0.0, decay, tighter)[5] >= 1


@pytest.mark.parametrize("exponent", [2.0, 1.7, 0.6, 3.0])
def test_skipping_the_vanished_stribeck_term_changes_only_round_off(exponent):
    """Beyond stribeck_cut the kernel skips exp() and takes the rate as s0 |v| / Fc: the same
    sub-steps and the same results to round-off as evaluating the Stribeck term everywhere."""
    p = JointParameters(stribeck_exponent=exponent)
    c = integrator.bristle_constants(p)
    v_cut = c[14]
    assert p.vs < v_cut < math.inf
    uncut = c[:14] + (math.inf,) + c[15:]
    for v in (1.001 * v_cut, -1.001 * v_cut, 2.0 * v_cut, -0.999 * v_cut, 0.5):
        for tau in (0.02, -0.03, 0.1):
            z = math.copysign(p.Fc_pos / p.sigma0, v)
            cut = integrator.lugre_advance(0.0, v, z, 1e-4, 2e-3, tau, c)
            full = integrator.lugre_advance(0.0, v, z, 1e-4, 2e-3, tau, uncut)
            assert cut[4:6] == full[4:6]
            for i in (0, 1, 2, 6, 7):
                assert cut[i] == pytest.approx(full[i], rel=1e-13, abs=1e-18)
    # the term really is below half an ulp of g there
    for fc, dfs in ((p.Fc_pos, p.Fs_pos - p.Fc_pos), (p.Fc_neg, p.Fs_neg - p.Fc_neg)):
        x = (v_cut / p.vs) ** exponent
        term = dfs * math.exp(-x)
        assert fc + term == fc and fc - exponent * x * term == fc


def test_lugre_jacobian_is_the_derivative_of_the_rates():
    p = JointParameters(stribeck_exponent=1.7)
    for v in (0.3, 0.013, 1e-4, -1e-4, -0.02, -0.5):
        for z in (3e-5, -5e-5):
            r = lugre_rates(v, z, 0.01, p)
            dv = 1e-7 * max(abs(v), 1e-4) if abs(v) > 1e-9 else 1e-12
            dz = 1e-9
            up, dn = lugre_rates(v + dv, z, 0.01, p), lugre_rates(v - dv, z, 0.01, p)
            assert r[2] == pytest.approx((up[0] - dn[0]) / (2 * dv), rel=1e-5)
            assert r[4] == pytest.approx((up[1] - dn[1]) / (2 * dv), rel=1e-5)
            up, dn = lugre_rates(v, z + dz, 0.01, p), lugre_rates(v, z - dz, 0.01, p)
            assert r[3] == pytest.approx((up[0] - dn[0]) / (2 * dz), rel=1e-6)
            assert r[5] == pytest.approx((up[1] - dn[1]) / (2 * dz), rel=1e-6)


@pytest.mark.parametrize("law", [DAHL, LOCAL_TS])
def test_other_bristle_jacobians(law):
    p = JointParameters(friction_model=law)
    rates = FRICTION_LAWS[law].rates
    for v in (0.5, 0.1, 1e-3, -1e-3, -0.1, -0.5):  # away from the TS rule kinks
        z = 2e-5
        r = rates(v, z, 0.0, p)
        dv = 1e-8
        up, dn = rates(v + dv, z, 0.0, p), rates(v - dv, z, 0.0, p)
        assert r[2] == pytest.approx((up[0] - dn[0]) / (2 * dv), rel=1e-6)
        assert r[4] == pytest.approx((up[1] - dn[1]) / (2 * dv), rel=1e-6)
        dz = 1e-10
        up, dn = rates(v, z + dz, 0.0, p), rates(v, z - dz, 0.0, p)
        assert r[3] == pytest.approx((up[0] - dn[0]) / (2 * dz), rel=1e-6)
        assert r[5] == pytest.approx((up[1] - dn[1]) / (2 * dz), rel=1e-6)


def test_no_explicit_limit_on_the_communication_step():
    """Stiff sliding at 0.5 rad/s is stable and accurate from 1e-5 s to 0.1 s steps."""
    results = {}
    for h in (1e-5, 1e-3, 0.1):
        joint = FrictionJoint(JointParameters(qd0=0.5))
        joint.tau = 0.04
        n = int(round(0.2 / h))
        for _ in range(n):
            joint.step(h)
        results[h] = (joint.q, joint.qd, joint.bristle_state)
    for h in (1e-5, 0.1):
        assert results[h][0] == pytest.approx(results[1e-3][0], abs=1e-7)
        assert results[h][1] == pytest.approx(results[1e-3][1], abs=1e-6)
        assert results[h][2] == pytest.approx(results[1e-3][2], abs=1e-10)


def test_substep_size_is_remembered_across_calls():
    joint = FrictionJoint(JointParameters(qd0=0.3))
    joint.tau = 0.03
    counts = []
    for _ in range(200):
        joint.step(1e-3)
        counts.append(joint.n_substeps + joint.n_rejected)
    # steady sliding: one accepted sub-step per communication step, no re-growth from scratch
    assert counts[-50:] == [1] * 50
    assert joint.state_by_name()["h_sub"] >= 1e-3


# --- Jacobians the integrator uses: central differences ------------------------------

@pytest.mark.parametrize("exponent", [2.0, 1.7])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_static_sliding_jacobian_is_the_derivative_of_the_rate(direction, exponent):
    p = JointParameters(friction_model=STATIC, stribeck_exponent=exponent)
    for speed in (0.4, 0.02, 1e-3, 2e-4):
        v = direction * speed
        jac = static_sliding_rates(v, direction, 0.03, p)[1]
        dv = 1e-7  # < speed: both points on one side of v = 0
        up = static_sliding_rates(v + dv, direction, 0.03, p)[0]
        dn = static_sliding_rates(v - dv, direction, 0.03, p)[0]
        assert jac == pytest.approx((up - dn) / (2 * dv), rel=1e-6)


@pytest.mark.parametrize("exponent", [2.0, 1.7])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_gms_element_jacobians_are_the_derivatives_of_the_rates(direction, exponent):
    p = JointParameters(friction_model=GMS, stribeck_exponent=exponent)
    n = p.gms_n_elements
    forces = [0.3 * (i + 1) / n * p.gms_fraction[i] * p.Fs_pos * direction for i in range(n)]
    for slipping in ([True] * n, [False] * n, [i % 2 == 0 for i in range(n)]):
        for speed in (0.3, 0.01, 3e-4):
            v = direction * speed
            rates, d_dv, d_dF = gms_element_rates(v, forces, slipping, p, direction=direction)
            dv = 1e-7
            up = gms_element_rates(v + dv, forces, slipping, p, direction=direction)[0]
            dn = gms_element_rates(v - dv, forces, slipping, p, direction=direction)[0]
            for i in range(n):
                assert d_dv[i] == pytest.approx((up[i] - dn[i]) / (2 * dv), rel=1e-6, abs=1e-9)
                dF = 1e-7
                f_up, f_dn = list(forces), list(forces)
                f_up[i] += dF
                f_dn[i] -= dF
                fd = (gms_element_rates(v, f_up, slipping, p, direction=direction)[0][i]
                      - gms_element_rates(v, f_dn, slipping, p, direction=direction)[0][i]) / (2 * dF)
                assert d_dF[i] == pytest.approx(fd, rel=1e-7, abs=1e-12)
                # an element's rate depends on its own force only (the arrowhead structure)
                j = (i + 1) % n
                if j != i:
                    other = gms_element_rates(v, f_up, slipping, p, direction=direction)[0][j]
                    assert other == rates[j]


@pytest.mark.parametrize("exponent", [2.0, 1.7])
def test_inlined_lugre_kernel_agrees_with_the_readable_kernel_at_any_exponent(exponent):
    p = JointParameters(stribeck_exponent=exponent)
    c = integrator.bristle_constants(p)
    for v, z, tau in ((0.2, 3e-5, 0.05), (-0.01, -2e-5, -0.08), (1e-5, 1e-5, 0.02)):
        fast = integrator.lugre_advance(0.0, v, z, 1e-4, 2e-3, tau, c)
        slow = integrator.bristle_advance(0.0, v, z, 1e-4, 2e-3, tau, lugre_rates, p)
        assert fast[4:6] == slow[4:6]
        for i in (0, 1, 2, 6, 7):
            assert fast[i] == pytest.approx(slow[i], rel=1e-9, abs=1e-12)


# --- step-size control ----------------------------------------------------------------

def test_rejected_sub_step_shrinks_by_at_most_the_floor():
    for err in (1.0001, 2.0, 10.0, 1e3, 1e12, 1e300):
        f = integrator.shrink_factor(err)
        assert integrator.FAC_MIN <= f < 1.0
    assert integrator.shrink_factor(1e6) == integrator.FAC_MIN  # the floor is reached ...
    assert integrator.shrink_factor(2.0) > integrator.FAC_MIN  # ... only for large errors


def test_pi_controller_limits():
    nf = integrator.next_step_factor
    assert nf(integrator.ERR_FLOOR, integrator.ERR_FLOOR, False) == integrator.FAC_MAX
    assert nf(1.0, 1e-4, False) == pytest.approx(integrator.SAFETY * 1e-4 ** integrator.PI_MEMORY)
    assert nf(1e-3, 1.0, True) == 1.0  # no growth right after a rejection
    assert nf(0.9, 0.9, True) < 1.0  # but shrinking is allowed
    assert nf(1.0, 1.0, False) == pytest.approx(integrator.SAFETY)
    # the memory term: a rising error (err > err_prev) grows the step less than a steady one
    assert nf(0.5, 0.1, False) < nf(0.5, 0.5, False)
    # the clamp to [FAC_MIN, FAC_MAX] of the formula itself
    assert 0.9 * 2e-4 ** -integrator.PI_EXPONENT * 10.0 ** integrator.PI_MEMORY > integrator.FAC_MAX
    assert nf(2e-4, 10.0, False) == integrator.FAC_MAX
    assert 0.9 * 1e4 ** -integrator.PI_EXPONENT * 1e-4 ** integrator.PI_MEMORY < integrator.FAC_MIN
    assert nf(1e4, 1e-4, False) == nf(1e4, 1e-4, True) == integrator.FAC_MIN


def test_oversized_proposal_is_rejected_down_to_size_geometrically():
    """A proposal of H_MAX into a presliding transient: the floor bounds the rejections."""
    p = JointParameters()
    c = integrator.bristle_constants(p)
    q, v, z, h_sub, n_acc, n_rej, F, qdd, _ = integrator.lugre_advance(0.0, 0.0, 0.0, integrator.H_MAX, 1e-2, 0.05, c)
    assert 2 <= n_rej <= 8  # each rejection cuts by 0.2 .. 0.9
    fresh = integrator.lugre_advance(0.0, 0.0, 0.0, 1e-5, 1e-2, 0.05, c)
    assert v == pytest.approx(fresh[1], abs=1e-7) and z == pytest.approx(fresh[2], rel=1e-5)


def test_carried_sub_step_saves_work_and_is_part_of_the_state():
    p = JointParameters(qd0=0.3, z0=0.0)
    c = integrator.bristle_constants(p)
    state = (0.0, 0.3, 0.0, 1e-4)
    carried = restarted = 0
    for _ in range(100):
        q, v, z, h_sub, n_acc, n_rej, _, _, _ = integrator.lugre_advance(*state, 1e-3, 0.03, c)
        carried += n_acc + n_rej
        restarted += sum(integrator.lugre_advance(*state[:3], 1e-4, 1e-3, 0.03, c)[4:6])
        state = (q, v, z, h_sub)
    assert carried < 0.8 * restarted  # equal if the proposal were not carried
    # the joint keeps it in its state: a restored joint continues bit for bit
    a = FrictionJoint(JointParameters(qd0=0.3))
    a.tau = 0.03
    for _ in range(20):
        a.step(1e-3)
    b = FrictionJoint(JointParameters(qd0=0.3))
    b.set_state(a.get_state())
    b.tau = a.tau
    for _ in range(20):
        a.step(1e-3)
        b.step(1e-3)
        assert (b.q, b.qd, b.bristle_state, b.n_substeps) == (a.q, a.qd, a.bristle_state, a.n_substeps)


# --- efficiency: accepted and rejected sub-steps per law on fixed experiments ----------
#
# One second of a 1.5 Hz torque sine of 0.09 N.m (beyond break-away both ways: sliding,
# reversals, sticking), then 0.2 s at 0.01 N.m (presliding), at 1 and 10 ms steps. The
# bounds are the counts of the current method plus about 15 %: a change that makes the
# integrator do more work fails here (and should be measured with benchmarks/plant_speed.py).
SUBSTEP_BOUNDS = {  # law: {h: (max accepted, max rejected)}
    STATIC: {1e-3: (4400, 15), 1e-2: (4200, 18)},
    DAHL: {1e-3: (8550, 205), 1e-2: (8400, 240)},
    LUGRE: {1e-3: (8700, 120), 1e-2: (9400, 360)},
    LOCAL_TS: {1e-3: (11650, 1230), 1e-2: (10500, 710)},
    GMS: {1e-3: (12100, 255), 1e-2: (12300, 330)},
}


def substep_experiment(law, h):
    joint = FrictionJoint(JointParameters(friction_model=law))
    accepted = rejected = 0
    for k in range(int(round(1.0 / h))):
        t = k * h
        joint.tau = 0.09 * math.sin(2 * math.pi * 1.5 * t) if t < 0.8 else 0.01
        joint.step(h)
        accepted += joint.n_substeps
        rejected += joint.n_rejected
    return accepted, rejected, joint


@pytest.mark.parametrize("law", sorted(SUBSTEP_BOUNDS))
@pytest.mark.parametrize("h", [1e-3, 1e-2])
def test_substep_counts_stay_within_their_bounds(law, h):
    accepted, rejected, joint = substep_experiment(law, h)
    max_accepted, max_rejected = SUBSTEP_BOUNDS[law][h]
    assert accepted <= max_accepted
    assert rejected <= max_rejected
    assert accepted >= 0.5 * max_accepted  # a count far below means the experiment changed
    assert math.isfinite(joint.q) and abs(joint.qd) < 1.0


def test_tolerance_descriptions_state_the_scale_the_integrator_uses():
    """The FMU's parameter descriptions say how tightly the error estimate is held."""
    from dataclasses import fields
    described = {f.name: f.metadata["description"] for f in fields(JointParameters)}
    for name in ("rel_tol", "abs_tol_q", "abs_tol_qd"):
        assert f"{integrator.TOLERANCE_SCALE:g} times it" in described[name]
    c = integrator.bristle_constants(JointParameters(rel_tol=1e-5, abs_tol_q=1e-10, abs_tol_qd=1e-8))
    assert c[10:14] == pytest.approx(tuple(integrator.TOLERANCE_SCALE * x for x in (1e-5, 1e-10, 1e-8, 1e-10)))


# --- the hybrid (arrowhead) kernel -------------------------------------------------------

def lugre_as_arrowhead(tau, p):
    """The LuGre joint as an arrowhead system: the bristle state z couples to v only."""
    def rhs(v, xs):
        fv, fz, jvv, jvz, jzv, jzz, _ = lugre_rates(v, xs[0], tau, p)
        return fv, [fz], jvv, [jvz], [jzv], [jzz]
    return rhs


def never_switched(v0, xs0, v1, xs1):
    return False


def test_hybrid_kernel_without_events_is_the_bristle_kernel():
    """With no mode switch and no kink retakes, _hybrid_advance and bristle_advance are one method
    and one step-size controller: the same sub-steps accepted and rejected, the same proposal."""
    p = JointParameters()
    c = integrator.bristle_constants(p)
    tolerances = integrator.scaled_tolerances(p)
    rng = random.Random(5)
    cases = [(0.3, 2e-5, 0.04, 1e-3, h_sub) for h_sub in (1e-3, 0.7e-3, 0.8e-3, 0.5e-3, 1e-4, 0.1)]
    for _ in range(120):
        h = rng.choice((1e-5, 1e-4, 1e-3, 1e-2))
        cases.append((rng.uniform(-0.6, 0.6) * rng.choice((1.0, 1e-3, 1e-6)),
                      rng.uniform(-1.0, 1.0) * p.Fs_neg / p.sigma0, rng.uniform(-0.12, 0.12), h,
                      rng.choice((1e-4, h, 0.7 * h, 0.8 * h, integrator.H_MAX))))
    for v, z, tau, h, h_sub in cases:
        v1, xs, q, covered, h_next, n_acc, n_rej, event = integrator._hybrid_advance(
            v, [z], 0.0, h_sub, h, lugre_as_arrowhead(tau, p), never_switched, tolerances)
        bristle = integrator.bristle_advance(0.0, v, z, h_sub, h, tau, lugre_rates, p, kinks=())
        assert (covered, event) == (h, False)
        assert (n_acc, n_rej) == bristle[4:6]
        assert h_next == pytest.approx(bristle[3], rel=1e-4)  # err is a difference: rounding
        assert q == pytest.approx(bristle[0], rel=1e-9, abs=1e-15)
        assert v1 == pytest.approx(bristle[1], rel=1e-9, abs=1e-13)
        assert xs[0] == pytest.approx(bristle[2], rel=1e-9, abs=1e-15)
        # and the inlined LuGre kernel takes the same sub-steps as the readable one (kinks included)
        fast = integrator.lugre_advance(0.0, v, z, h_sub, h, tau, c)
        slow = integrator.bristle_advance(0.0, v, z, h_sub, h, tau, lugre_rates, p)
        assert fast[4:6] == slow[4:6]
        assert fast[3] == pytest.approx(slow[3], rel=1e-4)


def counting(rhs):
    """rhs with a call counter (``counting.calls``)."""
    def counted(v, xs):
        counted.calls += 1
        return rhs(v, xs)
    counted.calls = 0
    return counted


def test_hybrid_kernel_evaluates_the_rhs_once_per_state():
    """Every try from a state reuses the right-hand side and Jacobian there: n_acc states
    (the end state is not evaluated) and two more evaluations per try."""
    p = JointParameters()
    for h_sub in (integrator.H_MAX, 1e-4):  # many rejections first, or none
        rhs = counting(lugre_as_arrowhead(0.05, p))
        n_acc, n_rej = integrator._hybrid_advance(0.0, [0.0], 0.0, h_sub, 1e-2, rhs, never_switched,
                                                  integrator.scaled_tolerances(p))[5:7]
        assert n_acc > 3 and (n_rej > 2 or h_sub < 1e-3)
        assert rhs.calls == n_acc + 2 * (n_acc + n_rej)


def uniform_deceleration(v, xs):
    """v' = -1, x' = v: the method is exact on it (its solution is a quadratic)."""
    return -1.0, [v], 0.0, [0.0], [1.0], [0.0]


def test_hybrid_event_is_bracketed_by_bisection_from_the_stored_start():
    """x = t - t^2 / 2 reaches 0.375 at t = 0.5: the event comes back just past it, within
    EVENT_TIME_TOL, after the fewest halvings of the sub-step that bracket it that well,
    each with two evaluations (the start state's are reused)."""
    def reached(v0, xs0, v1, xs1):
        return xs0[0] < 0.375 <= xs1[0]
    tolerances = (1e-6, 1e-6, 1e-6, 1e-6)
    for h_sub in (0.8, 1e-3):
        rhs = counting(uniform_deceleration)
        v, xs, q, t_event, h_next, n_acc, n_rej, event = integrator._hybrid_advance(
            1.0, [0.0], 0.0, h_sub, 0.8, rhs, reached, tolerances)
        assert event and n_rej == 0
        assert 0.5 <= t_event <= 0.5 + integrator.EVENT_TIME_TOL
        assert xs[0] >= 0.375 and xs[0] == pytest.approx(0.375, abs=2e-9)
        assert v == pytest.approx(1.0 - t_event, abs=1e-15) and q == pytest.approx(xs[0], abs=1e-15)
        assert h_next == integrator.H_MAX  # the size that held the event, at most H_MAX
    # one sub-step of 1e-3 s holds an event 2e-4 s into it: the fewest halvings k with
    # 1e-3 / 2^k <= EVENT_TIME_TOL (fewer than EVENT_MAX_BISECTIONS)
    halvings = math.ceil(math.log2(1e-3 / integrator.EVENT_TIME_TOL))
    assert 1e-3 / 2 ** halvings <= integrator.EVENT_TIME_TOL < 1e-3 / 2 ** (halvings - 1)
    assert halvings < integrator.EVENT_MAX_BISECTIONS
    rhs = counting(uniform_deceleration)
    integrator._hybrid_advance(1.0, [0.375 - 2e-4], 0.0, 1e-3, 1e-3, rhs, reached, tolerances)
    assert rhs.calls == 1 + 2 + 2 * halvings
    # an event 0.3 EVENT_TIME_TOL into a sub-step of 2^29 EVENT_TIME_TOL: the bracket [0, hi] halves
    # 29 times to exactly EVENT_TIME_TOL wide, and its upper end is the event time
    h = 2 ** 29 * integrator.EVENT_TIME_TOL
    rhs = counting(uniform_deceleration)
    t_event = integrator._hybrid_advance(1.0, [0.375 - 0.3 * integrator.EVENT_TIME_TOL], 0.0, h, h, rhs, reached,
                                         tolerances)[3]
    assert t_event == integrator.EVENT_TIME_TOL
    assert rhs.calls == 1 + 2 + 2 * 29


def test_hybrid_sub_step_with_error_at_the_tolerance_is_accepted():
    """The error norm is accepted when <= 1: exactly 1 passes."""
    def decay(v, xs):
        return -v * v, [], -2.0 * v, [], [], []
    ev = integrator._arrow_ros4(1.0, [], 0.0, 0.1, decay)[3]
    assert ev != 0.0
    tolerances = (0.0, 1e300, abs(ev), 1.0)  # the v estimate alone counts: err = |ev| / |ev|
    n_acc, n_rej = integrator._hybrid_advance(1.0, [], 0.0, 0.1, 0.1, decay, never_switched, tolerances)[5:7]
    assert (n_acc, n_rej) == (1, 0)
    # a hair tighter and the same sub-step is rejected
    tolerances = (0.0, 1e300, 0.999 * abs(ev), 1.0)
    assert integrator._hybrid_advance(1.0, [], 0.0, 0.1, 0.1, decay, never_switched, tolerances)[6] >= 1


def test_hybrid_kernel_that_cannot_get_a_finite_step_says_so():
    def blows_up(v, xs):
        return math.nan, [], 0.0, [], [], []
    with pytest.raises(FloatingPointError, match=r"sub-step fell below 1e-14 s at v = 0\.5"):
        integrator._hybrid_advance(0.5, [], 0.0, 1e-3, 1e-2, blows_up, never_switched, (1e-6, 1e-9, 1e-9, 1.0))


# Steps of the hybrid laws with events: (law, qd0, tau); h = 10 ms. The static joint reverses
# (two segments), the GMS joint breaks loose element by element from rest (five segments).
EVENT_STEPS = [(STATIC, 0.5, -0.15), (GMS, 0.0, 0.09)]


def event_step(law, qd0, tau):
    joint = FrictionJoint(JointParameters(friction_model=law, qd0=qd0))
    joint.tau = tau
    joint.step(1e-2)
    return joint


@pytest.mark.parametrize("law, qd0, tau", EVENT_STEPS)
def test_hybrid_law_counts_the_sub_steps_of_every_segment(law, qd0, tau, monkeypatch):
    segments = []
    hybrid_advance = integrator._hybrid_advance

    def recorded(*args):
        out = hybrid_advance(*args)
        segments.append(out[5:8])
        return out
    monkeypatch.setattr(integrator, "_hybrid_advance", recorded)
    joint = event_step(law, qd0, tau)
    assert len(segments) >= 2 and all(event for _, _, event in segments[:-1])
    assert joint.n_substeps == sum(n_acc for n_acc, _, _ in segments)
    assert joint.n_rejected == sum(n_rej for _, n_rej, _ in segments) > 0


@pytest.mark.parametrize("law, qd0, tau", EVENT_STEPS)
def test_hybrid_laws_allow_max_substeps_over_all_segments_and_raise_beyond(law, qd0, tau, monkeypatch):
    """A step that needs exactly MAX_SUBSTEPS accepted sub-steps in all passes; one fewer allowed
    raises the error that names the step and the velocity (no single segment is that long)."""
    needed = event_step(law, qd0, tau).n_substeps
    assert needed > 20
    monkeypatch.setattr(integrator, "MAX_SUBSTEPS", needed)
    assert event_step(law, qd0, tau).n_substeps == needed
    monkeypatch.setattr(integrator, "MAX_SUBSTEPS", needed - 1)
    with pytest.raises(FloatingPointError, match=rf"more than {needed - 1} internal sub-steps in one "
                                                 rf"communication step of 0\.01 s \(v = -?\d"):
        event_step(law, qd0, tau)


def test_static_law_reversal_guard_counts_reversals(monkeypatch):
    """A held torque reverses a sliding static joint once per step: one is allowed when
    MAX_EVENTS_PER_STEP = 1, and none when it is 0, with an error that says so."""
    monkeypatch.setattr(integrator, "MAX_EVENTS_PER_STEP", 1)
    joint = event_step(STATIC, 0.5, -0.15)
    assert joint.qd < 0.0 < 0.5
    monkeypatch.setattr(integrator, "MAX_EVENTS_PER_STEP", 0)
    with pytest.raises(FloatingPointError, match="static law: more than 0 reversals in one step"):
        event_step(STATIC, 0.5, -0.15)


@pytest.mark.parametrize("tau", [0.1, -0.12])
def test_static_break_away_is_sliding_from_rest_toward_the_torque(tau):
    """A stuck joint under a torque beyond break-away moves exactly as a joint sliding from
    v = 0 in the direction of the torque: no reversal at the start of the step."""
    p = JointParameters(friction_model=STATIC)
    toward = 1 if tau > 0.0 else -1
    for direction in (1, -1, 0):
        broken = integrator.static_advance(0.25, 0.0, True, direction, 1e-4, 1e-3, tau, p)
        sliding = integrator.static_advance(0.25, 0.0, False, toward, 1e-4, 1e-3, tau, p)
        assert broken == sliding
        assert broken[3] == toward and broken[2] is False


def captured_right_hand_sides(law, qd0, tau, h=1e-3):
    """The (rhs, switched) pairs a hybrid law hands to _hybrid_advance during one step."""
    captured = []
    hybrid_advance = integrator._hybrid_advance

    def capture(v, xs, q, h_sub, h, rhs, switched, tolerances):
        captured.append((rhs, switched, list(xs)))
        return hybrid_advance(v, xs, q, h_sub, h, rhs, switched, tolerances)
    joint = FrictionJoint(JointParameters(friction_model=law, qd0=qd0))
    joint.tau = tau
    original, integrator._hybrid_advance = integrator._hybrid_advance, capture
    try:
        joint.step(h)
    finally:
        integrator._hybrid_advance = original
    return captured


@pytest.mark.parametrize("law, qd0, tau", [(STATIC, 0.3, 0.02), (STATIC, -0.01, -0.1), (GMS, 0.0, 0.09),
                                           (GMS, -0.2, -0.05), (GMS, 0.004, 0.06)])
def test_hybrid_laws_hand_the_integrator_the_derivative_of_their_rates(law, qd0, tau):
    """Central differences of each rhs a hybrid law integrates against the Jacobian it returns
    (dv'/dv, dv'/dx_i, dx_i'/dv, dx_i'/dx_i), at states along the step."""
    captured = captured_right_hand_sides(law, qd0, tau)
    assert captured
    for rhs, _, xs in captured:
        for v in (qd0 * 1.3 + 1e-3 * math.copysign(1.0, tau), qd0 * 0.7 + 2e-4 * math.copysign(1.0, tau)):
            fv, fx, jvv, jvx, jxv, jxx = rhs(v, xs)
            dv = 1e-8
            up, dn = rhs(v + dv, xs), rhs(v - dv, xs)
            assert jvv == pytest.approx((up[0] - dn[0]) / (2 * dv), rel=1e-6, abs=1e-9)
            for i in range(len(xs)):
                assert jxv[i] == pytest.approx((up[1][i] - dn[1][i]) / (2 * dv), rel=1e-6, abs=1e-9)
                dx = 1e-7 * max(abs(xs[i]), 1e-3)
                x_up, x_dn = list(xs), list(xs)
                x_up[i] += dx
                x_dn[i] -= dx
                up_x, dn_x = rhs(v, x_up), rhs(v, x_dn)
                assert jvx[i] == pytest.approx((up_x[0] - dn_x[0]) / (2 * dx), rel=1e-6)
                assert jxx[i] == pytest.approx((up_x[1][i] - dn_x[1][i]) / (2 * dx), rel=1e-6, abs=1e-9)


def test_kink_retakes_stop_at_the_smallest_retaken_sub_step():
    """A sub-step that crosses v = 0 is retaken to land past the crossing only when longer than
    KINK_MIN_RETAKE: one of exactly that length is accepted as it is (this bounds the retakes)."""
    p = JointParameters()
    c = integrator.bristle_constants(p)
    for h, counts in ((integrator.KINK_MIN_RETAKE, (1, 0)), (1.01 * integrator.KINK_MIN_RETAKE, (2, 1))):
        fast = integrator.lugre_advance(0.0, 1e-11, 0.0, 1.0, h, -0.1, c)
        slow = integrator.bristle_advance(0.0, 1e-11, 0.0, 1.0, h, -0.1, lugre_rates, p)
        assert fast[4:6] == slow[4:6] == counts
        assert fast[1] < 0.0 and slow[1] < 0.0  # crossed in that one communication step


def test_gms_mode_switch_guard_counts_the_switches(monkeypatch):
    """From rest under 0.09 N.m the elements break loose one by one: four mode switches in one
    10 ms step, allowed when MAX_EVENTS_PER_STEP = 4 and refused, with an error that says so, at 3."""
    monkeypatch.setattr(integrator, "MAX_EVENTS_PER_STEP", 4)
    joint = event_step(GMS, 0.0, 0.09)
    assert joint._slipping == [True] * 4 + [False] * (len(joint._slipping) - 4)
    monkeypatch.setattr(integrator, "MAX_EVENTS_PER_STEP", 3)
    with pytest.raises(FloatingPointError, match="GMS: more than 3 mode switches in one step"):
        event_step(GMS, 0.0, 0.09)


@pytest.mark.parametrize("fc, dfs, vs, delta", [(0.05, 0.03, 0.01, 2.0), (0.05, 0.03, 0.01, 1.0),
                                                (0.02, 0.5, 0.003, 1.7), (1.0, 1e-6, 0.1, 0.6),
                                                (0.3, 0.3, 0.05, 3.0)])
def test_stribeck_cut_is_just_beyond_where_the_stribeck_terms_vanish(fc, dfs, vs, delta):
    """Beyond the cut both Stribeck terms, (Fs - Fc) exp(-x) and delta x (Fs - Fc) exp(-x) with
    x = (|v| / vs)^delta, are below 2^-56 Fc; and the cut is tight: 1.5 lower in x they are not
    (a cut far out would evaluate exp() where it cannot change g)."""
    def largest_term(x):
        return dfs * math.exp(-x) * max(1.0, delta * x)
    v_cut = integrator.stribeck_cut(fc, dfs, vs, delta)
    x_cut = (v_cut / vs) ** delta
    assert largest_term(x_cut) < 2.0 ** -56 * fc
    assert largest_term(x_cut - 1.5) > 2.0 ** -56 * fc


def test_no_stribeck_term_no_cut():
    """Fs = Fc: g = Fc at every velocity, so exp() is never needed (and the plant builds)."""
    assert integrator.stribeck_cut(0.05, 0.0, 0.01, 2.0) == 0.0
    p = JointParameters(Fs_pos=JointParameters().Fc_pos, Fs_neg=JointParameters().Fc_neg)
    assert integrator.bristle_constants(p)[14] == 0.0


def test_sub_steps_grow_to_h_max_and_no_further():
    """One long communication step of steady sliding: every kernel ends at the largest sub-step
    H_MAX, with the same number of sub-steps (a step size above H_MAX would need fewer)."""
    p = JointParameters()
    fast = integrator.lugre_advance(0.0, 0.3, 0.0, 1e-4, 1.0, 0.03, integrator.bristle_constants(p))
    slow = integrator.bristle_advance(0.0, 0.3, 0.0, 1e-4, 1.0, 0.03, lugre_rates, p)
    hybrid = integrator._hybrid_advance(0.3, [0.0], 0.0, 1e-4, 1.0, lugre_as_arrowhead(0.03, p), never_switched,
                                        integrator.scaled_tolerances(p))
    assert fast[3] == slow[3] == hybrid[4] == integrator.H_MAX
    assert fast[4:6] == slow[4:6] == hybrid[5:7]


def test_lugre_kernel_failures_name_the_problem():
    p = JointParameters()
    c = integrator.bristle_constants(p)
    with pytest.raises(FloatingPointError, match=r"LuGre step is not finite at v = 0\.5, z = 1e-05, tau = 1e\+307"):
        integrator.lugre_advance(0.0, 0.5, 1e-5, 1e-3, 1e-2, 1e307, c)
    # a velocity tolerance of 1e-300 with no relative part: no sub-step is ever accurate enough
    hopeless = c[:10] + (0.0, c[11], 1e-300, c[13]) + c[14:]
    with pytest.raises(FloatingPointError, match=r"LuGre sub-step fell below 1e-14 s at v = 0\.3, z = 1e-05"):
        integrator.lugre_advance(0.0, 0.3, 1e-5, 1e-3, 1e-2, 0.03, hopeless)


@pytest.mark.parametrize("v, z, tau, h", [(-5.29e-4, -6.05e-5, -0.0606, 1e-4), (0.0219, 6.44e-5, -0.0413, 1e-5)])
def test_a_proposal_that_covered_the_step_exactly_is_followed_by_the_error(v, z, tau, h):
    """A proposal of exactly h is taken as it is (not shortened), so the next proposal comes
    from that sub-step's error: here slightly below 1, so a slightly smaller sub-step."""
    p = JointParameters()
    fast = integrator.lugre_advance(0.0, v, z, h, h, tau, integrator.bristle_constants(p))
    slow = integrator.bristle_advance(0.0, v, z, h, h, tau, lugre_rates, p)
    hybrid = integrator._hybrid_advance(v, [z], 0.0, h, h, lugre_as_arrowhead(tau, p), never_switched,
                                        integrator.scaled_tolerances(p))
    assert fast[4:6] == slow[4:6] == hybrid[5:7] == (1, 0)
    for proposal in (fast[3], slow[3], hybrid[4]):
        assert 0.85 * h < proposal < 0.97 * h


def test_hybrid_kernel_allows_exactly_max_substeps_in_one_segment(monkeypatch):
    """One segment without events: exactly MAX_SUBSTEPS accepted sub-steps pass, one more raises
    the error that names the step and the velocity."""
    p = JointParameters()

    def segment():
        return integrator._hybrid_advance(0.0, [0.0], 0.0, 1e-5, 1e-2, lugre_as_arrowhead(0.05, p), never_switched,
                                          integrator.scaled_tolerances(p))
    needed = segment()[5]
    assert needed > 5
    monkeypatch.setattr(integrator, "MAX_SUBSTEPS", needed)
    assert segment()[5] == needed
    monkeypatch.setattr(integrator, "MAX_SUBSTEPS", needed - 1)
    with pytest.raises(FloatingPointError, match=rf"more than {needed - 1} internal sub-steps in one "
                                                 rf"communication step of 0\.01 s \(v = \d"):
        segment()
