"""Law 5, generalized Maxwell-slip (Al-Bender et al., 2005): a few elements with forces F_i.

A sticking element: ``F_i' = k_i v``; a slipping one: ``F_i' = sgn(v) C (a_i - F_i / s(v))``
with ``s(v) = sgn(v) g(v)``; ``F = sum F_i + sigma2 v``
(:func:`servo_cosim.plant.friction.gms_element_rates`, :func:`servo_cosim.plant.integrator.gms_advance`).

Standard library only: this module runs inside the FMU.
"""
import math

from .. import integrator
from .base import Field, FrictionLaw, needs_coulomb_levels


def start(joint, p):
    """Element forces k_i z0, clipped to their slip levels a_i min(Fs_pos, Fs_neg); all sticking."""
    n = p.gms_n_elements
    g0 = min(p.Fs_pos, p.Fs_neg)
    joint._forces = [0.0] * n
    for i in range(n):
        limit = p.gms_fraction[i] * g0
        joint._forces[i] = max(-limit, min(limit, p.gms_stiffness[i] * p.z0))
    joint._slipping = [False] * n


def advance(joint, h, tau_app):
    (joint._q, joint._v, joint._h_sub, joint.n_substeps, joint.n_rejected) = integrator.gms_advance(
        joint._q, joint._v, joint._forces, joint._slipping, joint._h_sub, h, tau_app, joint._p)


def friction(joint, tau_app):
    return math.fsum(joint._forces) + joint._p.sigma2 * joint._v


def bristle_state(joint):
    """(sum F_i) / sigma0 [rad]: the deflection of one spring sigma0 with the same elastic force."""
    return math.fsum(joint._forces) / joint._p.sigma0


LAW = FrictionLaw(
    number=5, name="GMS", constant="GMS", label="GMS",
    summary="generalized Maxwell-slip (Al-Bender et al., 2005)",
    state_doc="one force `F_i` per element",
    equations="a sticking element: `F_i' = k_i v`; a slipping one: `F_i' = sgn(v) C (a_i - F_i / s(v))`; "
              "`F = sum F_i + sigma2 v`",
    parameters=("sigma0", "sigma2", "Fc_pos", "Fs_pos", "Fc_neg", "Fs_neg", "vs", "stribeck_exponent",
                "gms_n_elements", "gms_stiffness", "gms_fraction", "gms_attraction", "z0"),
    state=(Field("forces", float, "gms_n_elements"), Field("slipping", bool, "gms_n_elements")),
    check=needs_coulomb_levels("GMS"),
    start=start, advance=advance, friction=friction, bristle_state=bristle_state,
)
