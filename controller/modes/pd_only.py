"""Mode 1, ``PD_ONLY``: the PD tracking law alone, no friction compensation (the paper's Fig. 7).

Standard library only: this module runs inside the controller FMU.
"""
from .registry import Compensation, ControllerMode

__all__ = ["MODE"]


class NoCompensation(Compensation):
    """No friction term; the estimate stays at ``z_hat0`` (no observer runs)."""

    def compensate(self, state, v, r, qd_ref, h):
        return 0.0, state[0], state


MODE = ControllerMode(
    number=1, name="PD_ONLY", label="PD only",
    summary="PD only: tau = J q_r'' + K r",
    torque="`J q_r'' + K r` (the paper's Fig. 7)",
    parameters=(),
    compensation=NoCompensation)
