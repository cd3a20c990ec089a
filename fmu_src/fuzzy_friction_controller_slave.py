"""FMU ``FuzzyFrictionController``: the fuzzy friction observer-compensator.

The parameters are the fields of :class:`controller.ControllerParameters`. A
sampled controller with a zero-order hold: ``doStep(t, h)`` samples the inputs
at ``t`` and afterwards ``tau`` is the torque to hold over ``[t, t + h]`` (run
it before the plant).

The default gains are designed for a communication step of 1 ms: keep the step
at 1 ms or below. From 2 ms on, the held friction compensation destabilizes
the presliding mode (modes 2 and 3; see :mod:`servo_cosim.controller.core`).

``disturbance_observer = 1`` adds the disturbance estimate (an extended-state
observer, ``disturbance_bandwidth`` [rad/s]) to any mode, and
``velocity_source = 3`` takes the velocity from it.
"""
from pythonfmu.default_experiment import DefaultExperiment

from core_slave import CoreSlave
from servo_cosim.controller import ControllerParameters
from servo_cosim.controller import FuzzyFrictionController as ControllerCore
from servo_cosim.controller import modes

class FuzzyFrictionController(CoreSlave):
    """Takagi-Sugeno friction observer plus PD tracking law, with baseline modes."""

    core_class = ControllerCore
    parameters_class = ControllerParameters
    description = ("Fuzzy (Takagi-Sugeno) friction observer-compensator with PD tracking law; baselines: "
                   + ", ".join(mode.label for mode in modes.MODES.values() if mode.number != modes.DEFAULT_MODE))
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)
