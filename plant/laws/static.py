"""Law 1, static: Coulomb, viscous and Stribeck friction with a Karnopp stick band (no state).

Sliding: ``F = sgn(v) g(v) + sigma2 v``; stuck (v = 0, F = tau_app) while
``|v| < Dv`` and the applied torque is within the break-away level
(:func:`servo_cosim.plant.friction.static_friction`, :func:`servo_cosim.plant.integrator.static_advance`).

Standard library only: this module runs inside the FMU.
"""
from .. import integrator
from ..friction import static_friction
from .base import Field, FrictionLaw


def start(joint, p):
    joint._stuck = joint._v == 0.0
    joint._direction = 1 if joint._v > 0.0 else (-1 if joint._v < 0.0 else 0)


def advance(joint, h, tau_app):
    (joint._q, joint._v, joint._stuck, joint._direction, joint._h_sub, joint.n_substeps,
     joint.n_rejected) = integrator.static_advance(
        joint._q, joint._v, joint._stuck, joint._direction, joint._h_sub, h, tau_app, joint._p)


def friction(joint, tau_app):
    return static_friction(joint._v, joint._stuck, joint._direction, tau_app, joint._p)


LAW = FrictionLaw(
    number=1, name="static", constant="STATIC", label="static/Karnopp",
    summary="Coulomb, viscous and Stribeck, with a Karnopp stick band",
    state_doc="none",
    equations="`F = sgn(v) g(v) + sigma2 v` while sliding; stuck (`v = 0`) while `abs(v) < Dv` and the applied "
              "torque is within the static level",
    parameters=("Fc_pos", "Fs_pos", "Fc_neg", "Fs_neg", "vs", "stribeck_exponent", "sigma2", "karnopp_velocity"),
    # stuck: held at v = 0; direction: side of the last motion (+1 / -1), 0 = none yet
    state=(Field("stuck", bool), Field("direction", int)),
    start=start, advance=advance, friction=friction,
    bristle_state=lambda joint: 0.0,
    held=lambda joint: joint._stuck,
)
