"""Exact sampled updates: observer step, ramp completion, velocity differentiator."""
import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp, trapezoid

from servo_cosim.controller import ControllerParameters, FuzzyFrictionController, exact_linear_step
from servo_cosim.controller.laws import ramp_filter_step, ramp_weight, zoh_gain

H = 1e-3
ALPHAS = [0.0, -1e-9, -0.5, -24.5, -32.7, -980.0, -13066.7, -65333.3]


@pytest.mark.parametrize("alpha", ALPHAS)
def test_exact_update_matches_fine_integration(alpha):
    z0, u = 3e-5, 0.02 + 0.003 * 0.5  # z_hat [rad], v + L r [rad/s]
    reference = solve_ivp(lambda t, z: alpha * z + u, (0.0, H), [z0], method="Radau",
                          rtol=1e-11, atol=1e-20).y[0, -1]
    assert exact_linear_step(z0, alpha, u, H) == pytest.approx(reference, rel=1e-9, abs=1e-18)


@pytest.mark.parametrize("alpha", [-1e-300, -1e-14, -1e-8, -1e-4, 1e-8])
def test_zoh_gain_keeps_precision_for_tiny_alpha(alpha):
    # (exp(a h) - 1) / a = h (1 + a h / 2 + ...): naive exp(.) - 1 loses every digit here.
    expected = H * (1.0 + alpha * H / 2.0 + (alpha * H) ** 2 / 6.0)
    assert zoh_gain(alpha, H) == pytest.approx(expected, rel=1e-14, abs=0)
    assert zoh_gain(0.0, H) == H


def test_exact_update_is_stable_where_forward_euler_is_not():
    alpha = -13066.7  # |alpha| h = 13 at 1 kHz
    z = 1.0
    for _ in range(50):
        z = exact_linear_step(z, alpha, 0.0, H)
    assert 0.0 <= z < 1e-200
    assert abs(1.0 + alpha * H) > 2.0  # forward Euler's amplification factor


def observer_steps(parameters, samples, h):
    """Drive the controller with (v, r) samples via its inputs; return the z_hat outputs."""
    controller = FuzzyFrictionController(parameters)
    controller.reset()
    out = []
    for v, r in samples:
        # qd = v, e = 0, qd_ref chosen so that r = qd_ref - v.
        controller.q_ref = controller.q = 0.0
        controller.qd = v
        controller.qd_ref = v + r
        controller.step(h)
        out.append(controller.z_hat)
    return out


def test_controller_observer_follows_the_scheduled_exact_update():
    p = ControllerParameters(z_hat0=1e-5)
    rng = np.random.default_rng(3)
    samples = list(zip(rng.uniform(-0.3, 0.3, 40), rng.uniform(-1e-3, 1e-3, 40)))
    z_outputs = observer_steps(p, samples, H)
    from servo_cosim.controller import scheduled
    z = p.z_hat0
    for (v, r), z_out in zip(samples, z_outputs):
        assert z_out == pytest.approx(z, rel=1e-12, abs=1e-20)
        alpha = scheduled(v, p.rule_alpha, p.rule_velocity, p.n_rules)
        gain = scheduled(v, p.rule_gain, p.rule_velocity, p.n_rules)
        z = exact_linear_step(z, alpha, v + gain * r, H)


@pytest.mark.parametrize("x", [0.0, 1e-12, -1e-6, -9.99e-4, -1.001e-3, -0.3, -13.0, -65.3, 2.0])
def test_ramp_weight_against_quadrature(x):
    # c(x) = int_0^1 exp(x s) (1 - s) ds
    expected, _ = quad(lambda s: math.exp(x * s) * (1.0 - s), 0.0, 1.0, epsabs=0.0, epsrel=1e-13, limit=200)
    assert ramp_weight(x) == pytest.approx(expected, rel=1e-11, abs=0)


def test_ramp_weight_is_continuous_at_the_series_switch():
    for x in (-1e-3, 1e-3):  # the series and expm1 forms differ there by 1.2e-13 (relative)
        assert ramp_weight(x * (1 - 1e-12)) == pytest.approx(ramp_weight(x * (1 + 1e-12)), rel=2e-13, abs=0)


@pytest.mark.parametrize("alpha", [0.0, -24.5, -980.0, -13066.7])
def test_ramp_discretization_is_exact_for_linear_input(alpha):
    # Option 2 completes each step for an input linear between samples. Feed a
    # fuzzy model with constant alpha (one rule value everywhere) and L = 0, with
    # v linear in time: z_hat at every sample must equal the exact solution.
    p = ControllerParameters(mode=2, n_rules=2, rule_velocity=[-10.0, 10.0], rule_alpha=[alpha, alpha],
                             rule_gain=[0.0, 0.0], observer_discretization=2)
    slope = 0.7  # rad/s2
    times = np.arange(12) * H
    samples = [(0.01 + slope * t, 0.0) for t in times]
    z_outputs = observer_steps(p, samples, H)
    rhs = lambda t, z: alpha * z + 0.01 + slope * t
    exact = solve_ivp(rhs, (0.0, times[-1]), [0.0], t_eval=times, method="Radau", rtol=1e-12, atol=1e-22).y[0]
    # z_hat(t_k) is completed when the sample at t_k arrives: exact from the start.
    assert z_outputs == pytest.approx(list(exact), rel=1e-8, abs=1e-16)
    # The zero-order hold (option 1) is not: it lags by about slope h^2 / 2 per step at alpha = 0.
    p.observer_discretization = 1
    zoh = observer_steps(p, samples, H)
    if alpha == 0.0:
        assert zoh[-1] - exact[-1] == pytest.approx(-0.5 * slope * H * times[-1], rel=1e-6, abs=0)


def test_ramp_mean_compensation_is_the_hold_interval_average():
    alpha, v = -980.0, 0.05
    p = ControllerParameters(mode=2, n_rules=2, rule_velocity=[-10.0, 10.0], rule_alpha=[alpha, alpha],
                             rule_gain=[0.0, 0.0], observer_discretization=2, z_hat0=2e-5)
    c = FuzzyFrictionController(p)
    c.reset()
    c.qd = c.qd_ref = v
    c.step(H)
    s = np.linspace(0.0, H, 100001)
    z = np.exp(alpha * s) * p.z_hat0 + np.expm1(alpha * s) / alpha * v
    mean = trapezoid(z, s) / H  # scipy's: numpy has trapezoid from 2.0 on only
    assert c.friction_estimate == pytest.approx(p.sigma0 * mean + p.d0 * v, rel=1e-8, abs=0)
    assert c.z_hat == p.z_hat0


def test_ramp_filter_step_matches_integration():
    wc, h, x0, q0, q1 = 2 * math.pi * 100.0, 1e-3, 0.3, 0.31, 0.35
    rhs = lambda t, x: wc * (q0 + (q1 - q0) * t / h - x)
    reference = solve_ivp(rhs, (0.0, h), [x0], method="Radau", rtol=1e-12, atol=1e-15).y[0, -1]
    assert ramp_filter_step(x0, q0, q1, wc, h) == pytest.approx(reference, rel=1e-10, abs=0)


@pytest.mark.parametrize("cutoff", [20.0, 100.0, 500.0])
def test_velocity_filter_converges_to_the_true_velocity_on_a_ramp(cutoff):
    p = ControllerParameters(mode=1, velocity_source=2, velocity_filter_cutoff=cutoff)
    c = FuzzyFrictionController(p)
    c.reset()
    velocity, t = -0.37, 0.0
    estimates = []
    for k in range(400):
        c.q = c.q_ref = 0.2 + velocity * t
        c.qd = 123.0  # ignored with velocity_source = 2
        c.step(H)
        estimates.append(c.velocity)
        t += H
    assert estimates[0] == 0.0  # the filter starts at rest
    settle = int(10.0 / (2 * math.pi * cutoff) / H) + 2
    assert estimates[-1] == pytest.approx(velocity, rel=1e-9, abs=0)
    assert max(abs(e - velocity) for e in estimates[settle:]) < 1e-4 * abs(velocity)
    # The velocity used in r: with q_ref = q and qd_ref = 0, r = -v.
    assert c.tau == pytest.approx(p.K * (-estimates[-1]))


def test_velocity_filter_is_first_order_with_the_cutoff():
    # Response to a sinusoid well below the sampling rate: gain |j w / (j w + wc)|.
    cutoff, f, h = 50.0, 20.0, 1e-4
    p = ControllerParameters(mode=1, velocity_source=2, velocity_filter_cutoff=cutoff)
    c = FuzzyFrictionController(p)
    c.reset()
    w, wc = 2 * math.pi * f, 2 * math.pi * cutoff
    t = np.arange(0, 1.0, h)
    est = []
    for tk in t:
        c.q = math.sin(w * tk) / w  # velocity cos(w t), amplitude 1
        c.step(h)
        est.append(c.velocity)
    est = np.array(est)[t > 0.5]
    gain = wc / math.hypot(w, wc)
    assert np.max(np.abs(est)) == pytest.approx(gain, rel=2e-3, abs=0)


def ramp_weight_series(x):
    """(exp(x) - 1 - x) / x^2 = sum_k x^k / (k + 2)!, summed to round-off."""
    term, total, k = 0.5, 0.0, 0
    while abs(term) > 1e-30:
        total += term
        k += 1
        term *= x / (k + 2)
    return total


@pytest.mark.parametrize("x", [-0.9, -0.5, -9.99e-4, -1e-4, 0.0, 1e-4, 9.99e-4, 0.5, 0.9])
def test_ramp_weight_to_round_off(x):
    """Both formulas (series near 0, expm1 beyond 1e-3) to round-off, on either side of 0.

    abs=0: pytest.approx's default absolute tolerance of 1e-12 would hide an error of
    1e-13 in a value near 1/2, e.g. a wrong x^3 coefficient of the series (1/121 for 1/120
    changes the result by 7e-14 at x = 1e-3)."""
    assert ramp_weight(x) == pytest.approx(ramp_weight_series(x), rel=2e-14, abs=0.0)
