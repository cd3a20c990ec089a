"""The sampled friction observer shared by the fuzzy and the LuGre modes (docs/method.md#sampling).

Both observers are ``z_hat' = a z_hat + u`` with a pole ``a`` [1/s] and an
input ``u`` [rad/s] that the mode computes from the samples at ``t``
(fuzzy: ``a = alpha(v)``, ``u = v + L(v) r``; LuGre: ``a = -sigma0 |v| / g(v)``,
``u = v + k r``). :class:`SampledObserver` advances the estimate over the
hold interval by the exact solution for frozen ``a`` and ``u``
(``observer_discretization = 1``) or, with the ramp option (2), first
completes the previous step for an input linear between the samples and
returns the model's mean over the coming hold interval.

Standard library only: this module runs inside the controller FMU.
"""
import math

from ..laws import ramp_weight
from .registry import Compensation

__all__ = ["SampledObserver"]


class SampledObserver(Compensation):
    """Base of the observer modes: the state and its exact step over one hold interval.

    State: ``z_next`` (the estimate at the next sample) [rad], ``u_prev`` (the
    input at the previous sample, ramp option) [rad/s] and ``ramp_gain`` (the
    weight of the input's change in completing the previous step) [s].
    """

    STATE = ("z_next", "u_prev", "ramp_gain")

    def __init__(self, parameters):
        super().__init__(parameters)
        # One of the two steps, chosen once: the per-sample path has no branch on the option.
        self.advance = self._advance_ramp if int(parameters.observer_discretization) == 2 else self._advance_hold

    def initial_state(self, z_hat0):
        return (z_hat0, 0.0, 0.0)

    @staticmethod
    def _advance_hold(state, a, u, h):
        """Zero-order hold: ``z_hat(t + h) = exp(a h) z_hat + (exp(a h) - 1) / a u`` (``h u`` at ``a = 0``).

        Parameters
        ----------
        state : tuple of float
            ``(z_next, u_prev, ramp_gain)`` at ``t``.
        a : float
            Frozen pole [1/s], <= 0.
        u : float
            Frozen input [rad/s].
        h : float
            Hold interval [s], > 0.

        Returns
        -------
        z_hat : float
            The estimate at ``t`` [rad].
        z_comp : float
            The estimate the friction term uses [rad] (here ``z_hat``).
        rate : float
            ``z_hat'`` at ``t`` [rad/s].
        state : tuple of float
            The state at ``t + h``.
        """
        z_hat, u_prev, _ = state
        x = a * h
        em1 = math.expm1(x) if x != 0.0 else 0.0
        phi = em1 / a if x != 0.0 else h  # the limit h at a h = 0
        return z_hat, z_hat, a * z_hat + u, (z_hat + em1 * z_hat + phi * u, u_prev, 0.0)

    @staticmethod
    def _advance_ramp(state, a, u, h):
        """Ramp input: complete the previous step, advance, and return the hold-interval mean.

        Same parameters and results as :meth:`_advance_hold`; ``z_comp`` is the
        model's mean over ``[t, t + h]`` and ``rate`` the mean rate.
        """
        z_hat, u_prev, ramp_gain = state
        z_hat += ramp_gain * (u - u_prev)  # the previous step, for an input linear between samples
        x = a * h
        em1 = math.expm1(x) if x != 0.0 else 0.0
        phi = em1 / a if x != 0.0 else h
        z_next = z_hat + em1 * z_hat + phi * u
        c2 = h * ramp_weight(x)
        return z_hat, (phi / h) * z_hat + c2 * u, (z_next - z_hat) / h, (z_next, u, c2)
