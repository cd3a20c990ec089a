"""Torques of every mode, the timing contract, saturation, consistency with the pure laws."""
import math

import pytest

from servo_cosim.controller import (ControllerParameters, FuzzyFrictionController, control_torque, exact_linear_step,
                        filtered_error, lugre_friction_estimate, lugre_observer_rate, scheduled, static_friction,
                        stribeck_level)

H = 1e-3
INPUTS = dict(q_ref=0.3, qd_ref=0.05, qdd_ref=-0.4, q=0.2995, qd=0.048)


def make(**overrides):
    p = ControllerParameters(**overrides)
    c = FuzzyFrictionController(p)
    c.reset()
    return p, c


def set_inputs(c, **values):
    for name, value in values.items():
        setattr(c, name, value)


def pd_part(p, inputs, v=None):
    v = inputs["qd"] if v is None else v
    e = inputs["q_ref"] - inputs["q"]
    r = filtered_error(e, inputs["qd_ref"] - v, p.lambda_)
    return e, r, p.J * inputs["qdd_ref"] + p.K * r


def test_declarations():
    assert [x[0] for x in FuzzyFrictionController.INPUTS] == ["q_ref", "qd_ref", "qdd_ref", "q", "qd"]
    assert [x[0] for x in FuzzyFrictionController.OUTPUTS] == ["tau", "z_hat", "friction_estimate", "tracking_error"]
    assert all(len(x) == 4 for x in FuzzyFrictionController.INPUTS)
    assert all(len(x) == 3 for x in FuzzyFrictionController.OUTPUTS)


def test_outputs_before_the_first_step():
    p, c = make(z_hat0=4e-5)
    set_inputs(c, **INPUTS)
    assert (c.tau, c.z_hat, c.friction_estimate, c.tracking_error) == (0.0, 4e-5, 0.0, 0.0)
    fresh = FuzzyFrictionController()  # readable before reset, too
    assert fresh.tau == 0.0 and fresh.z_hat == 0.0
    assert fresh.q_ref == fresh.qd == 0.0


def test_mode_1_pd_only():
    p, c = make(mode=1, z_hat0=1e-5)
    set_inputs(c, **INPUTS)
    c.step(H)
    e, r, tau = pd_part(p, INPUTS)
    assert c.tau == pytest.approx(tau, rel=1e-14, abs=0)
    assert c.tracking_error == e
    assert c.friction_estimate == 0.0
    assert c.z_hat == 1e-5
    c.step(H)
    assert c.z_hat == 1e-5  # observer not run


@pytest.mark.parametrize("mode", [2, 3])
def test_fuzzy_modes_torque_and_timing(mode):
    p, c = make(mode=mode, z_hat0=2e-5)
    set_inputs(c, **INPUTS)
    c.step(H)
    e, r, _ = pd_part(p, INPUTS)
    v = INPUTS["qd"]
    # tau(t) uses z_hat(t) = z_hat0.
    assert c.z_hat == 2e-5
    assert c.tau == pytest.approx(
        control_torque(INPUTS["qdd_ref"], r, 2e-5, v, p.J, p.K, p.sigma0, p.d0), rel=1e-14, abs=0)
    assert c.friction_estimate == pytest.approx(p.sigma0 * 2e-5 + p.d0 * v, rel=1e-14, abs=0)
    # Second step: z_hat(t + h) from the exact update with the samples of step 1.
    alpha = scheduled(v, p.rule_alpha, p.rule_velocity, p.n_rules)
    gain = 0.0 if mode == 2 else scheduled(v, p.rule_gain, p.rule_velocity, p.n_rules)
    assert mode == 2 or gain > 0.0
    z1 = exact_linear_step(2e-5, alpha, v + gain * r, H)
    c.step(H)
    assert c.z_hat == pytest.approx(z1, rel=1e-12, abs=0)
    assert c.friction_estimate == pytest.approx(p.sigma0 * z1 + p.d0 * v, rel=1e-12, abs=0)


def test_mode_2_ignores_the_injection_gains():
    results = []
    for gains in ([0.0] * 15, [5.0] * 15):
        p, c = make(mode=2, rule_gain=gains)
        for k in range(5):
            set_inputs(c, **INPUTS)
            c.step(H)
        results.append(c.tau)
    assert results[0] == results[1]


@pytest.mark.parametrize("qd_ref", [0.05, -0.003, 0.0, 1e-4, -2.0])
def test_mode_4_static_feed_forward_on_the_reference_velocity(qd_ref):
    p, c = make(mode=4)
    inputs = dict(INPUTS, qd_ref=qd_ref)
    set_inputs(c, **inputs)
    c.step(H)
    _, _, tau = pd_part(p, inputs)
    g = stribeck_level(qd_ref, p.Fc_pos, p.Fs_pos, p.Fc_neg, p.Fs_neg, p.vs, p.stribeck_exponent)
    expected = (math.copysign(g, qd_ref) if qd_ref else 0.0) + p.sigma2 * qd_ref
    assert c.friction_estimate == pytest.approx(expected, rel=1e-14, abs=1e-300)
    assert c.friction_estimate == pytest.approx(
        static_friction(qd_ref, p.Fc_pos, p.Fs_pos, p.Fc_neg, p.Fs_neg, p.vs, p.stribeck_exponent, p.sigma2))
    assert c.tau == pytest.approx(tau + expected, rel=1e-14, abs=0)


def test_mode_4_levels():
    p, c = make(mode=4, sigma2=0.0)
    for v, level in ((1e-9, p.Fs_pos), (-1e-9, -p.Fs_neg), (5.0, p.Fc_pos), (-5.0, -p.Fc_neg)):
        set_inputs(c, q_ref=0.0, q=0.0, qd=v, qd_ref=v, qdd_ref=0.0)
        c.step(H)
        assert c.friction_estimate == pytest.approx(level, rel=1e-6, abs=0)


@pytest.mark.parametrize("qd", [0.048, -0.01, 0.0])
def test_mode_5_lugre_observer(qd):
    p, c = make(mode=5, z_hat0=3e-5, lugre_gain=0.01)
    inputs = dict(INPUTS, qd=qd)
    set_inputs(c, **inputs)
    c.step(H)
    e, r, tau_pd = pd_part(p, inputs)
    g = stribeck_level(qd, p.Fc_pos, p.Fs_pos, p.Fc_neg, p.Fs_neg, p.vs, p.stribeck_exponent)
    rate = lugre_observer_rate(3e-5, qd, r, p.sigma0, g, p.lugre_gain)
    friction = p.sigma0 * 3e-5 + p.sigma1 * rate + p.sigma2 * qd
    assert lugre_friction_estimate(3e-5, rate, qd, p.sigma0, p.sigma1, p.sigma2) == pytest.approx(
        friction, rel=1e-14, abs=0)
    assert c.friction_estimate == pytest.approx(friction, rel=1e-12, abs=0)
    assert c.tau == pytest.approx(tau_pd + friction, rel=1e-12, abs=0)
    # Exact exponential update for frozen v: pole -d = -sigma0 |v| / g(v).
    d = p.sigma0 * abs(qd) / g
    z1 = exact_linear_step(3e-5, -d, qd + p.lugre_gain * r, H)
    c.step(H)
    assert c.z_hat == pytest.approx(z1, rel=1e-12, abs=0)


def test_mode_5_steady_sliding_estimate_is_the_stribeck_level():
    p, c = make(mode=5, lugre_gain=0.0)
    v = 0.01
    for _ in range(200):
        set_inputs(c, q_ref=0.0, q=0.0, qd_ref=v, qd=v, qdd_ref=0.0)
        c.step(H)
    g = stribeck_level(v, p.Fc_pos, p.Fs_pos, p.Fc_neg, p.Fs_neg, p.vs, p.stribeck_exponent)
    assert c.friction_estimate == pytest.approx(g + p.sigma2 * v, rel=1e-9, abs=0)


@pytest.mark.parametrize("mode", [1, 2, 3, 4, 5])
def test_torque_saturation(mode):
    p, c = make(mode=mode, tau_max=0.05)
    set_inputs(c, q_ref=1.0, q=0.0, qd_ref=0.0, qd=0.0, qdd_ref=0.0)  # K r = 2.5 N.m
    c.step(H)
    assert c.tau == 0.05
    set_inputs(c, q_ref=-1.0)
    c.step(H)
    assert c.tau == -0.05
    set_inputs(c, q_ref=1e-4, q=0.0)
    c.step(H)
    assert abs(c.tau) < 0.05  # inside the band: untouched
    p2, c2 = make(mode=mode, tau_max=0.0)
    set_inputs(c2, q_ref=1.0)
    c2.step(H)
    assert c2.tau > 2.0


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf, 1.5])
def test_a_step_out_of_range_is_refused_and_changes_nothing(h):
    p, c = make(z_hat0=1e-5)
    set_inputs(c, **INPUTS)
    c.step(H)
    before = c.get_state()
    with pytest.raises(ValueError, match="communication step must be > 0"):
        c.step(h)
    assert c.get_state() == before


def test_tracking_error_is_the_sample_that_produced_tau():
    p, c = make(mode=1)
    set_inputs(c, **INPUTS)
    c.step(H)
    tau1, e1 = c.tau, c.tracking_error
    set_inputs(c, q=0.0)  # changing an input after the step does not change the outputs
    assert (c.tau, c.tracking_error) == (tau1, e1)
    c.step(H)
    assert c.tracking_error == INPUTS["q_ref"]


@pytest.mark.parametrize("mode, velocity_source", [(1, 1), (4, 1), (3, 2)])
def test_an_overflowing_step_is_refused_even_when_tau_is_clipped(mode, velocity_source):
    # finite inputs whose difference overflows: e = q_ref - q = inf, while tau_max clips tau
    p, c = make(mode=mode, tau_max=1.0, velocity_source=velocity_source)
    set_inputs(c, **INPUTS)
    c.step(H)
    before = c.get_state()
    set_inputs(c, q_ref=1e308, q=-1e308)
    with pytest.raises(FloatingPointError, match="overflows"):
        c.step(H)
    inputs = {name for name, *_ in FuzzyFrictionController.INPUTS}
    after = {name: value for name, value in c.get_state().items() if name not in inputs}
    assert after == {name: value for name, value in before.items() if name not in inputs}  # all but the new inputs


def test_stribeck_level_at_rest_is_the_positive_break_away_level():
    """g(0) = Fs_pos: v >= 0 selects the positive side, as in the plant."""
    assert stribeck_level(0.0, 0.015, 0.06, 0.02, 0.08, 0.02, 2.0) == 0.06
    assert stribeck_level(-1e-9, 0.015, 0.06, 0.02, 0.08, 0.02, 2.0) == pytest.approx(0.08, rel=1e-12, abs=0)
