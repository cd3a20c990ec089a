"""The fits of the identification: the Dahl presliding curve, the viscous slope, the Stribeck curve, the rule levels.

The equations and the reasons for each choice are in
``docs/method.md#identification``.
"""
from dataclasses import dataclass
import math

import numpy as np


@dataclass
class PreslidingFit:
    """Dahl presliding curve fitted to the virgin loading curves.

    Attributes
    ----------
    sigma0 : float
        Presliding stiffness, the slope of torque against displacement at the origin [N.m/rad].
    breakaway_pos, breakaway_neg : float
        Asymptotic levels ``F_b`` of the positive and negative virgin curves [N.m] (magnitudes).
    offset_pos, offset_neg : float
        Position offsets ``q_off`` [rad].
    secant_sigma0 : float
        Straight-line slope over the first quarter of each virgin curve's
        torque range (a cross-check, biased low by the bend) [N.m/rad].
    rms_residual : float
        RMS position residual of the fit [rad].
    samples : int
        Number of samples fitted.
    """

    sigma0: float
    breakaway_pos: float
    breakaway_neg: float
    offset_pos: float
    offset_neg: float
    secant_sigma0: float
    rms_residual: float
    samples: int


def dahl_position(torque, sigma0, breakaway, offset):
    """Displacement [rad] of the virgin Dahl curve at torque [N.m] (sign of the torque)."""
    ratio = np.abs(torque) / breakaway
    return offset - np.sign(torque) * (breakaway / sigma0) * np.log1p(-ratio)


#: Distinct encoder positions a virgin curve needs for the Dahl fit (fewer: the encoder is too coarse).
MIN_PRESLIDING_COUNTS = 8


def presliding_resolution_problem(curves, resolution=None):
    """Why the encoder is too coarse for the presliding fit, or None.

    Parameters
    ----------
    curves : list of (numpy.ndarray, numpy.ndarray)
        As for :func:`fit_presliding`.
    resolution : float, optional
        The encoder's count [rad] when known; else the smallest step between
        the distinct positions measured.

    Returns
    -------
    str or None
        The resolution against the deflection measured, and the number of
        bits (of a 2 pi / 2^N encoder) that would give
        :data:`MIN_PRESLIDING_COUNTS` counts over it.
    """
    levels = min(np.unique(position).size for _, position in curves)
    if levels >= MIN_PRESLIDING_COUNTS:
        return None
    deflection = max(float(np.max(np.abs(position))) if position.size else 0.0 for _, position in curves)
    if resolution is None:
        steps = np.diff(np.unique(np.concatenate([position for _, position in curves])))
        resolution = float(steps.min()) if steps.size else None
    if resolution is None or not resolution > 0.0:
        return (f"the encoder shows {levels} distinct position(s) over the presliding curves (deflection "
                f"measured {deflection:.3g} rad): too coarse for presliding; the fit needs "
                f"{MIN_PRESLIDING_COUNTS} counts over the deflection")
    # the true deflection is within one count of the measured one: bits for MIN counts over at most that
    bits = math.ceil(math.log2(2.0 * math.pi * MIN_PRESLIDING_COUNTS / (deflection + resolution)))
    return (f"the encoder resolution {resolution:.3g} rad is too coarse for presliding: the deflection it "
            f"measured is {deflection:.3g} rad ({levels} distinct position(s); the Dahl fit needs "
            f"{MIN_PRESLIDING_COUNTS}); an encoder of at least {bits} bits (2 pi / 2^{bits} = "
            f"{2.0 * math.pi / 2 ** bits:.3g} rad) would resolve it")


def fit_presliding(curves):
    """Fit the Dahl virgin curve with one ``sigma0`` to every given virgin curve.

    Parameters
    ----------
    curves : list of (numpy.ndarray, numpy.ndarray)
        ``(torque, position)`` samples of each virgin loading curve [N.m, rad],
        torque of one sign per curve (the first positive and the second
        negative curve, or a single curve of either sign).

    Returns
    -------
    PreslidingFit
    """
    from scipy.optimize import least_squares

    if not curves:
        raise ValueError("fit_presliding needs at least one virgin curve")
    signs = [float(np.sign(np.median(torque))) for torque, _ in curves]
    peaks = [float(np.max(np.abs(torque))) for torque, _ in curves]
    secants = []
    for (torque, position), peak in zip(curves, peaks):
        small = np.abs(torque) <= 0.25 * peak
        slope = np.polyfit(torque[small], position[small], 1)[0]
        if not slope != 0.0:  # a flat curve: the encoder did not move (presliding_resolution_problem says why)
            raise ValueError(presliding_resolution_problem(curves) or "a virgin curve without displacement")
        secants.append(1.0 / slope)
    sigma_guess = float(np.median(secants))

    def unpack(x):
        return x[0], x[1:1 + len(curves)], x[1 + len(curves):]

    def residuals(x):
        sigma0, breakaways, offsets = unpack(x)
        return np.concatenate([dahl_position(torque, sigma0, b, o) - position
                               for (torque, position), b, o in zip(curves, breakaways, offsets)])

    x0 = np.concatenate([[sigma_guess], [p / 0.8 for p in peaks], [position[0] for _, position in curves]])
    lower = np.concatenate([[sigma_guess * 0.05], [p * (1.0 + 1e-6) for p in peaks], [-np.inf] * len(curves)])
    upper = np.concatenate([[sigma_guess * 20.0], [p * 100.0 for p in peaks], [np.inf] * len(curves)])
    scale = np.concatenate([[sigma_guess], peaks, [max(abs(p[-1] - p[0]), 1e-12) for _, p in curves]])
    solution = least_squares(residuals, x0, bounds=(lower, upper), x_scale=scale, method="trf",
                             xtol=1e-12, ftol=1e-12, gtol=1e-12)
    sigma0, breakaways, offsets = unpack(solution.x)
    by_sign = {s: (b, o) for s, b, o in zip(signs, breakaways, offsets)}
    nan = (math.nan, math.nan)
    return PreslidingFit(
        sigma0=float(sigma0),
        breakaway_pos=float(by_sign.get(1.0, nan)[0]), breakaway_neg=float(by_sign.get(-1.0, nan)[0]),
        offset_pos=float(by_sign.get(1.0, nan)[1]), offset_neg=float(by_sign.get(-1.0, nan)[1]),
        secant_sigma0=float(np.median(secants)),
        rms_residual=float(np.sqrt(np.mean(solution.fun ** 2))),
        samples=int(solution.fun.size))


def virgin_curve(record, amplitude):
    """The rising part of a torque-triangle record: ``(torque, position)`` up to the peak.

    The displacement is relative to the first sample (the encoder's zero is arbitrary).
    """
    torque, position = record["torque"], record["position"]
    peak = int(np.argmax(np.abs(torque) >= abs(amplitude) * (1.0 - 1e-9)))
    if peak == 0:
        peak = torque.size - 1
    return torque[1:peak + 1], position[1:peak + 1] - position[0]


# -- fits of the sliding levels ----------------------------------------------------------------

def fit_viscous(levels, viscous_from):
    """Viscous slope ``d0`` and the Coulomb-side intercepts from the high-velocity levels.

    Fits ``|F| = F_side + d0 |v|`` on the steady segments with ``|v| >= viscous_from``,
    one intercept per side present, one common slope.

    Returns
    -------
    d0 : float
        [N.m.s/rad]
    intercepts : dict
        ``{+1: F_pos, -1: F_neg}`` [N.m] for the sides with data.
    """
    fast = [s for s in levels if s.steady and abs(s.velocity) >= viscous_from]
    sides = sorted({1 if s.velocity > 0 else -1 for s in fast}, reverse=True)
    if len(fast) < len(sides) + 1 or not sides:
        raise ValueError(f"fitting d0 needs at least two steady levels at |v| >= {viscous_from} rad/s "
                         f"on one side (got {len(fast)}); add faster segments or lower viscous_from")
    rows = [[abs(s.velocity)] + [1.0 if (s.velocity > 0) == (side > 0) else 0.0 for side in sides] for s in fast]
    solution, *_ = np.linalg.lstsq(np.array(rows), np.array([abs(s.level) for s in fast]), rcond=None)
    return float(solution[0]), {side: float(c) for side, c in zip(sides, solution[1:])}


@dataclass
class StribeckFit:
    """``g(v) = Fc + (Fs - Fc) exp(-|v / vs|^delta)`` per side, common ``vs`` and ``delta`` [N.m, rad/s, 1]."""

    Fc_pos: float
    Fs_pos: float
    Fc_neg: float
    Fs_neg: float
    vs: float
    delta: float
    rms_relative_error: float

    def level(self, v):
        """``g(v)`` [N.m] (magnitude) at velocity ``v`` [rad/s] (array or scalar)."""
        v = np.asarray(v, float)
        fc = np.where(v >= 0.0, self.Fc_pos, self.Fc_neg)
        fs = np.where(v >= 0.0, self.Fs_pos, self.Fs_neg)
        return fc + (fs - fc) * np.exp(-np.abs(v / self.vs) ** self.delta)


def fit_stribeck(velocity, stribeck_level):
    """Least-squares Stribeck curve on the relative level error.

    Parameters
    ----------
    velocity : array
        Signed velocities [rad/s], both signs present.
    stribeck_level : array
        Stribeck level magnitudes ``g(v) = |F(v)| - d0 |v|`` [N.m].

    Returns
    -------
    StribeckFit
    """
    from scipy.optimize import least_squares

    v = np.asarray(velocity, float)
    g = np.asarray(stribeck_level, float)
    pos, neg = v > 0, v < 0
    if pos.sum() < 2 or neg.sum() < 2:
        raise ValueError("the Stribeck fit needs at least two steady levels on each side")

    def side_guess(mask):
        fast, slow = np.argmax(np.abs(v) * mask), np.argmin(np.where(mask, np.abs(v), np.inf))
        return g[fast], max(g[slow], g[fast] * 1.001)

    fc_p, fs_p = side_guess(pos)
    fc_n, fs_n = side_guess(neg)
    # vs guess: where the level has dropped by 63 % of its drop, on the positive side
    order = np.argsort(np.abs(v[pos]))
    drop = (g[pos][order] - fc_p) / max(fs_p - fc_p, 1e-12)
    crossing = np.argmax(drop < math.exp(-1.0)) if np.any(drop < math.exp(-1.0)) else len(order) - 1
    vs0 = float(np.abs(v[pos])[order][crossing])

    def model(x):
        fit = StribeckFit(*x, math.nan)
        return fit.level(v)

    def residuals(x):
        return model(x) / g - 1.0

    x0 = np.array([fc_p, fs_p, fc_n, fs_n, vs0, 2.0])
    lower = np.array([0.0, 0.0, 0.0, 0.0, 1e-6, 0.3])
    upper = np.array([np.inf, np.inf, np.inf, np.inf, 10.0, 8.0])
    solution = least_squares(residuals, np.clip(x0, lower, upper), bounds=(lower, upper),
                             x_scale=np.array([fc_p, fs_p, fc_n, fs_n, vs0, 1.0]), xtol=1e-12, ftol=1e-12)
    x = solution.x
    return StribeckFit(*(float(a) for a in x), float(np.sqrt(np.mean(solution.fun ** 2))))


def levels_at(rule_velocity, velocity, stribeck_level):
    """Stribeck levels at the rule velocities, interpolated in ``log |v|`` on each side.

    Parameters
    ----------
    rule_velocity : sequence of float
        Rule velocities [rad/s]; 0 gets level 0 (unused: alpha = 0 there).
    velocity, stribeck_level : array
        Measured signed velocities [rad/s] and Stribeck level magnitudes [N.m].

    Returns
    -------
    list of float
        Levels [N.m]; outside the measured range of a side the nearest
        measured level is used.
    """
    v = np.asarray(velocity, float)
    g = np.asarray(stribeck_level, float)
    levels = []
    for rule in rule_velocity:
        if rule == 0.0:
            levels.append(0.0)
            continue
        side = (v > 0) if rule > 0 else (v < 0)
        if not side.any():
            raise ValueError(f"no steady level measured on the side of rule velocity {rule} rad/s")
        order = np.argsort(np.abs(v[side]))
        x = np.log(np.abs(v[side])[order])
        levels.append(float(np.interp(math.log(abs(rule)), x, g[side][order])))
    return levels
