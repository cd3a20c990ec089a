"""Runtime constraints of controller/: standard library and common/ only; sampled loop sanity."""
import ast
import math
import pathlib
import sys

import pytest

from servo_cosim import controller
from servo_cosim.controller import ControllerParameters, FuzzyFrictionController, ReferenceTrajectory, scheduled

PACKAGE = pathlib.Path(controller.__file__).parent


def test_controller_package_imports_only_the_standard_library():
    for path in PACKAGE.glob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level > 0:
                    continue  # relative import inside the package
                names = [node.module]
            else:
                continue
            for name in names:  # common/: the package the cores share, bundled into every FMU
                assert name.split(".")[0] in sys.stdlib_module_names | {"common"}, f"{path.name} imports {name}"


def ts_plant_step(state, tau, h, p, substeps=20):
    """Advance the controller's own TS model joint over h with torque held (fine exact-z substeps)."""
    q, v, z = state
    dt = h / substeps
    n = p.n_rules
    for _ in range(substeps):
        alpha = scheduled(v, p.rule_alpha, p.rule_velocity, n)
        x = alpha * dt
        z = math.exp(x) * z + (math.expm1(x) / alpha if x else dt) * v
        v += dt * (tau - p.sigma0 * z - p.d0 * v) / p.J
        q += dt * v
    return q, v, z


def sampled_rms(mode, discretization=1, seconds=8.0, h=1e-3):
    p = ControllerParameters(mode=mode, observer_discretization=discretization)
    controller_ = FuzzyFrictionController(p)
    controller_.reset()
    trajectory = ReferenceTrajectory()
    trajectory.reset(20.0)  # large envelope: fast motion and reversals
    state = (trajectory.q_ref, trajectory.qd_ref, 0.0)
    total, steps = 0.0, int(round(seconds / h))
    for _ in range(steps):
        controller_.q_ref, controller_.qd_ref, controller_.qdd_ref = (trajectory.q_ref, trajectory.qd_ref,
                                                                       trajectory.qdd_ref)
        controller_.q, controller_.qd = state[0], state[1]
        controller_.step(h)  # controller first: tau for [t, t + h]
        state = ts_plant_step(state, controller_.tau, h, p)
        trajectory.step(h)
        total += controller_.tracking_error ** 2
    return math.sqrt(total / steps)


@pytest.mark.slow
def test_sampled_mode_3_against_its_own_model():
    pd = sampled_rms(1)
    fuzzy = sampled_rms(3)
    ramp = sampled_rms(3, discretization=2)
    # Only sampling separates the loop from exact compensation here.
    assert fuzzy < pd / 50.0
    assert ramp < fuzzy
