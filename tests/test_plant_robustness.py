"""Random plants, torques and step sizes: the joint stays finite, passive and consistent."""
import math

import pytest

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from servo_cosim.plant import GMS, LUGRE, STATIC, FrictionJoint, JointParameters


@st.composite
def plants(draw):
    law = draw(st.sampled_from([1, 2, 3, 4, 5]))
    fc_pos = draw(st.floats(0.002, 0.1))
    fc_neg = draw(st.floats(0.002, 0.1))
    return JointParameters(
        friction_model=law,
        J=draw(st.sampled_from([1e-4, 1e-3, 1e-2])),
        sigma0=draw(st.sampled_from([100.0, 980.0, 1e4])),
        sigma1=draw(st.sampled_from([0.0, 0.1, 1.0, 3.0])),
        sigma2=draw(st.sampled_from([0.0, 0.05, 0.5])),
        Fc_pos=fc_pos, Fs_pos=fc_pos * draw(st.floats(1.0, 5.0)),
        Fc_neg=fc_neg, Fs_neg=fc_neg * draw(st.floats(1.0, 5.0)),
        vs=draw(st.sampled_from([0.001, 0.02, 0.2])),
        stribeck_exponent=draw(st.sampled_from([0.5, 1.0, 2.0, 3.0])),
        qd0=draw(st.sampled_from([0.0, 0.3, -2.0])),
        z0=draw(st.sampled_from([0.0, 1e-5, -5e-5])),
    )


def stored_energy(joint):
    p = joint.parameters
    if p.friction_model == STATIC:
        return 0.0
    if p.friction_model == GMS:
        return sum(f * f / (2.0 * k) for f, k in zip(joint._forces, p.gms_stiffness))
    return 0.5 * p.sigma0 * joint.bristle_state ** 2


def provably_passive(p):
    """Laws whose friction power F v is at least the rate of their stored energy, pointwise.

    Static: F v >= 0. Dahl: F v - d/dt(sigma0 z^2 / 2) = sigma0^2 |v| z^2 / Fc + sigma2 v^2.
    Local TS: -sigma0 alpha z^2 + d0 v^2 (alpha <= 0). LuGre only with sigma1 = 0: its
    sigma1 z' v term can be negative away from steady sliding (LuGre is not passive for
    every sigma1, Barabanov & Ortega 2000). GMS's slip law is an attraction, not a
    spring-block energy balance, so no pointwise bound is claimed for it either (the
    closed-cycle checks in test_plant_physics.py cover both with the default plant).
    """
    if p.friction_model == LUGRE:
        return p.sigma1 == 0.0
    return p.friction_model != GMS


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(p=plants(), torques=st.lists(st.tuples(st.floats(-0.5, 0.5), st.sampled_from([1e-5, 1e-4, 1e-3, 1e-2, 0.1])),
                                    min_size=3, max_size=12))
def test_random_plants_stay_finite_and_passive(p, torques):
    joint = FrictionJoint(p)
    e0 = stored_energy(joint) + 0.5 * p.J * joint.qd ** 2
    work_in = 0.0
    for tau, h in torques:
        joint.tau = tau
        q_old = joint.q
        joint.step(h)
        work_in += tau * (joint.q - q_old)
        for name in ("q", "qd", "qdd", "friction_torque", "bristle_state", "q_measured"):
            assert math.isfinite(getattr(joint, name)), name
        if provably_passive(p):
            # passivity with the kinetic energy included (qd0 may be non-zero)
            dissipated = work_in + e0 - 0.5 * p.J * joint.qd ** 2 - stored_energy(joint)
            assert dissipated >= -1e-9 * max(1.0, abs(work_in) + e0)


def test_large_torque_and_huge_velocity():
    joint = FrictionJoint(JointParameters(friction_model=LUGRE))
    joint.tau = 5.0
    for _ in range(100):
        joint.step(1e-3)
    # near the viscous limit tau / sigma2 = 100 rad/s: bristle rate ~ 1e7 1/s, still stable
    assert 20.0 < joint.qd < 101.0
    assert abs(joint.bristle_state - joint.parameters.Fc_pos / joint.parameters.sigma0) < 1e-9


def _outputs(joint):
    return (joint.q, joint.qd, joint.qdd, joint.friction_torque, joint.bristle_state, joint.q_measured)


@pytest.mark.parametrize("law", [1, 2, 3, 4, 5])
def test_a_failed_step_leaves_state_and_outputs_as_they_were(law):
    joint = FrictionJoint(JointParameters(friction_model=law))
    joint.tau = 0.05
    for _ in range(20):
        joint.step(1e-3)
    outputs, state = _outputs(joint), joint.state_by_name()
    joint.tau = 1e300  # the integration overflows
    with pytest.raises(ArithmeticError):
        joint.step(1e-3)
    assert _outputs(joint) == outputs
    after = joint.state_by_name()
    assert after.pop("tau") == 1e300 and {**after, "tau": state["tau"]} == state


@pytest.mark.parametrize("law", [1, 2, 3, 4, 5])
def test_restoring_a_state_restores_the_outputs_even_after_new_inputs(law):
    joint = FrictionJoint(JointParameters(friction_model=law))
    joint.tau = 0.07
    for _ in range(30):
        joint.step(1e-3)
    saved, outputs = joint.get_state(), _outputs(joint)
    joint.tau = -0.3  # set for the next step, which is never taken
    joint.set_state(saved)
    assert _outputs(joint) == outputs
