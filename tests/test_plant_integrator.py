"""The Rosenbrock method of plant.integrator: order, L-stability, kernel agreement, step sizes."""
import math
import random

import pytest

from plant import DAHL, LOCAL_TS, FrictionJoint, JointParameters
from plant import integrator
from plant.friction import BRISTLE_RATES, lugre_rates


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
        v, xs, q, ev, ex, eq = integrator._arrow_ros3(v, xs, q, T / n, rhs)
        worst_estimate = max(worst_estimate, abs(ev), abs(ex[0]))
    return v, xs[0], q, worst_estimate


def test_rosenbrock_is_third_order_with_second_order_embedded_estimate():
    rhs = van_der_pol()
    # Reference by Richardson-free brute force: the method itself at a very small step.
    v_ref, x_ref, q_ref, _ = integrate_fixed(rhs, 20000)
    errors, estimates = [], []
    for n in (20, 40, 80):
        v, x, q, est = integrate_fixed(rhs, n)
        errors.append(max(abs(v - v_ref), abs(x - x_ref), abs(q - q_ref)))
        estimates.append(est)
    for coarse, fine in zip(errors, errors[1:]):
        assert 2.8 < math.log2(coarse / fine) < 3.3  # global order 3
    for coarse, fine in zip(estimates, estimates[1:]):
        assert 2.7 < math.log2(coarse / fine) < 3.4  # local error of the order-2 solution: h^3


def test_rosenbrock_is_l_stable():
    # y' = lambda y with h lambda = -1e8: the solution after one step must be ~0 (R(inf) = 0).
    lam = -1e8

    def rhs(v, xs):
        return lam * v, [], lam, [], [], []
    v1 = integrator._arrow_ros3(1.0, [], 0.0, 1.0, rhs)[0]
    assert abs(v1) < 1e-6
    # and a stiff oscillator is damped, not amplified, for any step
    for h in (1e-3, 1.0, 1e3):
        def osc(v, xs):
            return -1e6 * xs[0] - 10.0 * v, [v], -10.0, [-1e6], [1.0], [0.0]
        v, xs, _ = integrator._arrow_ros3(1.0, [0.0], 0.0, h, osc)[:3]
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
        assert fast[4:] == slow[4:]  # same sub-steps accepted and rejected
        assert fast[0] == pytest.approx(slow[0], rel=1e-9, abs=1e-15)
        assert fast[1] == pytest.approx(slow[1], rel=1e-9, abs=1e-13)
        assert fast[2] == pytest.approx(slow[2], rel=1e-9, abs=1e-15)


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
    rates = BRISTLE_RATES[law]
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
    assert joint.get_state()[5] >= 1e-3
