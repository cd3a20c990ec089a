"""Mode 5, ``LUGRE_OBSERVER``: the LuGre observer with one fixed gain (Canudas de Wit et al. 1995).

``z_hat' = v - sigma0 |v| z_hat / g(v) + k r`` with the controller's own
Stribeck level ``g`` and the compensation ``sigma0 z_hat + sigma1 z_hat' +
sigma2 v``; a baseline from the literature.

Standard library only: this module runs inside the controller FMU.
"""
from .registry import ControllerMode
from .sampled_observer import SampledObserver
from .stribeck import STRIBECK_PARAMETERS, StribeckLevel

__all__ = ["MODE"]


class LuGreObserver(SampledObserver):
    """The LuGre observer, pole ``a = -sigma0 |v| / g(v)`` and input ``u = v + k r``."""

    def __init__(self, parameters):
        super().__init__(parameters)
        p = parameters
        self._level = StribeckLevel(p).level
        self._sigma0 = float(p.sigma0)
        self._sigma1 = float(p.sigma1)
        self._sigma2 = float(p.sigma2)
        self._gain = float(p.lugre_gain)

    def compensate(self, state, v, r, qd_ref, h):
        a = -self._sigma0 * abs(v) / self._level(v)
        z_hat, z_comp, rate, state = self.advance(state, a, v + self._gain * r, h)
        return self._sigma0 * z_comp + self._sigma1 * rate + self._sigma2 * v, z_hat, state


MODE = ControllerMode(
    number=5, name="LUGRE_OBSERVER", label="LuGre observer",
    summary="LuGre observer with one fixed gain (Canudas de Wit et al. 1995)",
    torque=("LuGre observer with one fixed gain `k`: `z_hat' = v - sigma0 abs(v) z_hat / g(v) + k r`, "
            "compensation `sigma0 z_hat + sigma1 z_hat' + sigma2 v`"),
    parameters=("sigma0", "sigma1", "lugre_gain") + STRIBECK_PARAMETERS,
    compensation=LuGreObserver)
