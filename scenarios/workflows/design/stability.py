"""Local stability of the observer-controller: error poles on velocity grids, the stability boundary, a schedule checked.

The error dynamics, the Routh-Hurwitz bound and what the checks measure are in
``docs/method.md#stability``.
"""
from dataclasses import fields

import numpy as np

from servo_cosim.controller.parameters import MAX_RULES, ControllerParameters
from servo_cosim.controller.parameters import FUZZY_OBSERVER
from servo_cosim.controller.stability import error_dynamics_matrix, schedule_report
from servo_cosim.scenarios.workflows.design.model import rule_points


# -- poles on grids ----------------------------------------------------------------------------

def error_poles_grid(alpha, L, p):
    """Eigenvalues of ``A(alpha, L)`` for arrays of ``alpha`` [1/s] and ``L`` [1] (broadcast).

    The matrices come from :func:`servo_cosim.controller.stability.error_dynamics_matrix`
    (with array entries) and are solved in one batched ``numpy.linalg.eigvals``.

    Returns
    -------
    numpy.ndarray
        Complex, shape ``broadcast(alpha, L).shape + (3,)``, sorted by modulus.
    """
    alpha, L = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(L, float))
    rows = error_dynamics_matrix(alpha, L, p.J, p.K, p.lambda_, p.sigma0)
    A = np.stack([np.stack([np.broadcast_to(np.asarray(x, float), alpha.shape) for x in row], -1)
                  for row in rows], -2)
    poles = np.linalg.eigvals(A)
    order = np.argsort(np.abs(poles), axis=-1)
    return np.take_along_axis(poles, order, axis=-1)


def pole_measures(poles):
    """Design measures of pole triples (last axis).

    Returns
    -------
    dict of numpy.ndarray
        ``min_damping`` (smallest ``-Re/|s|``, 0 for a pole at 0),
        ``rate`` (``-max Re`` [1/s]), ``loop_modulus`` (modulus of the
        second-smallest pole [rad/s]: the two slowest are the tracking loop),
        ``real_pole`` (the real pole with the largest real part [1/s]: a
        cubic has at least one), ``pair_damping``
        (damping of the complex pair, NaN when the three poles are real),
        ``max_real`` (largest real part [1/s]).
    """
    modulus = np.abs(poles)
    with np.errstate(invalid="ignore", divide="ignore"):
        damping = np.where(modulus > 0.0, -poles.real / np.where(modulus > 0, modulus, 1.0), 0.0)
    scale = np.maximum(modulus.max(axis=-1, keepdims=True), 1e-300)
    is_real = np.abs(poles.imag) <= 1e-9 * scale
    dominant_real = np.where(is_real, poles.real, -np.inf).max(axis=-1)
    has_pair = ~is_real.all(axis=-1)
    pair = np.where(is_real, np.inf, damping).min(axis=-1)
    return {
        "min_damping": damping.min(axis=-1),
        "rate": -poles.real.max(axis=-1),
        "loop_modulus": modulus[..., 1],
        "real_pole": dominant_real,
        "pair_damping": np.where(has_pair, pair, np.nan),
        "max_real": poles.real.max(axis=-1),
    }


def stability_boundary(alpha, p, gain_range=(-1e3, 1e3), tolerance=1e-12):
    """Smallest stabilizing gain ``L_min(alpha)`` found from the eigenvalues by bisection.

    ``A(alpha, L)`` is asymptotically stable exactly for ``L > L_min`` (for
    ``alpha <= 0``, ``lambda < K/J``: stability is monotone in ``L``, which the
    bisection relies on and checks at the ends of ``gain_range``).

    Parameters
    ----------
    alpha : array
        Local model poles [1/s], <= 0.
    p : ControllerParameters
    gain_range : (float, float)
        Bracket of the search [1].
    tolerance : float
        Relative width of the final bracket.

    Returns
    -------
    numpy.ndarray
        ``L_min`` [1] per ``alpha``.
    """
    alpha = np.atleast_1d(np.asarray(alpha, float))
    lo = np.full(alpha.shape, float(gain_range[0]))
    hi = np.full(alpha.shape, float(gain_range[1]))

    def stable(L):
        return pole_measures(error_poles_grid(alpha, L, p))["max_real"] < 0.0

    if stable(lo).any() or not stable(hi).all():
        raise ValueError(f"the stability boundary is not inside the gain range {gain_range}")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        ok = stable(mid)
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
        if np.all(hi - lo <= tolerance * np.maximum(1e-6, np.abs(hi))):
            break
    return 0.5 * (lo + hi)


# -- checking a schedule -----------------------------------------------------------------------

def schedule_grid(p, gains, points_per_interval):
    """Velocities of the fine check grid and the blended ``alpha(v)``, ``L(v)`` on it.

    Returns
    -------
    v, alpha, L, interval : numpy.ndarray
        Velocity [rad/s], blended pole [1/s] and gain [1], and the index of
        the left rule of each point's interval (rule velocities included once).
    """
    velocity, alphas = rule_points(p)
    gains = np.asarray(gains, float)[:velocity.size]
    parts, owner = [], []
    for i in range(velocity.size - 1):
        v = np.linspace(velocity[i], velocity[i + 1], points_per_interval)
        if i:
            v = v[1:]
        parts.append(v)
        owner.append(np.full(v.size, i))
    v = np.concatenate(parts)
    return v, np.interp(v, velocity, alphas), np.interp(v, velocity, gains), np.concatenate(owner)


def _unstable_ranges(v, unstable):
    """Contiguous velocity ranges ``[(v_start, v_end), ...]`` where ``unstable`` is True."""
    ranges = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(unstable, int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2]):
        ranges.append((float(v[start]), float(v[stop - 1])))
    return ranges


def check_schedule(p, gains, settings):
    """Frozen-velocity check of a gain schedule on the fine grid, both pairings.

    Parameters
    ----------
    p : ControllerParameters
        The model (``J, K, lambda_, sigma0``, rules).
    gains : sequence of float
        ``L_i`` [1], one per rule.
    settings : DesignSettings

    Returns
    -------
    dict
        ``stable`` (bool), ``unstable_rules`` (list of ``(v_i, L_i, max Re s)``),
        ``unstable_ranges`` (velocity ranges of the blended grid with a pole
        in the closed right half plane), ``min_damping`` and its velocity
        ``v_min_damping``, ``slowest_rate`` and ``v_slowest``, the largest
        ``loop_modulus`` and ``v_loop_modulus``, ``meets_criteria`` (damping,
        rate and bandwidth), ``per_rule`` (list of dicts), ``eq12`` (the same
        worst values for the paper's eq.-12 pairings), and ``report`` /
        ``report_eq12``: :func:`servo_cosim.controller.stability.schedule_report` on the same grid.
    """
    velocity, alphas = rule_points(p)
    gains = [float(x) for x in gains][:velocity.size]
    v, alpha_v, L_v, owner = schedule_grid(p, gains, settings.points_per_interval)
    blended = pole_measures(error_poles_grid(alpha_v, L_v, p))
    left = pole_measures(error_poles_grid(alphas[owner], L_v, p))
    right = pole_measures(error_poles_grid(alphas[owner + 1], L_v, p))
    rule = pole_measures(error_poles_grid(alphas, np.array(gains), p))

    def worst(measures, grid):
        k_d, k_r, k_m = np.argmin(measures["min_damping"]), np.argmin(measures["rate"]), \
            np.argmax(measures["loop_modulus"])
        return {"min_damping": float(measures["min_damping"][k_d]), "v_min_damping": float(grid[k_d]),
                "slowest_rate": float(measures["rate"][k_r]), "v_slowest": float(grid[k_r]),
                "loop_modulus": float(measures["loop_modulus"][k_m]), "v_loop_modulus": float(grid[k_m])}

    result = worst(blended, v)
    unstable = blended["max_real"] >= 0.0
    eq12 = {key: None for key in ("min_damping", "v_min_damping", "slowest_rate", "v_slowest")}
    both = {k: np.concatenate([left[k], right[k]]) for k in left}
    eq12.update({k: x for k, x in worst(both, np.concatenate([v, v])).items()
                 if k in ("min_damping", "v_min_damping", "slowest_rate", "v_slowest")})
    eq12["stable"] = bool((both["max_real"] < 0.0).all())
    result.update({
        "stable": bool(not unstable.any()),
        "unstable_rules": [(float(velocity[i]), gains[i], float(rule["max_real"][i]))
                           for i in range(velocity.size) if rule["max_real"][i] >= 0.0],
        "unstable_ranges": _unstable_ranges(v, unstable),
        "meets_criteria": bool(result["min_damping"] >= settings.min_damping - 1e-12
                               and result["slowest_rate"] >= settings.min_rate - 1e-9
                               and result["loop_modulus"] <= settings.max_modulus * (1 + 1e-12)),
        "per_rule": [{"v": float(velocity[i]), "alpha": float(alphas[i]), "L": gains[i],
                      "min_damping": float(rule["min_damping"][i]), "rate": float(rule["rate"][i]),
                      "loop_modulus": float(rule["loop_modulus"][i])} for i in range(velocity.size)],
        "eq12": eq12,
    })
    checked = _with_gains(p, gains)
    result["report"] = schedule_report(checked, points_per_interval=min(settings.points_per_interval, 400), mode=FUZZY_OBSERVER)
    result["report_eq12"] = schedule_report(checked, points_per_interval=min(settings.points_per_interval, 400),
                                            mode=FUZZY_OBSERVER, paper_eq12=True)
    return result


def sampled_loop_matrix(alpha, L, p, h):
    """One-sample transition matrix of the local loop as the controller runs it.

    Plant: the local model at frozen ``alpha`` (``z' = alpha z + v``,
    ``J v' = tau - sigma0 z - d0 v``) with the torque held over the sample;
    controller: ``tau = K r + sigma0 z_hat + d0 v`` from the samples and the
    exact observer update ``z_hat+ = exp(alpha h) z_hat + (exp(alpha h) - 1)/alpha
    (v + L r)`` (docs/method.md#stability), reference at rest. State ``[z, q, v, z_hat]``.

    Parameters
    ----------
    alpha, L : array
        Pole [1/s] and gain [1] (broadcast).
    p : ControllerParameters
    h : float
        Sample period [s].

    Returns
    -------
    numpy.ndarray
        Shape ``broadcast.shape + (4, 4)``.
    """
    from scipy.linalg import expm

    alpha, L = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(L, float))
    shape = alpha.shape
    a, gain = alpha.ravel(), L.ravel()
    augmented = np.zeros((a.size, 4, 4))
    augmented[:, 0, 0], augmented[:, 0, 2] = a, 1.0
    augmented[:, 1, 2] = 1.0
    augmented[:, 2, 0], augmented[:, 2, 2], augmented[:, 2, 3] = -p.sigma0 / p.J, -p.d0 / p.J, 1.0 / p.J
    E = expm(augmented * h)
    Ad, Bd = E[:, :3, :3], E[:, :3, 3]
    decay = np.exp(a * h)
    with np.errstate(invalid="ignore", divide="ignore"):
        phi = np.where(a == 0.0, h, np.expm1(a * h) / np.where(a == 0.0, 1.0, a))
    torque = np.stack([np.zeros_like(a), np.full_like(a, -p.K * p.lambda_), np.full_like(a, -p.K + p.d0),
                       np.full_like(a, p.sigma0)], -1)
    M = np.zeros((a.size, 4, 4))
    M[:, :3, :3] = Ad
    M[:, :3, :] += Bd[:, :, None] * torque[:, None, :]
    M[:, 3, :] = np.stack([np.zeros_like(a), -phi * gain * p.lambda_, phi * (1.0 - gain), decay], -1)
    return M.reshape(shape + (4, 4))


def sampled_check(p, gains, h, points_per_interval=100):
    """Sampled-data stability of the local loop over the velocity grid (blended ``alpha(v), L(v)``).

    At ``alpha = 0`` the local plant keeps ``z - q`` constant (an eigenvalue 1
    that is not an error mode); it is left out there.

    Returns
    -------
    dict
        ``stable`` (every eigenvalue strictly inside the unit circle),
        ``max_modulus`` and its velocity ``v_max_modulus`` (near ``v = 0`` this
        is the local model's own slow mode ``exp(alpha h)``, not an error mode).
    """
    v, alpha, L, _ = schedule_grid(p, gains, points_per_interval)
    moduli = np.abs(np.linalg.eigvals(sampled_loop_matrix(alpha, L, p, h)))
    at_zero = alpha == 0.0
    if at_zero.any():
        drop = np.argmin(np.abs(moduli[at_zero] - 1.0), axis=-1)
        rows = moduli[at_zero]
        rows[np.arange(rows.shape[0]), drop] = 0.0
        moduli[at_zero] = rows
    largest = moduli.max(axis=-1)
    k = int(np.argmax(largest))
    return {"stable": bool(largest.max() < 1.0), "max_modulus": float(largest[k]), "v_max_modulus": float(v[k])}


def _with_gains(p, gains):
    q = ControllerParameters(**{f.name: getattr(p, f.name) for f in fields(p)})
    q.rule_gain = [float(x) for x in gains] + [0.0] * (MAX_RULES - len(gains))
    q.mode = 3
    return q


def instability_message(p, check):
    """One line naming where a schedule is unstable (rules first, then the blended ranges)."""
    parts = []
    for v, L, re in check["unstable_rules"]:
        parts.append(f"v = {v:g} rad/s (rule L = {L:g}: pole with Re s = {re:+.4g} 1/s)")
    rules = {v for v, _, _ in check["unstable_rules"]}
    for a, b in check["unstable_ranges"]:
        if a == b and a in rules:
            continue
        parts.append(f"v = {a:g} rad/s" if a == b else f"v in [{a:.6g}, {b:.6g}] rad/s")
    return "unstable at " + "; ".join(parts)
