"""Law 2, Dahl: ``z' = v - sigma0 |v| z / Fc``, ``F = sigma0 z + sigma2 v`` (Fc of the sign of v).

Standard library only: this module runs inside the FMU.
"""
from ..friction import dahl_rates
from .base import Field, FrictionLaw, bristle_advance, bristle_deflection, bristle_friction, needs_coulomb_levels


def start(joint, p):
    joint._z = float(p.z0)
    joint._kinks = (0.0,)  # |v| bends the right-hand side at v = 0


LAW = FrictionLaw(
    number=2, name="Dahl", constant="DAHL", label="Dahl",
    summary="Dahl",
    state_doc="bristle `z`",
    equations="`z' = v - sigma0 abs(v) z / Fc`, `F = sigma0 z + sigma2 v`",
    parameters=("sigma0", "sigma2", "Fc_pos", "Fc_neg", "z0"),
    state=(Field("z"),),
    check=needs_coulomb_levels("Dahl"),
    start=start, advance=bristle_advance, friction=bristle_friction, bristle_state=bristle_deflection,
    rates=dahl_rates,
)
