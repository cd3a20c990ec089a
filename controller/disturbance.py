"""Extended-state observer (ESO) of the lumped disturbance torque (docs/method.md#disturbance-estimate).

The joint model of the controller is

    J v' = tau - F_hat + d,      q' = v,      d' = 0

with ``F_hat`` the friction estimate of the controller's mode (0 in mode 1) and
``d`` [N.m] everything that model does not explain: the friction the rules
miss, a load, an inertia error. The observer's state is ``(q_hat, v_hat,
d_hat)`` [rad, rad/s, N.m]. At every sample it is corrected with the position
innovation ``q - q_hat`` (:func:`correct`), the controller subtracts ``d_hat``
from its torque, and the state is predicted over the hold interval with the
torque actually applied (after ``tau_max``) by the exact zero-order-hold
solution of the model (:func:`predict`). The three error poles of the sampled
observer are placed together at ``z = exp(-omega h)`` (:func:`gains`).

Pure functions, state in and state out; standard library only: this module
runs inside the controller FMU.
"""
import math

__all__ = ["gains", "start", "correct", "predict"]


def gains(bandwidth, h, J):
    """Correction gains ``(l_q, l_v, l_d)`` for a triple observer pole at ``-bandwidth``.

    The sampled observer's estimation error after a correction obeys
    ``x_err(k+1) = Phi (I - l C) x_err(k)`` with ``C = [1, 0, 0]``; the gains
    make its characteristic polynomial ``(z - p)^3``, ``p = exp(-bandwidth h)``
    (docs/method.md#disturbance-estimate). With ``c = 1 - p``:

        l_q = 1 - p^3,   l_v = (3 c^2 - 1.5 c^3) / h,   l_d = J c^3 / h^2

    Parameters
    ----------
    bandwidth : float
        Observer bandwidth ``omega`` [rad/s], > 0.
    h : float
        Sample period [s], > 0.
    J : float
        Inertia of the controller's model [kg.m2].

    Returns
    -------
    tuple of float
        ``l_q`` [1], ``l_v`` [1/s], ``l_d`` [N.m/rad].
    """
    c = -math.expm1(-bandwidth * h)  # 1 - p without cancellation
    p = 1.0 - c
    return 1.0 - p * p * p, (3.0 * c * c - 1.5 * c * c * c) / h, J * c * c * c / (h * h)


def start(q):
    """Initial state at the first sample: the position read, at rest, no disturbance."""
    return (q, 0.0, 0.0)


def correct(state, q, gain):
    """The state corrected with the position sample ``q`` [rad] (``gain`` from :func:`gains`)."""
    q_hat, v_hat, d_hat = state
    innovation = q - q_hat
    return (q_hat + gain[0] * innovation, v_hat + gain[1] * innovation, d_hat + gain[2] * innovation)


def predict(state, tau, friction, h, J):
    """The state one hold interval ``h`` [s] later, exact for a held torque.

    Parameters
    ----------
    state : tuple of float
        Corrected ``(q_hat, v_hat, d_hat)`` [rad, rad/s, N.m] at the sample.
    tau : float
        Torque applied over the interval (after the saturation) [N.m].
    friction : float
        Friction estimate ``F_hat`` of the mode, held over the interval [N.m].
    h : float
        Hold interval [s].
    J : float
        Inertia of the controller's model [kg.m2].
    """
    q_hat, v_hat, d_hat = state
    acceleration = (tau - friction + d_hat) / J
    return (q_hat + h * v_hat + 0.5 * h * h * acceleration, v_hat + h * acceleration, d_hat)
