"""Law 4, the paper's local Takagi-Sugeno model: ``z' = alpha(v) z + v``, ``F = sigma0 z + d0 v``.

``alpha(v)`` interpolates the rule eigenvalues between the rule velocities
(:func:`servo_cosim.plant.friction.local_ts_rates`); ``d0`` is ``sigma2``.

Standard library only: this module runs inside the FMU.
"""
from ..friction import local_ts_rates
from .base import Field, FrictionLaw, bristle_advance, bristle_deflection, bristle_friction


def start(joint, p):
    joint._z = float(p.z0)
    joint._kinks = tuple(p.ts_rule_velocity[:p.ts_n_rules])  # alpha(v) bends at the rule velocities


LAW = FrictionLaw(
    number=4, name="local TS", constant="LOCAL_TS", label="local TS",
    summary="the paper's local fuzzy model ([below](#fuzzy-friction-model))",
    state_doc="`z`",
    equations="`z' = alpha(v) z + v`, `F = sigma0 z + d0 v`",
    parameters=("sigma0", "sigma2", "ts_n_rules", "ts_rule_velocity", "ts_rule_alpha", "z0"),
    state=(Field("z"),),
    start=start, advance=bristle_advance, friction=bristle_friction, bristle_state=bristle_deflection,
    rates=local_ts_rates,
)
