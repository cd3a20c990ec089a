"""Local stability of the observer-compensator error dynamics (docs/method.md#stability).

With ``z_tilde = z - z_hat`` and the plant equal to the local model, the error
state ``E = [z_tilde, e, e']`` obeys ``E' = A E`` with

    A = [[alpha, -lambda L, -L], [0, 0, 1], [sigma0/J, -K lambda/J, -K/J]]

and characteristic polynomial

    p(s) = s^3 + (K/J - alpha) s^2 + (K lambda/J - alpha K/J + sigma0 L/J) s
           + (-alpha K lambda/J + sigma0 lambda L/J).

Between two rules the frozen-velocity matrix uses the blended pole and gain
``alpha(v), L(v)``; the paper's eq. 12 keeps one rule's ``alpha_i`` with the
blended gain. :func:`schedule_report` checks either on a velocity grid. Frozen-
velocity analysis is the paper's local design criterion, not a proof for the
time-varying system.

Pure Python (no numpy) so that design checks run anywhere the controller runs;
the tests cross-check the poles with ``numpy.linalg.eigvals``.
"""
import cmath
import math

from .fuzzy import scheduled
from .parameters import FUZZY_MODEL

__all__ = [
    "error_dynamics_matrix",
    "characteristic_polynomial",
    "cubic_roots",
    "error_poles",
    "damping_ratio",
    "pole_summary",
    "schedule_report",
]


def error_dynamics_matrix(alpha, L, J, K, lambda_, sigma0):
    """Error matrix ``A`` of ``E' = A E``, ``E = [z_tilde, e, e']``, as nested lists.

    Parameters
    ----------
    alpha : float
        Local model pole [1/s].
    L : float
        Injection gain [1].
    J : float
        Inertia [kg.m2].
    K : float
        Gain on the filtered error [N.m.s/rad].
    lambda_ : float
        Error filter corner [1/s].
    sigma0 : float
        Bristle stiffness [N.m/rad].
    """
    return [[alpha, -lambda_ * L, -L],
            [0.0, 0.0, 1.0],
            [sigma0 / J, -K * lambda_ / J, -K / J]]


def characteristic_polynomial(alpha, L, J, K, lambda_, sigma0):
    """Coefficients ``(a2, a1, a0)`` of ``p(s) = s^3 + a2 s^2 + a1 s + a0`` for ``A``."""
    a2 = K / J - alpha
    a1 = K * lambda_ / J - alpha * K / J + sigma0 * L / J
    a0 = -alpha * K * lambda_ / J + sigma0 * lambda_ * L / J
    return a2, a1, a0


def _cubic(s, a2, a1, a0):
    return ((s + a2) * s + a1) * s + a0


def _cubic_slope(s, a2, a1):
    return (3.0 * s + 2.0 * a2) * s + a1


def _polish(s, a2, a1, a0):
    # Newton steps on the undeflated cubic remove deflation round-off; a step
    # is kept only if it lowers the residual (near a double root the slope
    # vanishes and a raw Newton step can jump far away).
    residual = abs(_cubic(s, a2, a1, a0))
    for _ in range(8):
        slope = _cubic_slope(s, a2, a1)
        if slope == 0:
            break
        candidate = s - _cubic(s, a2, a1, a0) / slope
        candidate_residual = abs(_cubic(candidate, a2, a1, a0))
        if not candidate_residual < residual:
            break
        s, residual = candidate, candidate_residual
    return s


def cubic_roots(a2, a1, a0):
    """Roots of the monic real cubic ``s^3 + a2 s^2 + a1 s + a0``.

    A real root is bracketed inside the Cauchy bound and bisected, the
    remaining quadratic factor is solved in closed form, and every root is
    polished by Newton steps on the cubic.

    Returns
    -------
    list of complex
        Three roots, sorted by real part (largest first).
    """
    bound = 1.0 + max(abs(a2), abs(a1), abs(a0))
    lo, hi = -bound, bound
    for _ in range(2000):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if _cubic(mid, a2, a1, a0) > 0.0:
            hi = mid
        else:
            lo = mid
    real_root = _polish(0.5 * (lo + hi), a2, a1, a0)
    b1 = a2 + real_root
    # The constant term of the quadratic factor is the product of its roots:
    # -a0 / real_root has no cancellation at any scale, while a1 + real_root * b1
    # loses the digits of a pair much smaller than real_root (roots -1, 1e-9 and
    # 2e-9 came out 30 % wrong). The latter serves only at a root s = 0 (a0 = 0).
    if real_root != 0.0:
        b0 = -a0 / real_root
    else:
        b0 = a1
    disc = cmath.sqrt(b1 * b1 - 4.0 * b0)
    # Citardauq form avoids cancellation in the smaller root.
    big = -0.5 * (b1 + (disc if b1 >= 0 else -disc))
    if big == 0:
        pair = [0j, 0j]
    else:
        pair = [big, b0 / big]
    roots = [complex(real_root, 0.0)]
    for s in pair:
        s = _polish(complex(s), a2, a1, a0)
        roots.append(s)
    roots.sort(key=lambda s: s.real, reverse=True)
    return roots


def error_poles(alpha, L, J, K, lambda_, sigma0):
    """Eigenvalues of ``A`` [1/s], sorted by real part (largest first)."""
    return cubic_roots(*characteristic_polynomial(alpha, L, J, K, lambda_, sigma0))


def damping_ratio(s):
    """Damping ``-Re(s) / |s|`` of a pole (1 for a stable real pole, 0 at ``s = 0``)."""
    magnitude = abs(s)
    if magnitude == 0.0:
        return 0.0
    return -s.real / magnitude


def pole_summary(alpha, L, J, K, lambda_, sigma0):
    """Minimum damping and slowest decay rate of ``A``.

    Returns
    -------
    min_damping : float
        Smallest ``-Re(s)/|s|`` over the three poles (negative if unstable).
    slowest_rate : float
        ``-max Re(s)`` [1/s]: the decay rate of the slowest mode (<= 0 if not
        asymptotically stable).
    """
    poles = error_poles(alpha, L, J, K, lambda_, sigma0)
    return min(damping_ratio(s) for s in poles), -poles[0].real


def schedule_report(parameters, points_per_interval=400, mode=None, paper_eq12=False):
    """Frozen-velocity stability check of a rule schedule over the whole rule range.

    Every rule, and on each interval ``[v_i, v_{i+1}]`` a uniform grid of
    ``points_per_interval`` velocities, is checked with the frozen-velocity
    error matrix ``A(alpha(v), L(v))``: plant model and observer share the
    blended pole ``alpha(v)``, so this is the error dynamics at velocity ``v``.
    With ``paper_eq12=True`` the grid is checked instead with the literal
    eq.-12 matrices ``A(alpha_i, L(v))`` and ``A(alpha_{i+1}, L(v))``, which
    pair one rule's pole with the blended gain (a pairing that does not occur
    in the loop; it is stable for every ``L >= 0`` by Routh-Hurwitz, but its
    damping is low wherever a slow rule meets a large gain).

    Parameters
    ----------
    parameters : ControllerParameters
        Uses ``J, K, lambda_, sigma0, n_rules, rule_velocity, rule_alpha`` and
        ``rule_gain`` (zero gains in ``mode`` 2).
    points_per_interval : int
        Grid points per rule interval (end points included).
    mode : int or None
        Controller mode to analyse; default ``parameters.mode``. Mode 2 uses
        ``L = 0``.
    paper_eq12 : bool
        Check the literal eq.-12 pairings instead of the blended matrix.

    Returns
    -------
    dict
        ``min_damping``, ``v_min_damping`` [rad/s], ``slowest_rate`` [1/s] (the
        smallest decay rate over the grid), ``v_slowest`` [rad/s], ``stable``
        (all poles with negative real part), and ``per_rule``: a list of
        ``(v_i, alpha_i, L_i, min_damping, slowest_rate)``.
    """
    p = parameters
    n = p.n_rules
    mode = p.mode if mode is None else mode
    velocities = list(p.rule_velocity[:n])
    alphas = list(p.rule_alpha[:n])
    gains = [0.0] * n if mode == FUZZY_MODEL else list(p.rule_gain[:n])
    args = (p.J, p.K, p.lambda_, p.sigma0)
    worst_damping, v_damping = math.inf, None
    worst_rate, v_rate = math.inf, None
    per_rule = []
    for i in range(n):
        damping, rate = pole_summary(alphas[i], gains[i], *args)
        per_rule.append((velocities[i], alphas[i], gains[i], damping, rate))
    for i in range(n - 1):
        for j in range(points_per_interval):
            v = velocities[i] + (velocities[i + 1] - velocities[i]) * j / (points_per_interval - 1)
            gain = scheduled(v, gains, velocities, n)
            candidates = (alphas[i], alphas[i + 1]) if paper_eq12 else (scheduled(v, alphas, velocities, n),)
            for alpha in candidates:
                damping, rate = pole_summary(alpha, gain, *args)
                if damping < worst_damping:
                    worst_damping, v_damping = damping, v
                if rate < worst_rate:
                    worst_rate, v_rate = rate, v
    return {
        "min_damping": worst_damping,
        "v_min_damping": v_damping,
        "slowest_rate": worst_rate,
        "v_slowest": v_rate,
        "stable": worst_rate > 0.0,
        "per_rule": per_rule,
    }
