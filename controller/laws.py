"""Continuous-time laws of the controller as pure functions (docs/method.md#observer-and-control).

Vocabulary (paper, signs as in docs/method.md#observer-and-control):

* tracking error ``e = q_r - q`` [rad], filtered error ``r = e' + lambda e`` [rad/s];
* fuzzy observer ``z_hat' = alpha(v) z_hat + v + L(v) r`` with the scheduled
  local pole ``alpha(v) = sum mu_i alpha_i`` [1/s] and injection gain
  ``L(v) = sum mu_i L_i`` [1] (positive ``L`` stabilizes);
* control ``tau = J q_r'' + K r + sigma0 z_hat + d0 v`` [N.m];
* baselines: static Stribeck feed-forward ``F_ss(v) = sgn(v) g(v) + sigma2 v`` and
  the LuGre observer of Canudas de Wit et al. (1995)
  ``z_hat' = v - sigma0 |v| z_hat / g(v) + k r``.

The sampled controller (:mod:`servo_cosim.controller.core`) advances every first-order
state by the zero-order-hold solution of ``x' = a x + u`` for frozen ``a``
and ``u``, written out inline in its step; :func:`exact_linear_step` is the
same solution as a function, and these functions are what a test closes a
continuous-time loop with.

Standard library only: this module runs inside the controller FMU.
"""
import math

from ..common.stribeck import stribeck_level
from .fuzzy import scheduled

__all__ = [
    "filtered_error",
    "observer_rate",
    "control_torque",
    "stribeck_level",
    "static_friction",
    "lugre_observer_rate",
    "lugre_friction_estimate",
    "exact_linear_step",
    "zoh_gain",
    "ramp_weight",
    "ramp_filter_step",
]


def filtered_error(e, e_dot, lambda_):
    """Filtered tracking error ``r = e' + lambda e`` [rad/s].

    Parameters
    ----------
    e : float
        Tracking error ``q_r - q`` [rad].
    e_dot : float
        Its derivative ``q_r' - v`` [rad/s].
    lambda_ : float
        Error filter corner ``lambda`` [1/s].
    """
    return e_dot + lambda_ * e


def observer_rate(z_hat, v, r, rule_velocity, rule_alpha, rule_gain, n):
    """Rate of the fuzzy friction observer, ``z_hat' = alpha(v) z_hat + v + L(v) r``.

    Parameters
    ----------
    z_hat : float
        Estimated friction (bristle) state [rad].
    v : float
        Joint velocity used for scheduling and as model input [rad/s].
    r : float
        Filtered tracking error [rad/s].
    rule_velocity, rule_alpha, rule_gain : sequence of float
        Rule velocities [rad/s], local poles ``alpha_i`` [1/s] and injection
        gains ``L_i`` [1]; first ``n`` entries used.
    n : int
        Number of rules.

    Returns
    -------
    float
        ``z_hat'`` [rad/s].
    """
    alpha = scheduled(v, rule_alpha, rule_velocity, n)
    gain = scheduled(v, rule_gain, rule_velocity, n)
    return alpha * z_hat + v + gain * r


def control_torque(qdd_ref, r, z_hat, v, J, K, sigma0, d0):
    """Observer-compensator torque ``tau = J q_r'' + K r + sigma0 z_hat + d0 v`` [N.m].

    Parameters
    ----------
    qdd_ref : float
        Reference acceleration [rad/s2].
    r : float
        Filtered tracking error [rad/s].
    z_hat : float
        Estimated friction state [rad].
    v : float
        Joint velocity [rad/s].
    J : float
        Inertia [kg.m2].
    K : float
        Gain on ``r`` [N.m.s/rad].
    sigma0 : float
        Bristle stiffness [N.m/rad].
    d0 : float
        Viscous coefficient of the local model [N.m.s/rad].
    """
    return J * qdd_ref + K * r + sigma0 * z_hat + d0 * v


def static_friction(v, Fc_pos, Fs_pos, Fc_neg, Fs_neg, vs, delta, sigma2):
    """Static friction map ``F_ss(v) = sgn(v) g(v) + sigma2 v`` [N.m], ``sgn(0) = 0``."""
    if v > 0.0:
        sign = 1.0
    elif v < 0.0:
        sign = -1.0
    else:
        return 0.0
    return sign * stribeck_level(v, Fc_pos, Fs_pos, Fc_neg, Fs_neg, vs, delta) + sigma2 * v


def lugre_observer_rate(z_hat, v, r, sigma0, g, k):
    """Canudas de Wit (1995) observer rate ``z_hat' = v - sigma0 |v| z_hat / g + k r``.

    Parameters
    ----------
    z_hat : float
        Estimated bristle state [rad].
    v : float
        Joint velocity [rad/s].
    r : float
        Filtered tracking error [rad/s].
    sigma0 : float
        Bristle stiffness [N.m/rad].
    g : float
        Stribeck level ``g(v)`` [N.m], > 0.
    k : float
        Fixed observer gain [1].
    """
    return v - sigma0 * abs(v) * z_hat / g + k * r


def lugre_friction_estimate(z_hat, z_hat_rate, v, sigma0, sigma1, sigma2):
    """LuGre friction estimate ``sigma0 z_hat + sigma1 z_hat' + sigma2 v`` [N.m]."""
    return sigma0 * z_hat + sigma1 * z_hat_rate + sigma2 * v


def zoh_gain(a, h):
    """Input gain ``(exp(a h) - 1) / a`` of the exact step of ``x' = a x + u`` [s].

    Uses ``expm1`` so that tiny ``a h`` keeps full precision; the limit ``h`` is
    returned when ``a h == 0``.
    """
    ah = a * h
    if ah == 0.0:
        return h
    return math.expm1(ah) / a


def exact_linear_step(x, a, u, h):
    """Exact solution of ``x' = a x + u`` after ``h`` for frozen ``a`` and ``u``.

    ``x(h) = exp(a h) x + (exp(a h) - 1) / a * u``, limit ``x + h u`` at ``a = 0``.
    Stable for any ``a h <= 0`` (forward Euler is not once ``|a| h > 2``; the
    paper's rules reach ``|alpha| h = 65`` at 1 kHz).

    Parameters
    ----------
    x : float
        State at the start of the step.
    a : float
        Frozen pole [1/s].
    u : float
        Frozen input (units of ``x`` per second).
    h : float
        Step [s], >= 0.
    """
    return math.exp(a * h) * x + zoh_gain(a, h) * u


def ramp_weight(x):
    """``(exp(x) - 1 - x) / x^2`` without cancellation (1/2 at ``x = 0``).

    Times ``h`` it is both the weight of the input slope in the exact step of
    ``z' = a z + u`` for ``u`` linear over the step (``x = a h``), and the
    weight of ``u`` in the mean of ``z`` over a step with frozen ``u``.
    """
    if -1e-3 < x < 1e-3:
        return 0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (1.0 / 120.0)))
    return (math.expm1(x) - x) / (x * x)


def ramp_filter_step(x, q0, q1, wc, h):
    """Advance the low-pass state of the velocity differentiator over one sample.

    The differentiator is ``v_f = wc (q - x)`` with ``x' = wc (q - x)``, i.e.
    ``v_f = wc s / (s + wc) q``. The step is exact for a position that varies
    linearly from ``q0`` to ``q1`` over ``h`` (first-order hold, ramp
    invariant), so a constant velocity is reproduced exactly in steady state.

    Parameters
    ----------
    x : float
        Low-pass state at the previous sample [rad].
    q0, q1 : float
        Position at the previous and at the current sample [rad].
    wc : float
        Cutoff [rad/s], > 0.
    h : float
        Time between the samples [s], > 0.

    Returns
    -------
    float
        Low-pass state at the current sample [rad].
    """
    y = wc * h
    # exp(-y) - 1 and 1 - (1 - exp(-y)) / y without cancellation for small y.
    return x + math.expm1(-y) * (x - q0) + (q1 - q0) * y * ramp_weight(-y)
