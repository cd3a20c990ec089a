"""The controller's own Stribeck level g(v), read by the static feed-forward and LuGre modes.

Standard library only: this module runs inside the controller FMU.
"""
import math

__all__ = ["STRIBECK_PARAMETERS", "StribeckLevel"]

#: The parameters of the controller's Stribeck/LuGre model (FMI names) that g(v) and F_ss read.
STRIBECK_PARAMETERS = ("Fc_pos", "Fs_pos", "Fc_neg", "Fs_neg", "vs", "stribeck_exponent", "sigma2")


class StribeckLevel:
    """``g(v) = Fc + (Fs - Fc) exp(-|v / vs|^delta)`` [N.m], one side per sign of ``v``.

    Parameters
    ----------
    parameters : ControllerParameters
        Validated; ``Fc_pos, Fs_pos`` for ``v >= 0``, ``Fc_neg, Fs_neg`` for
        ``v < 0`` [N.m], ``vs`` [rad/s], ``stribeck_exponent`` ``delta`` [1].
    """

    def __init__(self, parameters):
        p = parameters
        self._Fc_pos = float(p.Fc_pos)
        self._dF_pos = float(p.Fs_pos) - float(p.Fc_pos)
        self._Fc_neg = float(p.Fc_neg)
        self._dF_neg = float(p.Fs_neg) - float(p.Fc_neg)
        self._inv_vs = 1.0 / float(p.vs)
        self._delta = float(p.stribeck_exponent)

    def level(self, v):
        """g(v) [N.m] at velocity ``v`` [rad/s]."""
        if v >= 0.0:
            return self._Fc_pos + self._dF_pos * math.exp(-(v * self._inv_vs) ** self._delta)
        return self._Fc_neg + self._dF_neg * math.exp(-(-v * self._inv_vs) ** self._delta)
