"""Plant core of servo-cosim: one robot joint with friction (docs/method.md#plant).

``J q'' = tau + tau_load - F`` with a selectable friction law (the registry
:data:`FRICTION_LAWS` of :mod:`servo_cosim.plant.laws`: static/Karnopp, Dahl, LuGre, the paper's
local Takagi-Sugeno model, generalized Maxwell-slip), integrated
with an adaptive L-stable Rosenbrock method inside each communication step.

Pure Python, standard library only: it runs inside the FrictionJoint FMU.
"""
from .parameters import (DAHL, FRICTION_MODEL_NAMES, GMS, GMS_MAX_ELEMENTS, LOCAL_TS, LUGRE, STATIC,
                         TS_MAX_RULES, JointParameters)
from .joint import FrictionJoint
from .laws import FRICTION_LAWS, FrictionLaw

__all__ = [
    "JointParameters", "FrictionJoint", "FRICTION_LAWS", "FrictionLaw",
    "STATIC", "DAHL", "LUGRE", "LOCAL_TS", "GMS", "FRICTION_MODEL_NAMES",
    "TS_MAX_RULES", "GMS_MAX_ELEMENTS",
]
