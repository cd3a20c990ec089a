"""ControllerParameters: FMU-facing declaration (order, units, types) and validation."""
import dataclasses
import math

import pytest

from servo_cosim.controller import ControllerParameters, FuzzyFrictionController

EXPECTED_ORDER = [
    "mode", "J", "K", "lambda_", "sigma0", "d0", "n_rules", "rule_velocity", "rule_alpha", "rule_gain",
    "sigma1", "sigma2", "Fc_pos", "Fs_pos", "Fc_neg", "Fs_neg", "vs", "stribeck_exponent", "lugre_gain",
    "tau_max", "velocity_source", "velocity_filter_cutoff", "z_hat0", "observer_discretization",
    "disturbance_observer", "disturbance_bandwidth",
]
INTEGER_FIELDS = {"mode", "n_rules", "velocity_source", "observer_discretization", "disturbance_observer"}
ARRAY_FIELDS = {"rule_velocity", "rule_alpha", "rule_gain"}


def test_field_order_and_metadata():
    fields = dataclasses.fields(ControllerParameters)
    assert [f.name for f in fields] == EXPECTED_ORDER
    defaults = ControllerParameters()
    for f in fields:
        assert isinstance(f.metadata["unit"], str) and f.metadata["unit"]
        assert isinstance(f.metadata["description"], str) and "\n" not in f.metadata["description"]
        value = getattr(defaults, f.name)
        if f.name in ARRAY_FIELDS:
            assert f.metadata["size"] == 15
            assert isinstance(value, list) and len(value) == 15
            assert all(type(x) is float for x in value)  # Real arrays for the FMU
        elif f.name in INTEGER_FIELDS:
            assert type(value) is int
        else:
            assert type(value) is float, f.name  # Real parameters must not default to an int
    units = {f.name: f.metadata["unit"] for f in fields}
    assert units["J"] == "kg.m2" and units["sigma0"] == "N.m/rad" and units["K"] == "N.m.s/rad"
    assert units["lambda_"] == "1/s" and units["rule_velocity"] == "rad/s" and units["rule_alpha"] == "1/s"
    assert units["velocity_filter_cutoff"] == "Hz" and units["z_hat0"] == "rad" and units["tau_max"] == "N.m"
    assert units["disturbance_bandwidth"] == "rad/s"


def test_defaults_are_the_paper_design():
    p = ControllerParameters()
    p.validate()
    assert (p.mode, p.J, p.K, p.lambda_, p.sigma0, p.d0, p.n_rules) == (3, 0.001, 0.1, 25.0, 980.0, 0.05, 7)
    assert p.rule_velocity[:7] == [-1.0, -0.2, -0.002, 0.0, 0.002, 0.2, 1.0]
    assert p.rule_velocity[7:] == [0.0] * 8 and p.rule_gain[7:] == [0.0] * 8
    assert p.sigma1 == pytest.approx(2 * math.sqrt(980 * 0.001) * 0.5)
    # Each instance owns its arrays (the FMU writes elements in place).
    q = ControllerParameters()
    q.rule_gain[0] = 9.0
    assert p.rule_gain[0] == 0.0


BAD = [
    ("mode", 0), ("mode", 6), ("mode", 2.5), ("J", 0.0), ("J", -1e-3), ("K", 0.0), ("lambda_", -25.0),
    ("sigma0", 0.0), ("sigma0", math.nan), ("d0", -0.01), ("n_rules", 1), ("n_rules", 16), ("sigma1", -1.0),
    ("sigma2", -0.05), ("Fc_pos", 0.0), ("Fc_neg", -0.02), ("vs", 0.0), ("stribeck_exponent", 0.0),
    ("lugre_gain", math.inf), ("tau_max", -1.0), ("velocity_source", 3), ("velocity_filter_cutoff", 0.0),
    ("z_hat0", math.nan), ("observer_discretization", 0), ("K", math.inf), ("J", True),
]


@pytest.mark.parametrize("name,value", BAD)
def test_validate_rejects_each_bad_parameter(name, value):
    p = ControllerParameters(**{name: value})
    fmi_name = name.rstrip("_")
    with pytest.raises(ValueError, match=rf"\b{fmi_name}\b") as info:
        p.validate()
    assert repr(value) in str(info.value)
    assert "allowed" in str(info.value)
    with pytest.raises(ValueError):
        FuzzyFrictionController(p).reset()


def test_stribeck_level_order():
    with pytest.raises(ValueError, match="Fs_pos.*Fc_pos"):
        ControllerParameters(Fs_pos=0.01).validate()
    with pytest.raises(ValueError, match="Fs_neg.*Fc_neg"):
        ControllerParameters(Fs_neg=0.019).validate()
    ControllerParameters(Fs_pos=0.015).validate()  # Fs = Fc: no Stribeck dip, allowed


def test_rule_velocities_must_increase_strictly():
    p = ControllerParameters()
    p.rule_velocity[4] = 0.0  # equals rule 4
    with pytest.raises(ValueError, match=r"rule_velocity\[5\] = 0\.0.*strictly increasing"):
        p.validate()
    p = ControllerParameters()
    p.rule_velocity[2] = -0.5
    with pytest.raises(ValueError, match=r"rule_velocity\[3\]"):
        p.validate()


def test_unused_rule_entries_are_ignored_but_must_be_finite():
    p = ControllerParameters(n_rules=3, rule_velocity=[-1.0, 0.0, 1.0] + [0.0] * 12,
                             rule_alpha=[-100.0, 0.0, -100.0] + [0.0] * 12, rule_gain=[0.0, 0.01, 0.0] + [0.0] * 12)
    p.validate()
    p.rule_velocity[10] = math.nan
    with pytest.raises(ValueError, match=r"rule_velocity\[11\]"):
        p.validate()


def test_array_entries_are_checked():
    p = ControllerParameters()
    p.rule_alpha[1] = 5.0
    with pytest.raises(ValueError, match=r"rule_alpha\[2\] = 5\.0"):
        p.validate()
    p = ControllerParameters()
    p.rule_gain[6] = math.inf
    with pytest.raises(ValueError, match=r"rule_gain\[7\]"):
        p.validate()
    p = ControllerParameters(n_rules=9)  # only 7 meaningful defaults, but 15 entries: rules 8, 9 at 0 < 1.0
    with pytest.raises(ValueError, match=r"rule_velocity\[8\]"):
        p.validate()
    p = ControllerParameters(rule_velocity=[0.0] * 16)
    with pytest.raises(ValueError, match="rule_velocity"):
        p.validate()
    p = ControllerParameters(n_rules=7, rule_gain=[0.0] * 5)
    with pytest.raises(ValueError, match="rule_gain"):
        p.validate()


def test_fifteen_rules():
    """With 15 rules the last one schedules the top velocities: two samples checked by hand."""
    v = [-1.0 + i / 7.0 for i in range(15)]
    alphas = [-980.0 * abs(x) / 0.02 for x in v]
    gains = [0.001 * (i + 1) for i in range(15)]
    p = ControllerParameters(n_rules=15, rule_velocity=v, rule_alpha=alphas, rule_gain=gains)
    p.validate()
    assert (p.mode, p.velocity_source, p.observer_discretization, p.z_hat0) == (3, 1, 1, 0.0)
    c = FuzzyFrictionController(p)
    c.reset()
    c.qd, h = 0.99, 1e-3  # between the 14th and the 15th rule velocities
    w = (0.99 - v[13]) / (v[14] - v[13])
    alpha = (1 - w) * alphas[13] + w * alphas[14]
    gain = (1 - w) * gains[13] + w * gains[14]
    r = -0.99  # e = 0, e' = -qd
    c.step(h)
    assert c.tau == pytest.approx(p.K * r + p.d0 * 0.99, rel=1e-12, abs=0)  # the estimate starts at 0
    z_hat = math.expm1(alpha * h) / alpha * (0.99 + gain * r)  # exact step of z' = alpha z + v + L r
    c.step(h)
    assert c.tau == pytest.approx(p.K * r + p.sigma0 * z_hat + p.d0 * 0.99, rel=1e-12, abs=0)
    assert abs(p.sigma0 * z_hat) > 1e-3  # the estimate weighs in the torque


def test_integral_floats_are_accepted_for_integer_fields():
    ControllerParameters(mode=3.0, n_rules=7.0).validate()
