"""Mode 4, ``STATIC_FEEDFORWARD``: static Stribeck feed-forward on the reference velocity.

``F_ss(q_r') = sgn(q_r') g(q_r') + sigma2 q_r'`` with the controller's own
(identified) Stribeck level ``g`` (:class:`~servo_cosim.controller.modes.stribeck.StribeckLevel`),
``F_ss(0) = 0``; a baseline from the literature. No observer: the estimate
stays at ``z_hat0``.

Standard library only: this module runs inside the controller FMU.
"""
from .registry import Compensation, ControllerMode
from .stribeck import STRIBECK_PARAMETERS, StribeckLevel

__all__ = ["MODE"]


class StaticFeedforward(Compensation):
    """Stribeck feed-forward ``F_ss(q_r')`` [N.m]."""

    def __init__(self, parameters):
        super().__init__(parameters)
        self._level = StribeckLevel(parameters).level
        self._sigma2 = float(parameters.sigma2)

    def compensate(self, state, v, r, qd_ref, h):
        if qd_ref > 0.0:
            friction = self._level(qd_ref) + self._sigma2 * qd_ref
        elif qd_ref < 0.0:
            friction = -self._level(qd_ref) + self._sigma2 * qd_ref
        else:
            friction = 0.0
        return friction, state[0], state


MODE = ControllerMode(
    number=4, name="STATIC_FEEDFORWARD", label="static feed-forward",
    summary="static Stribeck feed-forward on q_r'",
    torque="`J q_r'' + K r + F_ss(q_r')`, `F_ss(v) = sgn(v) g(v) + sigma2 v`",
    parameters=STRIBECK_PARAMETERS,
    compensation=StaticFeedforward)
