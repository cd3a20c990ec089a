"""Law 3, LuGre (the default plant): ``z' = v - sigma0 |v| z / g(v)``, ``F = sigma0 z + sigma1 z' + sigma2 v``.

Its step is :func:`servo_cosim.plant.integrator.lugre_advance`, the inlined kernel that returns the
end state without touching the joint, so the step commits at the end and needs no saved
copy of the joint.

Standard library only: this module runs inside the FMU.
"""
from ..integrator import bristle_constants, lugre_advance
from ..friction import lugre_rates
from .base import Field, FrictionLaw, bristle_deflection, bristle_friction, needs_coulomb_levels

_INF = float("inf")


def start(joint, p):
    joint._z = float(p.z0)
    joint._constants = bristle_constants(p)
    joint._stribeck = None  # the kernel's Stribeck term at the end of the last step


def step(joint, h, tau_app):
    q, v, z, h_sub, n_substeps, n_rejected, F, qdd, stribeck = lugre_advance(
        joint._q, joint._v, joint._z, joint._h_sub, h, tau_app, joint._constants, joint._stribeck)
    if not -_INF < qdd < _INF:  # F is finite when qdd is
        raise FloatingPointError(f"the joint's acceleration overflows at v = {v!r} rad/s, "
                                 f"tau + tau_load = {tau_app!r} N.m")
    # Commit: nothing above changed the joint.
    joint._q = joint.q = q
    joint._v = joint.qd = v
    joint._z = joint.bristle_state = z
    joint._h_sub = h_sub
    joint._stribeck = stribeck
    joint.n_substeps = n_substeps
    joint.n_rejected = n_rejected
    joint.qdd = qdd
    joint.friction_torque = F


LAW = FrictionLaw(
    number=3, name="LuGre", constant="LUGRE", label="LuGre",
    summary="LuGre (Canudas de Wit et al., 1995)",
    state_doc="bristle `z`",
    equations="`z' = v - sigma0 abs(v) z / g(v)`, `F = sigma0 z + sigma1 z' + sigma2 v`",
    parameters=("sigma0", "sigma1", "sigma2", "Fc_pos", "Fs_pos", "Fc_neg", "Fs_neg", "vs", "stribeck_exponent",
                "z0"),
    state=(Field("z"),),
    check=needs_coulomb_levels("LuGre"),
    start=start, step=step, friction=bristle_friction, bristle_state=bristle_deflection,
    rates=lugre_rates,
)
