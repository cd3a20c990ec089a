"""Continuous-time closed loop (scipy, no sampling) of the mode-3 law around its own TS model.

Plant: J q'' = tau - sigma0 z - d0 q',  z' = alpha(q') z + q'  (the controller's
own Takagi-Sugeno friction model), controller: the pure functions of
servo_cosim.controller.laws. With the true initial state the tracking error must stay at
round-off level; from a wrong z_hat the error state must decay as the
eigenvalues of A predict.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from servo_cosim.controller import ControllerParameters, control_torque, filtered_error, observer_rate, scheduled
from servo_cosim.controller.stability import error_dynamics_matrix
from servo_cosim.controller.trajectory import paper_profile

P = ControllerParameters()
N = P.n_rules


def closed_loop_rhs(reference):
    """RHS of [q, v, z, z_hat] for the continuous mode-3 loop; ``reference(t) -> (q_r, qd_r, qdd_r)``."""
    def rhs(t, x):
        q, v, z, z_hat = x
        q_r, qd_r, qdd_r = reference(t)
        r = filtered_error(q_r - q, qd_r - v, P.lambda_)
        tau = control_torque(qdd_r, r, z_hat, v, P.J, P.K, P.sigma0, P.d0)
        alpha = scheduled(v, P.rule_alpha, P.rule_velocity, N)
        return [v,
                (tau - P.sigma0 * z - P.d0 * v) / P.J,
                alpha * z + v,
                observer_rate(z_hat, v, r, P.rule_velocity, P.rule_alpha, P.rule_gain, N)]
    return rhs


def test_exact_tracking_from_true_initial_state():
    # A window of eq. 13 where the envelope is large: speeds up to 0.6 rad/s
    # and two velocity reversals, so every rule interval is crossed.
    reference = lambda t: paper_profile(t, 1.0, 0.1, 10.0)
    t0, t1 = 21.0, 29.0
    q0, qd0, _ = reference(t0)
    z0 = 1e-5  # any bristle state, known to the observer: z_hat0 = z0
    x0 = [q0, qd0, z0, z0]
    t_eval = np.linspace(t0, t1, 4001)
    sol = solve_ivp(closed_loop_rhs(reference), (t0, t1), x0, method="Radau", t_eval=t_eval,
                    rtol=1e-10, atol=[1e-13, 1e-12, 1e-15, 1e-15])
    assert sol.success
    q_ref = np.array([reference(t)[0] for t in sol.t])
    error = q_ref - sol.y[0]
    assert np.max(np.abs(sol.y[1])) > 0.5
    assert np.count_nonzero(np.diff(np.sign(sol.y[1]))) >= 2
    assert np.max(np.abs(error)) < 1e-8
    assert np.max(np.abs(sol.y[2] - sol.y[3])) < 1e-10


def test_wrong_initial_estimate_decays_at_the_predicted_rate():
    # Hold the joint at a constant velocity reference inside the rule interval
    # [0, 0.002] rad/s, where alpha(v) is slow and the injection gain matters.
    v0 = 0.001
    alpha0 = scheduled(v0, P.rule_alpha, P.rule_velocity, N)
    gain0 = scheduled(v0, P.rule_gain, P.rule_velocity, N)
    z_ss = -v0 / alpha0
    delta = 1e-9  # small enough that v stays within 2 % of v0 (A frozen at v0)
    reference = lambda t: (v0 * t, v0, 0.0)
    x0 = [0.0, v0, z_ss, z_ss - delta]
    t_end = 0.3
    t_eval = np.linspace(0.0, t_end, 301)
    sol = solve_ivp(closed_loop_rhs(reference), (0.0, t_end), x0, method="Radau", t_eval=t_eval,
                    rtol=1e-12, atol=[1e-18, 1e-16, 1e-21, 1e-21])
    assert sol.success
    z_tilde = sol.y[2] - sol.y[3]
    e = v0 * sol.t - sol.y[0]
    e_dot = v0 - sol.y[1]
    assert np.max(np.abs(e_dot)) < 0.02 * v0

    A = np.array(error_dynamics_matrix(alpha0, gain0, P.J, P.K, P.lambda_, P.sigma0))
    eigenvalues = np.linalg.eigvals(A)
    slowest = eigenvalues[np.argmax(eigenvalues.real)]
    assert abs(slowest.imag) < 1e-9  # a real slowest pole at this operating point
    # Whole trajectory against the linear prediction E(t) = expm(A t) E(0).
    E0 = np.array([delta, 0.0, 0.0])
    predicted = np.array([expm(A * t) @ E0 for t in sol.t])
    assert np.max(np.abs(z_tilde - predicted[:, 0])) < 0.02 * delta
    assert np.max(np.abs(e - predicted[:, 1])) < 0.02 * np.max(np.abs(predicted[:, 1])) + 1e-20
    # Late decay rate: log-slope of |z_tilde| once the faster modes have died out.
    window = (sol.t >= 0.15) & (sol.t <= t_end)
    rate = -np.polyfit(sol.t[window], np.log(np.abs(z_tilde[window])), 1)[0]
    assert rate == pytest.approx(-slowest.real, rel=0.02, abs=0)
