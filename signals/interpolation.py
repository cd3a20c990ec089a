"""Interpolation of one sampled signal with its first two time derivatives.

Each method is a class built once from the times and values, whose ``at(k, t)`` gives
``(y, dy/dt, d2y/dt2)`` at a time ``t`` inside the segment ``[t_k, t_k+1]`` (``k`` found by
the caller); :data:`METHODS` is the registry the player's ``interpolation`` parameter picks
from.

* hold: the value of the row at or before ``t`` (zero-order hold), derivatives 0;
* linear: the straight line between two rows, its slope, second derivative 0;
* smooth: a monotone piecewise cubic Hermite curve (Fritsch and Carlson, 1980): the
  tangents are the three-point derivatives, set to 0 where the data turn and scaled down
  where the cubic would overshoot, so the curve never leaves the range of two neighbouring
  rows; continuous first derivative, piecewise linear second derivative.

Standard library only: this module runs inside the TableSource FMU.
"""

__all__ = ["Hold", "Linear", "Smooth", "METHODS", "monotone_tangents"]


class Hold:
    """Zero-order hold: ``y(t) = y_k`` on ``[t_k, t_k+1)``, both derivatives 0."""

    def __init__(self, times, values):
        self.values = values

    def at(self, k, t):
        return self.values[k], 0.0, 0.0

    def end_slope(self, last):
        """The slope to extrapolate with past the first (``last`` False) or last row: 0."""
        return 0.0


class Linear:
    """Straight lines between the rows: ``y``, its slope on the segment, second derivative 0."""

    def __init__(self, times, values):
        self.times, self.values = times, values
        self.slopes = [(values[k + 1] - values[k]) / (times[k + 1] - times[k]) for k in range(len(times) - 1)]

    def at(self, k, t):
        if k == len(self.slopes):  # the last row itself
            return self.values[k], self.slopes[-1] if self.slopes else 0.0, 0.0
        slope = self.slopes[k]
        return self.values[k] + (t - self.times[k]) * slope, slope, 0.0

    def end_slope(self, last):
        if not self.slopes:
            return 0.0
        return self.slopes[-1] if last else self.slopes[0]


def monotone_tangents(times, values):
    """Tangents [unit/s] of the Fritsch-Carlson monotone cubic at every row.

    Parameters
    ----------
    times, values : list of float
        The rows (``times`` strictly increasing), at least two.

    Returns
    -------
    list of float
        One tangent per row: the three-point derivative inside (one-sided at the ends), 0 at a
        row where the data turn or stay level, and on every segment scaled so that
        ``alpha^2 + beta^2 <= 9`` (``alpha``, ``beta``: the end tangents over the segment's
        secant), which keeps the cubic monotone there.
    """
    n = len(times)
    widths = [times[k + 1] - times[k] for k in range(n - 1)]
    secants = [(values[k + 1] - values[k]) / widths[k] for k in range(n - 1)]
    tangents = [secants[0]] + [0.0] * (n - 2) + [secants[-1]]
    for k in range(1, n - 1):
        before, after = secants[k - 1], secants[k]
        if before * after > 0.0:  # the data go on the same way: the parabola through three rows
            tangents[k] = (widths[k] * before + widths[k - 1] * after) / (widths[k - 1] + widths[k])
    for k, secant in enumerate(secants):
        if secant == 0.0:  # a level segment stays level
            tangents[k] = tangents[k + 1] = 0.0
            continue
        alpha, beta = tangents[k] / secant, tangents[k + 1] / secant
        size = alpha * alpha + beta * beta
        if size > 9.0:
            scale = 3.0 / size ** 0.5
            tangents[k], tangents[k + 1] = scale * alpha * secant, scale * beta * secant
    return tangents


class Smooth:
    """Monotone piecewise cubic Hermite interpolation (:func:`monotone_tangents`)."""

    def __init__(self, times, values):
        self.times, self.values = times, values
        self.tangents = monotone_tangents(times, values) if len(times) > 1 else [0.0]

    def at(self, k, t):
        times, y, m = self.times, self.values, self.tangents
        if k == len(times) - 1:  # the last row itself: the end of the last segment
            if k == 0:
                return y[0], 0.0, 0.0
            k -= 1
        h = times[k + 1] - times[k]
        s = (t - times[k]) / h
        y0, y1, m0, m1 = y[k], y[k + 1], m[k] * h, m[k + 1] * h
        s2 = s * s
        value = (2.0 * s2 * s - 3.0 * s2 + 1.0) * y0 + (s2 * s - 2.0 * s2 + s) * m0 \
            + (3.0 * s2 - 2.0 * s2 * s) * y1 + (s2 * s - s2) * m1
        slope = ((6.0 * s2 - 6.0 * s) * (y0 - y1) + (3.0 * s2 - 4.0 * s + 1.0) * m0 + (3.0 * s2 - 2.0 * s) * m1) / h
        curvature = ((12.0 * s - 6.0) * (y0 - y1) + (6.0 * s - 4.0) * m0 + (6.0 * s - 2.0) * m1) / (h * h)
        return value, slope, curvature

    def end_slope(self, last):
        return self.tangents[-1] if last else self.tangents[0]


#: ``interpolation`` parameter value -> (name, method class).
METHODS = {
    1: ("hold", Hold),
    2: ("linear", Linear),
    3: ("smooth", Smooth),
}
