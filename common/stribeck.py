"""The Stribeck level g(v) of an asymmetric friction curve, and its slope.

::

    g(v) = Fc + (Fs - Fc) exp(-|v / vs|^delta),   Fc, Fs = Fc_pos, Fs_pos if v >= 0
                                                          Fc_neg, Fs_neg if v <  0

All levels are magnitudes [N.m]; g(v) > 0 is the sliding friction without the viscous
part. The plant's friction laws and the controller's friction models evaluate it here;
the plant's LuGre kernel (``plant/integrator.py``) keeps its own inlined copy, which
its speed needs.

Standard library only: this module runs inside the FMUs.
"""
import math

__all__ = ["stribeck_level", "stribeck_level_and_slope"]


def stribeck_level(v, Fc_pos, Fs_pos, Fc_neg, Fs_neg, vs, delta):
    """Stribeck level g(v) [N.m], the sliding friction magnitude without viscous part.

    Parameters
    ----------
    v : float
        Velocity [rad/s]; ``v >= 0`` selects the positive-side levels.
    Fc_pos, Fs_pos, Fc_neg, Fs_neg : float
        Coulomb and static levels of each side [N.m] (magnitudes).
    vs : float
        Stribeck velocity [rad/s].
    delta : float
        Stribeck exponent [1].

    Returns
    -------
    float
        ``Fc + (Fs - Fc) exp(-|v / vs|^delta)`` [N.m].
    """
    if v >= 0.0:
        return Fc_pos + (Fs_pos - Fc_pos) * math.exp(-(v / vs) ** delta)
    return Fc_neg + (Fs_neg - Fc_neg) * math.exp(-(-v / vs) ** delta)


def stribeck_level_and_slope(v, Fc_pos, Fs_pos, Fc_neg, Fs_neg, vs, delta):
    """Stribeck level g(v) [N.m] and its derivative dg/dv [N.m.s/rad].

    Same parameters as :func:`stribeck_level`. At ``v = 0`` the slope is the
    right-hand one (zero for delta > 1).
    """
    if v >= 0.0:
        fc, dfs, x, sign = Fc_pos, Fs_pos - Fc_pos, v / vs, 1.0
    else:
        fc, dfs, x, sign = Fc_neg, Fs_neg - Fc_neg, -v / vs, -1.0
    if x == 0.0:
        return fc + dfs, 0.0
    xd = x ** delta
    e = dfs * math.exp(-xd)
    # d/dv exp(-(|v|/vs)^delta) = -delta x^delta / |v| * exp(...) * sgn(v)
    return fc + e, -sign * e * delta * xd / (x * vs)
