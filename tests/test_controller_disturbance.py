"""The disturbance estimate: the extended-state observer's gains, steps and its use by the controller."""
import math

import numpy as np
import pytest

from servo_cosim.controller import ControllerParameters, FuzzyFrictionController, disturbance
from servo_cosim.controller.parameters import FUZZY_OBSERVER, PD_ONLY

H = 1e-3
J = 1e-3


def observer_matrices(h, J):
    """The observer's model over one hold interval: state ``(q, v, d)``, input ``tau - F_hat``."""
    Phi = np.array([[1.0, h, h * h / (2 * J)], [0.0, 1.0, h / J], [0.0, 0.0, 1.0]])
    Gamma = np.array([h * h / (2 * J), h / J, 0.0])
    return Phi, Gamma


@pytest.mark.parametrize("bandwidth, h, J", [(200.0, 1e-3, 1e-3), (50.0, 2e-3, 0.01), (800.0, 5e-4, 2e-4),
                                             (3000.0, 1e-3, 1e-3)])
def test_the_gains_put_a_triple_error_pole_at_exp_minus_bandwidth_h(bandwidth, h, J):
    gain = np.array(disturbance.gains(bandwidth, h, J))
    Phi, _ = observer_matrices(h, J)
    C = np.array([[1.0, 0.0, 0.0]])
    error = Phi @ (np.eye(3) - np.outer(gain, C))  # x_err after a correction and a prediction
    p = math.exp(-bandwidth * h)
    assert np.poly(error) == pytest.approx([1.0, -3 * p, 3 * p * p, -p ** 3], rel=1e-9, abs=1e-12)


def test_the_gains_in_closed_form():
    l_q, l_v, l_d = disturbance.gains(200.0, 1e-3, 1e-3)
    c = 1.0 - math.exp(-0.2)
    assert l_q == pytest.approx(1.0 - (1.0 - c) ** 3, rel=1e-14)
    assert l_v == pytest.approx((3 * c * c - 1.5 * c ** 3) / 1e-3, rel=1e-14)
    assert l_d == pytest.approx(1e-3 * c ** 3 / 1e-6, rel=1e-14)
    assert (l_q, l_v, l_d) == pytest.approx((0.451188, 89.6413, 5.95624), rel=1e-5)
    # a tiny bandwidth keeps its precision (1 - p computed without cancellation)
    assert disturbance.gains(1e-9, 1e-3, 1.0)[2] == pytest.approx(1e-36 / 1e-6, rel=1e-6)


def test_start_correct_and_predict():
    assert disturbance.start(0.25) == (0.25, 0.0, 0.0)
    gain = (0.5, 80.0, 6.0)
    assert disturbance.correct((1.0, 2.0, 3.0), 1.5, gain) == (1.25, 42.0, 6.0)
    # exact for a held torque: q + h v + h^2 a / 2, v + h a with a = (tau - F_hat + d_hat) / J
    q, v, d = disturbance.predict((0.1, 2.0, 0.03), 0.05, 0.02, 0.002, 0.004)
    a = (0.05 - 0.02 + 0.03) / 0.004
    assert (q, v, d) == pytest.approx((0.1 + 0.002 * 2.0 + 0.5 * 0.002 ** 2 * a, 2.0 + 0.002 * a, 0.03), rel=1e-15)
    Phi, Gamma = observer_matrices(0.002, 0.004)
    assert (q, v, d) == pytest.approx(Phi @ [0.1, 2.0, 0.03] + Gamma * (0.05 - 0.02), rel=1e-13)


def test_the_observer_finds_a_constant_disturbance_on_an_exact_joint():
    """A joint J v' = tau + d (held torque): the estimate converges at the designed rate."""
    bandwidth, d_true = 200.0, 0.02
    gain = disturbance.gains(bandwidth, H, J)
    Phi, Gamma = observer_matrices(H, J)
    x = np.array([0.01, 0.3, d_true])  # the joint (its d constant)
    state = disturbance.start(0.0)  # wrong position, velocity and disturbance
    errors = []
    for k in range(200):
        state = disturbance.correct(state, x[0], gain)
        errors.append(state[2] - d_true)
        tau = 0.01 * math.sin(0.05 * k)
        state = disturbance.predict(state, tau, 0.0, H, J)
        x = Phi @ x + Gamma * tau
    assert abs(errors[-1]) < 1e-12 * d_true and state[1] == pytest.approx(x[1], rel=1e-9)
    # a triple pole: the error is (a + b k + c k^2) p^k whatever the torque, so three samples of
    # error / p^k give the fourth
    p = math.exp(-bandwidth * H)
    scaled = [errors[k] / p ** k for k in (10, 20, 30, 40)]
    quadratic = np.polyfit([10, 20, 30], scaled[:3], 2)
    assert np.polyval(quadratic, 40) == pytest.approx(scaled[3], rel=1e-6)


def make(**values):
    controller = FuzzyFrictionController(ControllerParameters(**values))
    controller.reset()
    return controller


def drive(controller, steps=300, q_of=lambda t: 0.2 * math.sin(3.0 * t), qd_of=lambda t: 0.6 * math.cos(3.0 * t)):
    out = []
    for k in range(steps):
        t = k * H
        controller.q_ref, controller.qd_ref, controller.qdd_ref = math.sin(t), math.cos(t), -math.sin(t)
        controller.q, controller.qd = q_of(t), qd_of(t)
        controller.step(H)
        out.append((controller.tau, controller.friction_estimate, controller.velocity, controller._eso_state))
    return out


@pytest.mark.parametrize("mode", [PD_ONLY, FUZZY_OBSERVER, 5])
def test_the_estimate_is_subtracted_from_every_modes_torque(mode):
    plain, eso = make(mode=mode), make(mode=mode, disturbance_observer=1)
    gain = disturbance.gains(200.0, H, 1e-3)
    state = None
    for k, ((tau0, f0, v0, _), (tau1, f1, v1, predicted)) in enumerate(zip(drive(plain), drive(eso))):
        q = 0.2 * math.sin(3.0 * (k * H))
        corrected = disturbance.start(q) if state is None else disturbance.correct(state, q, gain)
        assert (f1, v1) == (f0, v0)  # the mode's own estimate and the velocity are untouched
        assert tau1 == tau0 - corrected[2]
        state = disturbance.predict(corrected, tau1, f1, H, 1e-3)
        assert predicted == state
    assert abs(state[2]) > 1e-3  # it did estimate something


def test_with_saturation_the_observer_is_fed_the_applied_torque():
    eso = make(disturbance_observer=1, tau_max=0.01)
    gain = disturbance.gains(200.0, H, 1e-3)
    state, clipped = None, 0
    for k, (tau, friction, _, predicted) in enumerate(drive(eso)):
        q = 0.2 * math.sin(3.0 * (k * H))
        corrected = disturbance.start(q) if state is None else disturbance.correct(state, q, gain)
        assert abs(tau) <= 0.01
        clipped += abs(tau) == 0.01
        state = disturbance.predict(corrected, tau, friction, H, 1e-3)
        assert predicted == state
    assert clipped > 100


def test_velocity_source_3_is_the_observers_velocity_estimate():
    eso = make(disturbance_observer=1, velocity_source=3, mode=PD_ONLY)
    rows = drive(eso, steps=400)
    gain = disturbance.gains(200.0, H, 1e-3)
    for k in range(1, 400):
        q = 0.2 * math.sin(3.0 * (k * H))
        assert rows[k][2] == disturbance.correct(rows[k - 1][3], q, gain)[1]


def test_in_a_loop_the_observer_velocity_follows_the_joint_and_the_estimate_cancels_a_load():
    """PD plus the observer on an exact joint J v' = tau + d: v_hat = v and d_hat = d after the transient."""
    controller = make(mode=PD_ONLY, disturbance_observer=1, velocity_source=3)
    Phi, Gamma = observer_matrices(H, J)
    x = np.array([0.0, 0.0, -0.02])  # a constant load of -0.02 N.m
    for k in range(3000):
        t = k * H
        controller.q_ref, controller.qd_ref, controller.qdd_ref = 0.1 * math.sin(t), 0.1 * math.cos(t), -0.1 * math.sin(t)
        controller.q, v = x[0], x[1]
        controller.step(H)
        x = Phi @ x + Gamma * controller.tau
    assert controller.velocity == pytest.approx(v, rel=1e-9)
    assert controller.tau == pytest.approx(0.02 - 0.1e-3 * math.sin(2999 * H), abs=2e-5)
    assert abs(controller.tracking_error) < 1e-6  # the load is rejected, no steady error


def test_the_gains_follow_the_step_and_the_bandwidth():
    a, b = make(disturbance_observer=1), make(disturbance_observer=1, disturbance_bandwidth=400.0)
    for c in (a, b):
        c.q = 0.1
        c.step(H)
        c.q = 0.2
        c.step(2 * H)
    assert a._eso_gain == disturbance.gains(200.0, 2 * H, 1e-3)
    assert b._eso_gain == disturbance.gains(400.0, 2 * H, 1e-3)


def test_off_by_default_and_velocity_source_3_needs_it():
    assert ControllerParameters().disturbance_observer == 0
    assert ControllerParameters().disturbance_bandwidth == 200.0
    plain = make()
    drive(plain, steps=5)
    state = plain.get_state()
    assert plain._eso_state is None and not state["eso_started"]
    assert [state[k] for k in ("eso_q_hat", "eso_v_hat", "eso_d_hat", "eso_gain_step")] == [0.0] * 4
    with pytest.raises(ValueError, match=r"velocity_source = 3 is invalid; allowed: 1 or 2 while "
                                         r"disturbance_observer = 0"):
        ControllerParameters(velocity_source=3).validate()
    for bad in (dict(disturbance_observer=2), dict(disturbance_bandwidth=0.0), dict(velocity_source=4)):
        with pytest.raises(ValueError, match="is invalid"):
            ControllerParameters(**bad).validate()


def test_the_state_carries_the_observer_bit_for_bit():
    a = make(disturbance_observer=1, velocity_source=3)
    drive(a, steps=50)
    saved = a.get_state()
    assert saved["eso_started"] is True and saved["eso_gain_step"] == H
    assert (saved["eso_q_hat"], saved["eso_v_hat"], saved["eso_d_hat"]) == a._eso_state
    rest_a = drive(a, steps=50)
    b = make(disturbance_observer=1, velocity_source=3)
    b.set_state(saved)
    assert b._eso_gain == disturbance.gains(200.0, H, 1e-3)
    assert drive(b, steps=50) == rest_a
    fresh = make(disturbance_observer=1)
    fresh.set_state(make(disturbance_observer=1).get_state())
    assert fresh._eso_state is None and fresh._eso_gain_step == 0.0


def test_an_overflowing_observer_is_refused_and_leaves_the_controller_as_it_was():
    c = make(disturbance_observer=1, disturbance_bandwidth=1e200, J=1e-300)
    c.q = 0.0
    c.step(H)
    c.q = 1e100
    before = c.get_state()
    with pytest.raises(FloatingPointError):
        c.step(H)
    assert c.get_state() == before
