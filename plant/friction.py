"""Friction laws of the joint as pure functions of state and input (docs/method.md#plant).

Sign convention: the joint obeys ``J q'' = tau + tau_load - F``; ``F`` is the friction
torque [N.m], positive when it opposes a positive velocity. ``v = q'`` [rad/s].
The applied torque ``tau_app = tau + tau_load`` [N.m] is held constant over a
communication step.

Stribeck curve (asymmetric: each direction of motion has its own levels)::

    g(v) = Fc + (Fs - Fc) exp(-|v / vs|^delta),   Fc, Fs = Fc_pos, Fs_pos if v >= 0
                                                          Fc_neg, Fs_neg if v <  0

All levels are magnitudes [N.m]; g(v) > 0 is the sliding friction without the
viscous part (:mod:`servo_cosim.common.stribeck`, shared with the controller).

Laws (``friction_model``; each has its entry in the registry :mod:`servo_cosim.plant.laws`):

1. static: ``F_ss(v) = sgn(v) g(v) + sigma2 v`` with a Karnopp stick band
   (stuck while |v| < Dv and |tau_app| <= the break-away level of the side
   tau_app pushes to; while stuck F = tau_app and v = 0). The hybrid logic
   lives in :mod:`servo_cosim.plant.integrator`.
2. Dahl: ``z' = v - sigma0 |v| z / Fc``, ``F = sigma0 z + sigma2 v`` (Fc of the sign of v).
3. LuGre: ``z' = v - sigma0 |v| z / g(v)``, ``F = sigma0 z + sigma1 z' + sigma2 v``.
4. local Takagi-Sugeno (the paper's eq. 2-6): ``z' = alpha(v) z + v``,
   ``F = sigma0 z + d0 v`` with ``alpha(v) = sum_i mu_i(v) alpha_i`` (linear
   interpolation of the rule eigenvalues between neighbouring rule velocities,
   constant beyond the outer rules) and ``d0 = sigma2``. Steady sliding gives
   ``F = -sigma0 v / alpha(v) + d0 v``. The default rules are the paper's seven
   velocities with ``alpha_i = -sigma0 |v_i| / g(v_i)`` of the default Stribeck curve
   (alpha = 0 at v = 0): the paper's identified levels F_i are read as Stribeck
   levels that exclude the viscous part, so sliding at v_i gives ``g(v_i) + d0 v_i``.
5. GMS (generalized Maxwell-slip): elements with forces F_i; sticking
   ``F_i' = k_i v``, slipping ``F_i' = sgn(v) C (a_i - F_i / s(v))`` with the signed
   Stribeck curve ``s(v) = sgn(v) g(v)``;
   ``F = sum F_i + sigma2 v``.

The bristle laws (2-4) share the form ``z' = v + r(v) z`` with a bristle rate
``r(v) <= 0`` [1/s]; their ``*_rates`` functions return the joint's right-hand side
and its analytic Jacobian, which the Rosenbrock integrator needs.

Standard library only: this module runs inside the FMU.
"""
import math

from ..common.stribeck import stribeck_level, stribeck_level_and_slope  # noqa: F401 (part of this module's API)


def stribeck_level_of(v, p):
    """Stribeck level g(v) [N.m] with the levels of parameters ``p`` (a JointParameters)."""
    return stribeck_level(v, p.Fc_pos, p.Fs_pos, p.Fc_neg, p.Fs_neg, p.vs, p.stribeck_exponent)


# ---------------------------------------------------------------------------
# Static law (Coulomb + viscous + Stribeck, Karnopp stick band)
# ---------------------------------------------------------------------------

def stribeck_level_and_slope_on_side(v, side, p):
    """g and dg/dv [N.m, N.m.s/rad] with the levels of ``side`` (+1 / -1) whatever the sign of v.

    Used while sliding in a known direction, so that a Rosenbrock stage that overshoots
    v = 0 before the switch event still sees a smooth right-hand side.
    """
    if side > 0:
        fc, dfs = p.Fc_pos, p.Fs_pos - p.Fc_pos
    else:
        fc, dfs = p.Fc_neg, p.Fs_neg - p.Fc_neg
    x = abs(v) / p.vs
    if x == 0.0:
        return fc + dfs, 0.0
    xd = x ** p.stribeck_exponent
    e = dfs * math.exp(-xd)
    slope = -e * p.stribeck_exponent * xd / (x * p.vs)
    return fc + e, (slope if v > 0.0 else -slope)


def breakaway_holds(tau_app, p):
    """True when tau_app cannot break the joint loose: |tau_app| <= Fs of the side it pushes to."""
    return abs(tau_app) <= (p.Fs_pos if tau_app >= 0.0 else p.Fs_neg)


def static_friction(v, stuck, direction, tau_app, p):
    """Friction torque [N.m] of the static law.

    Stuck: ``F = tau_app`` (friction balances the applied torque, v = 0). Sliding:
    ``F = s g(v) + sigma2 v`` with s = sgn(v), or the sliding direction at v = 0
    (the instant of break-away, where F = s Fs).
    """
    if stuck:
        return tau_app
    s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else float(direction))
    return s * stribeck_level_and_slope_on_side(v, s, p)[0] + p.sigma2 * v


def static_sliding_rates(v, direction, tau_app, p):
    """v' [rad/s2] and dv'/dv [1/s] of the joint sliding in ``direction`` with the static law.

    ``J v' = tau_app - s g(v) - sigma2 v`` with s = direction (+1 / -1).
    """
    g, dg = stribeck_level_and_slope_on_side(v, direction, p)
    inv_J = 1.0 / p.J
    return (tau_app - direction * g - p.sigma2 * v) * inv_J, -(direction * dg + p.sigma2) * inv_J


# ---------------------------------------------------------------------------
# Bristle laws: z' = v + r(v) z.  Each *_rates returns
#   (v', z', dv'/dv, dv'/dz, dz'/dv, dz'/dz, F)
# for the joint J v' = tau_app - F, as needed by the Rosenbrock integrator.
# ---------------------------------------------------------------------------

def lugre_rates(v, z, tau_app, p):
    """Right-hand side, Jacobian and friction torque of the joint with LuGre friction.

    Parameters
    ----------
    v : float
        Velocity [rad/s].
    z : float
        Bristle deflection [rad].
    tau_app : float
        Applied torque tau + tau_load [N.m].
    p : JointParameters

    Returns
    -------
    tuple of float
        ``(v', z', dv'/dv, dv'/dz, dz'/dv, dz'/dz, F)`` in SI units.
    """
    g, dg = stribeck_level_and_slope(v, p.Fc_pos, p.Fs_pos, p.Fc_neg, p.Fs_neg, p.vs, p.stribeck_exponent)
    a = abs(v)
    rate = p.sigma0 * a / g  # bristle rate d = sigma0 |v| / g(v) [1/s]
    # d rate / dv = sigma0 (sgn(v) g - |v| g') / g^2 ; sgn(0) taken as +1 (right side)
    sgn = 1.0 if v >= 0.0 else -1.0
    drate = p.sigma0 * (sgn * g - a * dg) / (g * g)
    zd = v - rate * z
    dzd_dv = 1.0 - drate * z
    dzd_dz = -rate
    F = p.sigma0 * z + p.sigma1 * zd + p.sigma2 * v
    inv_J = 1.0 / p.J
    return ((tau_app - F) * inv_J, zd,
            -(p.sigma1 * dzd_dv + p.sigma2) * inv_J, -(p.sigma0 + p.sigma1 * dzd_dz) * inv_J,
            dzd_dv, dzd_dz, F)


def dahl_rates(v, z, tau_app, p):
    """Right-hand side, Jacobian and friction torque of the joint with Dahl friction.

    ``z' = v - sigma0 |v| z / Fc``, ``F = sigma0 z + sigma2 v``, with Fc = Fc_pos
    for v >= 0 and Fc_neg for v < 0. Same return layout as :func:`lugre_rates`.
    """
    if v >= 0.0:
        k = p.sigma0 / p.Fc_pos
        rate, drate = k * v, k
    else:
        k = p.sigma0 / p.Fc_neg
        rate, drate = -k * v, -k
    zd = v - rate * z
    F = p.sigma0 * z + p.sigma2 * v
    inv_J = 1.0 / p.J
    return ((tau_app - F) * inv_J, zd, -p.sigma2 * inv_J, -p.sigma0 * inv_J,
            1.0 - drate * z, -rate, F)


def ts_alpha(v, velocities, alphas, n):
    """Blended rule eigenvalue alpha(v) = sum_i mu_i(v) alpha_i [1/s] and d alpha/dv.

    Triangular memberships over strictly increasing rule velocities: mu_i peaks
    at v_i and is zero at the neighbours, the outer ones saturate at 1 beyond the
    outer rules. They sum to one, so alpha(v) is the linear interpolation of the
    alpha_i between neighbouring rules.

    Parameters
    ----------
    v : float
        Velocity [rad/s].
    velocities, alphas : sequence of float
        Rule velocities v_i [rad/s] and eigenvalues alpha_i [1/s] (first n used).
    n : int
        Number of rules.

    Returns
    -------
    (float, float)
        alpha(v) [1/s] and its slope [1/rad]: the right-hand slope at an inner rule
        velocity, 0 at and beyond the outer ones.
    """
    if v <= velocities[0]:
        return alphas[0], 0.0
    if v >= velocities[n - 1]:
        return alphas[n - 1], 0.0
    i = 1
    while v >= velocities[i]:
        i += 1
    v0, v1 = velocities[i - 1], velocities[i]
    slope = (alphas[i] - alphas[i - 1]) / (v1 - v0)
    return alphas[i - 1] + slope * (v - v0), slope


def ts_memberships(v, velocities, n):
    """Memberships mu_1(v)..mu_n(v) of the local TS law (list of n floats summing to 1)."""
    mu = [0.0] * n
    if v <= velocities[0]:
        mu[0] = 1.0
    elif v >= velocities[n - 1]:
        mu[n - 1] = 1.0
    else:
        i = 1
        while v >= velocities[i]:
            i += 1
        w = (v - velocities[i - 1]) / (velocities[i] - velocities[i - 1])
        mu[i - 1], mu[i] = 1.0 - w, w
    return mu


def local_ts_rates(v, z, tau_app, p):
    """Right-hand side, Jacobian and friction torque with the paper's local TS friction.

    ``z' = alpha(v) z + v``, ``F = sigma0 z + d0 v`` with ``d0 = sigma2``.
    Same return layout as :func:`lugre_rates`.
    """
    alpha, dalpha = ts_alpha(v, p.ts_rule_velocity, p.ts_rule_alpha, p.ts_n_rules)
    zd = alpha * z + v
    F = p.sigma0 * z + p.sigma2 * v
    inv_J = 1.0 / p.J
    return ((tau_app - F) * inv_J, zd, -p.sigma2 * inv_J, -p.sigma0 * inv_J,
            1.0 + dalpha * z, alpha, F)



# ---------------------------------------------------------------------------
# GMS (generalized Maxwell-slip)
# ---------------------------------------------------------------------------

def gms_element_rates(v, forces, slipping, p, direction):
    """Element force rates F_i' [N.m/s] of the GMS law and their partial derivatives.

    Parameters
    ----------
    v : float
        Velocity [rad/s].
    forces : sequence of float
        Element forces F_i [N.m].
    slipping : sequence of bool
        Mode of each element (False = sticking).
    p : JointParameters
    direction : float
        sgn(v) to use in the slip law (+1, -1, or 0 at rest): the integrator freezes
        it between reversal events, so that a stage that overshoots v = 0 before the
        event still sees the slip law of the current direction.

    Returns
    -------
    (list, list, list)
        ``F_i'``, ``dF_i'/dv`` and ``dF_i'/dF_i`` for the used elements.
        Sticking: ``F_i' = k_i v``. Slipping: ``F_i' = sgn(v) C (a_i - F_i / s(v))`` with
        the signed Stribeck curve ``s(v) = sgn(v) g(v)`` (Al-Bender's s(v) carries the
        sign of v), i.e. ``C (sgn(v) a_i - F_i / g(v))``: F_i tends to ``a_i sgn(v) g(v)``.
    """
    n = p.gms_n_elements
    g, dg = stribeck_level_and_slope(v, p.Fc_pos, p.Fs_pos, p.Fc_neg, p.Fs_neg, p.vs, p.stribeck_exponent)
    sgn = direction
    C = p.gms_attraction
    inv_g = 1.0 / g
    rates, d_dv, d_dF = [0.0] * n, [0.0] * n, [0.0] * n
    for i in range(n):
        if slipping[i]:
            rates[i] = C * (sgn * p.gms_fraction[i] - forces[i] * inv_g)
            d_dv[i] = C * forces[i] * dg * inv_g * inv_g
            d_dF[i] = -C * inv_g
        else:
            rates[i] = p.gms_stiffness[i] * v
            d_dv[i] = p.gms_stiffness[i]
    return rates, d_dv, d_dF


def gms_slip_margin(v, force, fraction, p):
    """How far a sticking GMS element is from slipping [N.m]; it slips when this reaches 0.

    ``sgn(v) F_i - a_i g(v)``: the element force measured in the direction of
    motion against its share of the Stribeck level. Measuring it in the direction
    of motion (rather than |F_i|) matters with asymmetric levels: an element
    left at ``-a_i Fs_neg`` by a negative slip must stick, not slip, when the
    motion turns positive (whose level Fs_pos is lower).
    """
    if v == 0.0:
        return -fraction * stribeck_level_of(0.0, p)
    sgn = 1.0 if v > 0.0 else -1.0
    return sgn * force - fraction * stribeck_level_of(v, p)
