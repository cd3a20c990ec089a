"""What a friction law of the joint is: one :class:`FrictionLaw` entry of the registry.

An entry holds the law's number (the value of ``JointParameters.friction_model``),
its names, the rows of the docs' law table, the parameters it reads, its own
validation, the fields of its state and the functions the joint calls
(:class:`servo_cosim.plant.joint.FrictionJoint`):

``start(joint, p)``
    Set the law's state from the validated parameters ``p`` (``z0`` for instance)
    and anything the law keeps between steps.
``advance(joint, h, tau_app)``
    Integrate the joint over the communication step ``h`` [s] with the applied
    torque ``tau_app`` [N.m] held: ``joint._q``, ``joint._v``, ``joint._h_sub``, the
    law's state fields, ``joint.n_substeps`` and ``joint.n_rejected``. It may raise
    ArithmeticError half-way; the joint then restores what it saved before.
``step(joint, h, tau_app)`` (optional, instead of ``advance``)
    A whole step that also sets the outputs (``q``, ``qd``, ``qdd``,
    ``friction_torque``, ``bristle_state``) and leaves the joint unchanged when it
    raises: for a law whose kernel returns its end state without touching the joint.
``friction(joint, tau_app)``
    Friction torque F [N.m] at the joint's state.
``bristle_state(joint)``
    The ``bristle_state`` output [rad].

The law's state fields are joint attributes: field ``z`` is ``joint._z``. They are
saved, in their order, in the joint's state (:meth:`servo_cosim.plant.joint.FrictionJoint.get_state`).

Standard library only: this module runs inside the FMU.
"""
from dataclasses import dataclass
from typing import Callable, Optional

from ...common.state import Field
from .. import integrator

__all__ = ["FrictionLaw", "Field", "out_of_range", "needs_coulomb_levels", "bristle_advance", "bristle_friction",
           "bristle_deflection"]


@dataclass(frozen=True)
class FrictionLaw:
    """One friction law of the joint (see the module docstring for the functions)."""

    number: int  #: value of ``JointParameters.friction_model``
    name: str  #: short name, as in tables and messages ("LuGre")
    constant: str  #: name of the number's constant in :mod:`plant` ("LUGRE")
    label: str  #: name in the friction_model description ("static/Karnopp")
    summary: str  #: the docs' law table, "law" column (Markdown)
    state_doc: str  #: the docs' law table, "internal state" column
    equations: str  #: the docs' law table, "friction" column
    parameters: tuple  #: the JointParameters fields the law's friction reads
    state: tuple  #: the law's state fields (:class:`servo_cosim.common.state.Field`; a size names a parameter)
    start: Callable
    friction: Callable
    bristle_state: Callable
    check: Callable = lambda p: None  #: law-specific validation of JointParameters, raises ValueError
    advance: Optional[Callable] = None
    step: Optional[Callable] = None
    held: Callable = lambda joint: False  #: True while the joint is held at rest (qdd = 0)
    rates: Optional[Callable] = None  #: bristle laws: ``z' = v + r(v) z`` right-hand side and Jacobian

    def state_fields(self, p):
        """The law's state fields with list sizes resolved from the parameters ``p``."""
        return tuple(f if not isinstance(f.size, str) else Field(f.name, f.kind, getattr(p, f.size))
                     for f in self.state)


def out_of_range(name, value, rule):
    """The ValueError of a parameter out of range, in the words of ``JointParameters.validate``."""
    return ValueError(f"{name} = {value!r} is out of range: {rule}")


def needs_coulomb_levels(who):
    """A ``check`` for laws whose bristle or slip rate divides by g(v): Fc_pos and Fc_neg > 0."""
    def check(p):
        for name in ("Fc_pos", "Fc_neg"):
            if not getattr(p, name) > 0.0:
                raise out_of_range(name, getattr(p, name), f"{who} needs a Coulomb level > 0 N.m")
    return check


def bristle_advance(joint, h, tau_app):
    """``advance`` of a bristle law (``joint._law.rates``): one state ``z``, kinks at ``joint._kinks``."""
    (joint._q, joint._v, joint._z, joint._h_sub, joint.n_substeps, joint.n_rejected, _, _) = integrator.bristle_advance(
        joint._q, joint._v, joint._z, joint._h_sub, h, tau_app, joint._law.rates, joint._p, joint._kinks)


def bristle_friction(joint, tau_app):
    """Friction torque [N.m] of a bristle law (``joint._law.rates``) at the joint's state."""
    return joint._law.rates(joint._v, joint._z, tau_app, joint._p)[6]


def bristle_deflection(joint):
    """The bristle deflection z [rad]."""
    return joint._z
