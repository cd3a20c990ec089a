"""FMU ``FrictionJoint``: the friction-laden robot joint of docs/method.md#plant.

The parameters are the fields of :class:`plant.JointParameters`. After
``doStep(t, h)`` the outputs belong to ``t + h``; the inputs are held
constant over ``[t, t + h]``.
"""
from pythonfmu.default_experiment import DefaultExperiment

from core_slave import CoreSlave
from servo_cosim.plant import FrictionJoint as JointCore
from servo_cosim.plant import FRICTION_LAWS, JointParameters

class FrictionJoint(CoreSlave):
    """Robot joint J q'' = tau + tau_load - F with a selectable friction law."""

    core_class = JointCore
    parameters_class = JointParameters
    description = (f"Robot joint with friction ({', '.join(law.label for law in FRICTION_LAWS.values())}), "
                   "stiff-accurate internal integration, encoder quantization")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)
