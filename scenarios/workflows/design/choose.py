"""Choosing an observer gain schedule: each gain as large as the local-stability criteria allow.

The criteria and why the chooser maximizes the gains rather than the
damping: ``docs/method.md#choosing-the-gains``.
"""
import numpy as np

from servo_cosim.scenarios.workflows.design.model import rule_points
from servo_cosim.scenarios.workflows.design.stability import error_poles_grid, pole_measures


# -- choosing a schedule -----------------------------------------------------------------------

def _interval_ok(p, settings, a_left, a_right, L_left, L_right, points):
    """Criteria on one interval (``points`` grid points, ends included) for candidate end gains (arrays)."""
    w = np.linspace(0.0, 1.0, points)
    L_left, L_right = np.atleast_1d(L_left), np.atleast_1d(L_right)
    alpha = a_left + w * (a_right - a_left)
    gain = L_left[:, None] + w[None, :] * (L_right - L_left)[:, None]
    m = pole_measures(error_poles_grid(alpha[None, :], gain, p))
    return _meets(m, settings).all(axis=-1), m


def _meets(m, settings):
    return ((m["min_damping"] >= settings.min_damping) & (m["rate"] >= settings.min_rate)
            & (m["loop_modulus"] <= settings.max_modulus) & (m["max_real"] < 0.0))


def _feasible(p, settings, i, L, gains, alphas, points):
    """Rule ``i`` with gain ``L`` (array) against its already-set neighbours.

    Returns
    -------
    ok : numpy.ndarray of bool
        The criteria hold at the rule and on the intervals to the set neighbours.
    score : numpy.ndarray
        The smallest damping there.
    """
    L = np.atleast_1d(np.asarray(L, float))
    m = pole_measures(error_poles_grid(np.full(L.shape, alphas[i]), L, p))
    ok = _meets(m, settings)
    score = m["min_damping"].copy()
    for j in (i - 1, i + 1):
        if 0 <= j < len(gains) and gains[j] is not None:
            fixed = np.full(L.shape, gains[j])
            if j < i:
                interval_ok, mj = _interval_ok(p, settings, alphas[j], alphas[i], fixed, L, points)
            else:
                interval_ok, mj = _interval_ok(p, settings, alphas[i], alphas[j], L, fixed, points)
            ok &= interval_ok
            score = np.minimum(score, mj["min_damping"].min(axis=-1))
    return ok, score


#: Grid points per interval of the chooser's coarse scan (the final gain is checked on the fine grid).
SCAN_POINTS = 200


def choose_schedule(p, settings):
    """Choose the gains ``L_i`` (the criteria: docs/method.md#choosing-the-gains).

    Each rule, in order of increasing ``|alpha_i|``: a logarithmic scan of
    ``[0, max_gain]`` on a coarse grid of its intervals, then the final gain
    on the fine grid (``points_per_interval``): ``max-gain`` takes the largest
    gain meeting the criteria (bisection to 1e-6 relative), ``max-damping``
    the one with the largest smallest damping (golden section).

    Parameters
    ----------
    p : ControllerParameters
        The model (rules, ``J, K, lambda_, sigma0``).
    settings : DesignSettings

    Returns
    -------
    list of float
        ``L_i`` [1] per rule.

    Raises
    ------
    ValueError
        No gain meets the criteria at some rule (names it and the best it found).
    """
    settings.check()
    velocity, alphas = rule_points(p)
    n = velocity.size
    fine = settings.points_per_interval
    coarse = min(SCAN_POINTS, fine)
    gains = [None] * n
    scan = np.concatenate([[0.0], np.geomspace(1e-6, settings.max_gain, 161)])

    def fine_ok(i, L):
        ok, score = _feasible(p, settings, i, [L], gains, alphas, fine)
        return bool(ok[0]), float(score[0])

    for i in sorted(range(n), key=lambda k: (abs(alphas[k]), abs(velocity[k]))):
        ok, score = _feasible(p, settings, i, scan, gains, alphas, coarse)
        candidates = [int(k) for k in np.flatnonzero(ok)]
        if settings.criterion == "max-damping":
            # largest damping last; among equal damping the smallest gain
            candidates.sort(key=lambda k: (round(float(score[k]), 9), -k))
        while candidates and not fine_ok(i, scan[candidates[-1]])[0]:
            candidates.pop()
        if not candidates:
            m = pole_measures(error_poles_grid(np.full(scan.shape, alphas[i]), scan, p))
            best = int(np.argmax(m["min_damping"]))
            raise ValueError(
                f"no injection gain in [0, {settings.max_gain:g}] meets the criteria at rule v = {velocity[i]:g} "
                f"rad/s (alpha = {alphas[i]:.6g} 1/s) and between it and its neighbours: at the rule alone the "
                f"best damping is {m['min_damping'][best]:.3f} (need {settings.min_damping}) with slowest rate "
                f"{m['rate'][best]:.3g} 1/s (need {settings.min_rate:g}); relax --min-damping or --min-rate")
        k = candidates[-1]
        if settings.criterion == "max-damping":
            lo, hi = scan[max(k - 1, 0)], scan[min(k + 1, scan.size - 1)]
            best_gain, best_score = scan[k], fine_ok(i, scan[k])[1]
            for _ in range(40):
                a, b = lo + 0.382 * (hi - lo), lo + 0.618 * (hi - lo)
                (oka, sa), (okb, sb) = fine_ok(i, a), fine_ok(i, b)
                sa, sb = (sa if oka else -np.inf), (sb if okb else -np.inf)
                for x, sx in ((a, sa), (b, sb)):
                    if sx > best_score + 1e-9:
                        best_gain, best_score = x, sx
                if sa >= sb:
                    hi = b
                else:
                    lo = a
            gains[i] = float(best_gain)
        else:
            lo = scan[k]
            hi = scan[k + 1] if k + 1 < scan.size else scan[k]
            while hi - lo > 1e-6 * hi:
                mid = 0.5 * (lo + hi)
                if fine_ok(i, mid)[0]:
                    lo = mid
                else:
                    hi = mid
            gains[i] = float(lo)
    return gains
