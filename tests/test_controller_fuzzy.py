"""Rule memberships, centre-average scheduling and local poles from friction levels."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from servo_cosim.controller import (DEFAULT_RULE_ALPHA, PAPER_FRICTION_LEVEL, PAPER_RULE_VELOCITY, ControllerParameters,
                        alphas_from_levels, memberships, scheduled, stribeck_level)

N = len(PAPER_RULE_VELOCITY)


def rule_sets():
    """Strictly increasing rule velocities, 2..15 of them."""
    return (st.lists(st.floats(-5.0, 5.0, allow_nan=False), min_size=2, max_size=15, unique=True)
            .map(sorted)
            .filter(lambda v: min(np.diff(v)) > 1e-6))


@settings(max_examples=300, deadline=None, database=None)
@given(velocities=rule_sets(), v=st.floats(-10.0, 10.0, allow_nan=False))
def test_memberships_are_a_partition_of_unity(velocities, v):
    mu = memberships(v, velocities, len(velocities))
    assert len(mu) == len(velocities)
    assert all(0.0 <= m <= 1.0 for m in mu)
    assert sum(mu) == pytest.approx(1.0, abs=1e-12)
    assert sum(1 for m in mu if m > 0.0) <= 2


@settings(max_examples=300, deadline=None, database=None)
@given(velocities=rule_sets(), v=st.floats(-10.0, 10.0, allow_nan=False), data=st.data())
def test_scheduling_is_linear_interpolation(velocities, v, data):
    values = data.draw(st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=len(velocities),
                                max_size=len(velocities)))
    n = len(velocities)
    blended = scheduled(v, values, velocities, n)
    # numpy.interp holds the end values constant, like the saturating end rules.
    assert blended == pytest.approx(float(np.interp(v, velocities, values)), rel=1e-9, abs=1e-7)
    mu = memberships(v, velocities, n)
    assert blended == pytest.approx(sum(m * x for m, x in zip(mu, values)), rel=1e-9, abs=1e-7)


def test_memberships_are_exactly_one_at_the_rule_velocities():
    for i, v in enumerate(PAPER_RULE_VELOCITY):
        mu = memberships(v, PAPER_RULE_VELOCITY, N)
        assert mu[i] == 1.0
        assert all(m == 0.0 for j, m in enumerate(mu) if j != i)


def test_end_rules_saturate_beyond_the_outer_points():
    assert memberships(-50.0, PAPER_RULE_VELOCITY, N)[0] == 1.0
    assert memberships(50.0, PAPER_RULE_VELOCITY, N)[-1] == 1.0
    assert memberships(math.inf, PAPER_RULE_VELOCITY, N)[-1] == 1.0


def test_triangles_reach_zero_at_the_neighbours():
    # Halfway between -0.002 and 0 each of the two rules weighs 1/2.
    mu = memberships(-0.001, PAPER_RULE_VELOCITY, N)
    assert mu[2] == pytest.approx(0.5) and mu[3] == pytest.approx(0.5)
    mu = memberships(0.101, PAPER_RULE_VELOCITY, N)
    assert mu[4] == pytest.approx((0.2 - 0.101) / 0.198) and mu[5] == pytest.approx((0.101 - 0.002) / 0.198)


def test_only_the_first_n_rules_are_used():
    velocities = [-1.0, 0.0, 1.0, -7.0, 99.0]  # trailing garbage beyond n = 3
    assert memberships(5.0, velocities, 3) == [0.0, 0.0, 1.0]
    assert scheduled(0.5, [0.0, 2.0, 4.0, 100.0, -100.0], velocities, 3) == pytest.approx(3.0)


def test_alphas_from_levels_paper_values():
    alphas = alphas_from_levels(PAPER_RULE_VELOCITY, PAPER_FRICTION_LEVEL, 980.0)
    expected = [-980.0 * abs(v) / F if v else 0.0 for v, F in zip(PAPER_RULE_VELOCITY, PAPER_FRICTION_LEVEL)]
    assert alphas == pytest.approx(expected)
    assert alphas[3] == 0.0
    # docs/method.md#sampling: |alpha| Ts reaches 13 at 0.2 rad/s and 1 kHz.
    assert abs(alphas[5]) * 1e-3 == pytest.approx(13.07, abs=0.01)
    assert list(DEFAULT_RULE_ALPHA) == pytest.approx(alphas)
    assert ControllerParameters().rule_alpha[:N] == pytest.approx(alphas)


def test_alphas_equal_method_formula_with_total_levels():
    d0, sigma0 = 0.05, 980.0
    alphas = alphas_from_levels(PAPER_RULE_VELOCITY, PAPER_FRICTION_LEVEL, sigma0)
    for v, F, alpha in zip(PAPER_RULE_VELOCITY, PAPER_FRICTION_LEVEL, alphas):
        if v == 0.0:
            continue
        total = F + d0 * abs(v)
        assert alpha == pytest.approx(-sigma0 * abs(v) / (total - d0 * abs(v)))


def test_steady_sliding_of_the_local_model_reproduces_the_levels():
    # In steady sliding at v_i: z = -v_i / alpha_i, F = sigma0 z + d0 v_i = sgn(v_i) F_i + d0 v_i.
    sigma0, d0 = 980.0, 0.05
    alphas = alphas_from_levels(PAPER_RULE_VELOCITY, PAPER_FRICTION_LEVEL, sigma0)
    for v, F, alpha in zip(PAPER_RULE_VELOCITY, PAPER_FRICTION_LEVEL, alphas):
        if v == 0.0:
            continue
        friction = sigma0 * (-v / alpha) + d0 * v
        assert friction == pytest.approx(math.copysign(F, v) + d0 * v)


def test_paper_levels_match_the_default_true_plant_stribeck_curve():
    for v, F in zip(PAPER_RULE_VELOCITY, PAPER_FRICTION_LEVEL):
        if v == 0.0:
            continue
        g = stribeck_level(v, 0.015, 0.06, 0.02, 0.08, 0.02, 2.0)
        assert F == pytest.approx(g, rel=0.01, abs=0)


def test_alphas_from_levels_rejects_bad_input():
    with pytest.raises(ValueError, match="friction_level\\[2\\]"):
        alphas_from_levels([-1.0, -0.2, 0.0], [0.02, 0.0, 0.0], 980.0)
    with pytest.raises(ValueError, match="sigma0"):
        alphas_from_levels([-1.0, 1.0], [0.02, 0.02], -1.0)
    with pytest.raises(ValueError, match="same length"):
        alphas_from_levels([-1.0, 1.0], [0.02], 980.0)


def test_alphas_from_levels_messages():
    for args, message in (
            (([-1.0, -0.2, 0.0], [0.02, 0.0, 0.0], 980.0),
             "friction_level[2] = 0.0 at rule velocity -0.2 rad/s is invalid: must be finite and > 0"),
            (([-1.0, 1.0], [0.02, math.inf], 980.0),
             "friction_level[2] = inf at rule velocity 1.0 rad/s is invalid: must be finite and > 0"),
            (([-1.0, 1.0], [0.02, 0.02], math.inf), "sigma0 = inf is invalid: must be finite and > 0"),
            (([-1.0, 1.0], [0.02, 0.02], 0.0), "sigma0 = 0.0 is invalid: must be finite and > 0"),
            (([-1.0, 1.0], [0.02], 980.0),
             "rule_velocity and friction_level must have the same length (got 2 and 1)")):
        with pytest.raises(ValueError) as info:
            alphas_from_levels(*args)
        assert str(info.value) == message
    # the level at v = 0 is not used (alpha = 0 there), whatever it is
    assert alphas_from_levels([-1.0, 0.0, 1.0], [0.02, math.nan, 0.015], 980.0) == [-49000.0, 0.0, -980.0 / 0.015]
    assert alphas_from_levels([-0.2, 0.2], [0.02, 0.01], 0.5) == [-5.0, -10.0]  # any sigma0 > 0
