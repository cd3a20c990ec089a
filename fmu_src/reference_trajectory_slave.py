"""FMU ``ReferenceTrajectory``: reference position (with analytic derivatives) and torque.

The parameters are the fields of :class:`controller.TrajectoryParameters`.
After ``doStep(t, h)`` the outputs belong to ``t + h``.
"""
from pythonfmu.default_experiment import DefaultExperiment

from core_slave import CoreSlave
from servo_cosim.controller import ReferenceTrajectory as TrajectoryCore
from servo_cosim.controller import TrajectoryParameters

class ReferenceTrajectory(CoreSlave):
    """Reference profiles: the paper's eq. 13, sine, velocity segments, torque triangle, step."""

    core_class = TrajectoryCore
    parameters_class = TrajectoryParameters
    description = "Reference trajectory generator (paper eq. 13 and identification profiles)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=100.0, step_size=0.001)

    def _start_core(self):
        # The profile is a function of absolute time: start where the experiment starts.
        self.core.reset(self.start_time)
