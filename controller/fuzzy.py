"""Takagi-Sugeno rule base over velocity: memberships, scheduling, local models.

The paper (Mostefai et al., section 2; docs/method.md#fuzzy-friction-model)
describes friction by ``n`` local linear models, one per rule velocity ``v_i`` (rad/s). The rule
memberships ``mu_i(v)`` are triangles peaking (value 1) at ``v_i`` and reaching
0 at the neighbouring rule velocities; the first and the last saturate at 1
beyond the outer rule velocities. They sum to one, so the centre-average
defuzzified value of any rule quantity ``x_i`` is the linear interpolation of
``x_i`` between the two neighbouring rules (held constant outside).

Standard library only: this module runs inside the controller FMU.
"""
from bisect import bisect_right
import math

__all__ = [
    "PAPER_RULE_VELOCITY",
    "PAPER_FRICTION_LEVEL",
    "rule_interval",
    "memberships",
    "scheduled",
    "alphas_from_levels",
]

#: Rule velocities of the paper's appendix A [rad/s].
PAPER_RULE_VELOCITY = (-1.0, -0.2, -0.002, 0.0, 0.002, 0.2, 1.0)

#: Friction levels F_i [N.m] at the paper's rule velocities, Stribeck part only
#: (viscous d0 |v| excluded): the paper's 0.02, 0.08, 0.06, 0.015 at -0.2,
#: -0.002, +0.002, +0.2 rad/s, the Coulomb levels 0.02 / 0.015 at -1 / +1 rad/s,
#: and 0 at v = 0 (unused there: alpha = 0 at v = 0). They equal g(v_i) of the
#: default true plant (Fc_pos 0.015, Fs_pos 0.06, Fc_neg 0.02, Fs_neg 0.08,
#: vs 0.02, delta 2) to better than 1 %.
PAPER_FRICTION_LEVEL = (0.02, 0.02, 0.08, 0.0, 0.06, 0.015, 0.015)


def rule_interval(v, rule_velocity, n):
    """Locate velocity ``v`` between two neighbouring rules.

    Parameters
    ----------
    v : float
        Joint velocity [rad/s].
    rule_velocity : sequence of float
        Strictly increasing rule velocities [rad/s]; only the first ``n`` are used.
    n : int
        Number of rules (>= 2).

    Returns
    -------
    k : int
        Index of the left rule of the interval, ``0 <= k <= n - 2``.
    w : float
        Weight of the right rule, ``mu_{k+1}(v)``, in ``[0, 1]``; the left rule
        has ``mu_k(v) = 1 - w``; every other membership is 0.
    """
    k = bisect_right(rule_velocity, v, 0, n) - 1
    if k < 0:
        return 0, 0.0
    if k >= n - 1:
        return n - 2, 1.0
    v_left = rule_velocity[k]
    return k, (v - v_left) / (rule_velocity[k + 1] - v_left)


def memberships(v, rule_velocity, n):
    """Triangular rule memberships ``mu_i(v)``, i = 1..n.

    Parameters
    ----------
    v : float
        Joint velocity [rad/s].
    rule_velocity : sequence of float
        Strictly increasing rule velocities ``v_i`` [rad/s] (first ``n`` used).
    n : int
        Number of rules (>= 2).

    Returns
    -------
    list of float
        ``n`` memberships in ``[0, 1]`` summing to 1; at most two are nonzero;
        ``mu_i(v_i) = 1`` exactly; ``mu_1 = 1`` for ``v <= v_1`` and
        ``mu_n = 1`` for ``v >= v_n``.
    """
    mu = [0.0] * n
    k, w = rule_interval(v, rule_velocity, n)
    mu[k] = 1.0 - w
    mu[k + 1] = w
    return mu


def scheduled(v, values, rule_velocity, n):
    """Centre-average (fuzzy-blended) value ``sum_i mu_i(v) values_i``.

    Parameters
    ----------
    v : float
        Joint velocity [rad/s].
    values : sequence of float
        Rule quantity ``x_i`` (e.g. ``rule_alpha`` [1/s] or injection gain ``L_i`` [1]).
    rule_velocity : sequence of float
        Strictly increasing rule velocities [rad/s].
    n : int
        Number of rules.

    Returns
    -------
    float
        Linear interpolation of ``values`` between the neighbouring rules of ``v``,
        held constant beyond the outer rules.
    """
    k, w = rule_interval(v, rule_velocity, n)
    left = values[k]
    return left + w * (values[k + 1] - left)


def alphas_from_levels(rule_velocity, friction_level, sigma0):
    """Local model poles ``alpha_i`` from identified friction levels.

    In steady sliding at ``v_i`` the local model ``z' = alpha_i z + v`` settles
    at ``z = -v_i / alpha_i`` and produces ``F = sigma0 z + d0 v_i``, so its
    Stribeck (non-viscous) level is ``sigma0 |v_i| / |alpha_i|``. Hence

        alpha_i = -sigma0 |v_i| / F_i,

    with ``F_i`` the level *excluding* the viscous part ``d0 |v_i|`` (the paper's
    appendix levels read this way: they match g(v_i) of the default plant).
    With the total level ``F_total = F_i + d0 |v_i|`` this is
    ``-sigma0 |v_i| / (F_total - d0 |v_i|)`` (docs/method.md#parameter-reading).

    Parameters
    ----------
    rule_velocity : sequence of float
        Rule velocities ``v_i`` [rad/s].
    friction_level : sequence of float
        Stribeck friction level magnitude ``F_i`` [N.m] at each ``v_i``; must be
        > 0 where ``v_i != 0`` (ignored where ``v_i == 0``).
    sigma0 : float
        Bristle stiffness [N.m/rad], > 0.

    Returns
    -------
    list of float
        ``alpha_i`` [1/s], ``<= 0``; exactly 0 where ``v_i == 0``.

    Raises
    ------
    ValueError
        If the lengths differ, ``sigma0 <= 0`` or a level needed is not > 0.
    """
    if len(rule_velocity) != len(friction_level):
        raise ValueError("rule_velocity and friction_level must have the same length "
                         f"(got {len(rule_velocity)} and {len(friction_level)})")
    if not (sigma0 > 0.0 and math.isfinite(sigma0)):
        raise ValueError(f"sigma0 = {sigma0!r} is invalid: must be finite and > 0")
    alphas = []
    for i, (v, level) in enumerate(zip(rule_velocity, friction_level)):
        if v == 0.0:
            alphas.append(0.0)
            continue
        if not (level > 0.0 and math.isfinite(level)):
            raise ValueError(f"friction_level[{i + 1}] = {level!r} at rule velocity {v!r} rad/s "
                             "is invalid: must be finite and > 0")
        alphas.append(-sigma0 * abs(v) / level)
    return alphas
