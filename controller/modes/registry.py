"""What one controller mode is: :class:`ControllerMode`, an entry of :data:`servo_cosim.controller.modes.MODES`.

Standard library only: this module runs inside the controller FMU.
"""
from dataclasses import dataclass

__all__ = ["ControllerMode", "Compensation"]


@dataclass(frozen=True)
class ControllerMode:
    """One controller mode: its FMU number, its names, the parameters it reads and its step logic.

    Attributes
    ----------
    number : int
        The FMU parameter ``mode`` that selects it (1, 2, ...).
    name : str
        Its constant in the paper's vocabulary, e.g. ``"FUZZY_OBSERVER"``
        (the paper's five are also constants of :mod:`servo_cosim.controller.parameters`).
    label : str
        A few words for lists, e.g. ``"fuzzy observer"`` (the ``mode``
        parameter's description names every mode by it).
    summary : str
        What it does in one line (``servo_cosim.controller.parameters.MODES``, warnings).
    torque : str
        The torque it applies, as docs/method.md writes it.
    parameters : tuple of str
        The friction-model parameters it reads (FMI names without an array
        index); the others make no difference in this mode.
    compensation : type
        Its step logic, a :class:`Compensation` subclass.
    """

    number: int
    name: str
    label: str
    summary: str
    torque: str
    parameters: tuple
    compensation: type


class Compensation:
    """The step logic of one mode: the friction term it adds to the PD torque, and its state.

    A subclass reads its parameters in ``__init__(parameters)`` (a validated
    :class:`controller.ControllerParameters`; they do not change until the
    next reset) and names its state in :attr:`STATE`. The state itself is a
    tuple of floats in the order of :attr:`STATE`, held by the controller:
    :meth:`compensate` takes the state at ``t`` and returns the one at
    ``t + h`` without changing anything, so that a step is all or nothing
    (the controller keeps the new state only when the whole step succeeded)
    and saving and restoring go by these names.
    """

    #: Names of the state's entries [rad unless said otherwise]; ``z_next`` first:
    #: the friction state estimate for the next sample (``z_hat0`` for good in a
    #: mode without an observer).
    STATE = ("z_next",)

    def __init__(self, parameters):
        pass

    def initial_state(self, z_hat0):
        """The state after a reset, with the friction estimate ``z_hat0`` [rad]."""
        return (z_hat0,)

    def compensate(self, state, v, r, qd_ref, h):
        """The friction compensation for ``[t, t + h]`` from the samples at ``t``.

        Parameters
        ----------
        state : tuple of float
            The mode's state at ``t`` (entries as named in :attr:`STATE`).
        v : float
            Joint velocity used by the controller [rad/s].
        r : float
            Filtered tracking error ``e' + lambda e`` [rad/s].
        qd_ref : float
            Reference velocity [rad/s].
        h : float
            Communication step [s], > 0.

        Returns
        -------
        friction : float
            Friction compensation added to ``J q_r'' + K r`` [N.m].
        z_hat : float
            Friction state estimate that produced it [rad].
        state : tuple of float
            The mode's state at ``t + h``.
        """
        raise NotImplementedError
