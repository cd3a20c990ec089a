"""Modes 2 and 3, ``FUZZY_MODEL`` and ``FUZZY_OBSERVER``: the paper's Takagi-Sugeno observer-compensator.

``z_hat' = alpha(v) z_hat + v + L(v) r`` with the scheduled pole
``alpha(v) = sum mu_i alpha_i`` and injection gain ``L(v) = sum mu_i L_i``
(linear interpolation between the rule velocities, held beyond the outer
rules), and the compensation ``sigma0 z_hat + d0 v``
(docs/method.md#observer-and-control). Mode 2 runs the fuzzy model alone
(``L = 0``, the paper's Fig. 8), mode 3 with the scheduled gains (Fig. 9,
the default).

Standard library only: this module runs inside the controller FMU.
"""
from bisect import bisect_right
import math

from .registry import ControllerMode
from .sampled_observer import SampledObserver

__all__ = ["FUZZY_MODEL_MODE", "FUZZY_OBSERVER_MODE"]

_FUZZY_MODEL_PARAMETERS = ("sigma0", "d0", "n_rules", "rule_velocity", "rule_alpha")


class FuzzyObserver(SampledObserver):
    """The fuzzy observer with the scheduled injection gains ``L_i`` (``rule_gain``)."""

    def __init__(self, parameters):
        super().__init__(parameters)
        p = parameters
        n = int(p.n_rules)
        velocity = [float(x) for x in p.rule_velocity[:n]]
        alpha = [float(x) for x in p.rule_alpha[:n]]
        gain = self._gains(p, n)
        self._ramp = int(p.observer_discretization) == 2
        self._sigma0 = float(p.sigma0)
        self._d0 = float(p.d0)
        self._last = n - 1
        self._rule_velocity = velocity
        self._rule_alpha = alpha
        self._rule_gain = gain
        # Per-interval slopes so that scheduling is one bisect and two fused
        # multiply-adds per step.
        self._inv_width = [1.0 / (velocity[i + 1] - velocity[i]) for i in range(n - 1)]
        self._alpha_slope = [alpha[i + 1] - alpha[i] for i in range(n - 1)]
        self._gain_slope = [gain[i + 1] - gain[i] for i in range(n - 1)]

    @staticmethod
    def _gains(parameters, n):
        """The injection gains ``L_1 .. L_n`` [1]."""
        return [float(x) for x in parameters.rule_gain[:n]]

    def compensate(self, state, v, r, qd_ref, h):
        velocity = self._rule_velocity
        k = bisect_right(velocity, v) - 1
        if k < 0:
            a = self._rule_alpha[0]
            gain = self._rule_gain[0]
        elif k >= self._last:
            a = self._rule_alpha[-1]
            gain = self._rule_gain[-1]
        else:
            w = (v - velocity[k]) * self._inv_width[k]
            a = self._rule_alpha[k] + w * self._alpha_slope[k]
            gain = self._rule_gain[k] + w * self._gain_slope[k]
        u = v + gain * r
        if self._ramp:
            z_hat, z_comp, _, state = self.advance(state, a, u, h)
            return self._sigma0 * z_comp + self._d0 * v, z_hat, state
        # SampledObserver._advance_hold written out: the paper's default path, one call less per sample.
        z_hat, u_prev, _ = state
        x = a * h
        em1 = math.expm1(x) if x != 0.0 else 0.0
        phi = em1 / a if x != 0.0 else h
        return self._sigma0 * z_hat + self._d0 * v, z_hat, (z_hat + em1 * z_hat + phi * u, u_prev, 0.0)


class FuzzyModel(FuzzyObserver):
    """The fuzzy model as compensation: the observer without injection (``L = 0``)."""

    @staticmethod
    def _gains(parameters, n):
        return [0.0] * n


FUZZY_MODEL_MODE = ControllerMode(
    number=2, name="FUZZY_MODEL", label="fuzzy model",
    summary="fuzzy model compensation, no injection (L = 0)",
    torque="the fuzzy model as compensation, `L = 0` (Fig. 8)",
    parameters=_FUZZY_MODEL_PARAMETERS,
    compensation=FuzzyModel)

FUZZY_OBSERVER_MODE = ControllerMode(
    number=3, name="FUZZY_OBSERVER", label="fuzzy observer",
    summary="fuzzy observer-compensator with scheduled injection gains L_i",
    torque="the observer with scheduled gains `L_i` (Fig. 9)",
    parameters=_FUZZY_MODEL_PARAMETERS + ("rule_gain",),
    compensation=FuzzyObserver)
