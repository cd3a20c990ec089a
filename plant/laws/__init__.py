"""The registry of the joint's friction laws: one :class:`FrictionLaw` per law, by number.

The joint's dispatch (:class:`servo_cosim.plant.joint.FrictionJoint`), the ``friction_model``
parameter's description, range and validation (:mod:`servo_cosim.plant.parameters`), the FMU's
description and the docs' law table all read :data:`FRICTION_LAWS`. A new law is a
module here with its ``LAW`` entry (see :mod:`servo_cosim.plant.laws.base`) and one line below.

Standard library only: this package runs inside the FMU.
"""
from . import dahl, gms, local_ts, lugre, static
from .base import FrictionLaw

#: friction_model number -> law, in number order.
FRICTION_LAWS = {law.number: law for law in sorted((
    static.LAW,
    dahl.LAW,
    lugre.LAW,
    local_ts.LAW,
    gms.LAW,
), key=lambda law: law.number)}

__all__ = ["FRICTION_LAWS", "FrictionLaw", "friction_law"]


def friction_law(number):
    """The law of ``friction_model`` = ``number``; ValueError naming the registered ones when none is."""
    law = FRICTION_LAWS.get(number)
    if law is None:
        raise ValueError(f"friction_model = {number!r} is out of range: {accepted_values()}")
    return law


def accepted_values():
    """The rule of ``friction_model`` in words: ``must be 1 (static), 2 (Dahl), ... or 5 (GMS)``."""
    items = [f"{n} ({law.name})" for n, law in FRICTION_LAWS.items()]
    return "must be " + (", ".join(items[:-1]) + " or " + items[-1] if len(items) > 1 else items[0])
