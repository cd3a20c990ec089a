"""Controller and reference-trajectory cores of servo-cosim (pure Python, standard library only).

These cores run inside FMI 2.0 co-simulation FMUs (see ``fmu_src/``):

* :class:`FuzzyFrictionController` with :class:`ControllerParameters`: the
  paper's Takagi-Sugeno friction observer-compensator
  (docs/method.md#observer-and-control) plus baseline modes, sampled with a zero-order hold (timing contract in
  :mod:`servo_cosim.controller.core`);
* :class:`ReferenceTrajectory` with :class:`TrajectoryParameters`: the paper's
  eq. 13 and the identification profiles (:mod:`servo_cosim.controller.trajectory`).

The controller modes are one entry each in :mod:`servo_cosim.controller.modes` (the
registry ``servo_cosim.controller.modes.MODES``); the cores' saved states are named
fields (:mod:`servo_cosim.controller.state`). The continuous-time laws are pure
functions in :mod:`servo_cosim.controller.fuzzy`, :mod:`servo_cosim.controller.laws` and
:mod:`servo_cosim.controller.stability`.
"""
from . import disturbance
from .core import FuzzyFrictionController
from .fuzzy import (PAPER_FRICTION_LEVEL, PAPER_RULE_VELOCITY, alphas_from_levels, memberships,
                    rule_interval, scheduled)
from .laws import (control_torque, exact_linear_step, filtered_error, lugre_friction_estimate,
                   lugre_observer_rate, observer_rate, static_friction, stribeck_level)
from .parameters import (DEFAULT_RULE_ALPHA, DEFAULT_RULE_GAIN, FUZZY_MODEL, FUZZY_OBSERVER, LUGRE_OBSERVER, MAX_RULES,
                         MODES, PD_ONLY, STATIC_FEEDFORWARD, ControllerParameters)
from .stability import error_dynamics_matrix, error_poles, schedule_report
from .trajectory import ReferenceTrajectory, TrajectoryParameters

__all__ = [
    "ControllerParameters",
    "FuzzyFrictionController",
    "TrajectoryParameters",
    "ReferenceTrajectory",
    "PAPER_RULE_VELOCITY",
    "PAPER_FRICTION_LEVEL",
    "DEFAULT_RULE_ALPHA",
    "DEFAULT_RULE_GAIN",
    "MAX_RULES",
    "MODES",
    "PD_ONLY",
    "FUZZY_MODEL",
    "FUZZY_OBSERVER",
    "STATIC_FEEDFORWARD",
    "LUGRE_OBSERVER",
    "alphas_from_levels",
    "memberships",
    "rule_interval",
    "scheduled",
    "filtered_error",
    "observer_rate",
    "control_torque",
    "stribeck_level",
    "static_friction",
    "lugre_observer_rate",
    "lugre_friction_estimate",
    "exact_linear_step",
    "error_dynamics_matrix",
    "error_poles",
    "schedule_report",
]
