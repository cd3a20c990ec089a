"""servo-cosim identify (docs/method.md#identification) on the default LuGre joint FMU.

The values the plant implies are written out here from the plant's own
parameters (``plant.JointParameters``), not taken from the code under test:
``sigma0`` and the steady-sliding level ``|F(v)| = g(v) + sigma2 |v|`` with
the asymmetric Stribeck curve ``g`` of docs/method.md#plant. The test runs use
a reduced velocity grid and a shorter torque triangle than the command's
defaults (`servo-cosim identify` with its defaults runs the full grid).
"""
import math

import numpy as np
import pytest

from servo_cosim.plant import JointParameters
from servo_cosim.scenarios import BUNDLED_DIR
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.controller.parameter_file import load_parameter_file, read_parameter_file
from servo_cosim.scenarios.cli.main import main as servo_cosim
from servo_cosim.scenarios.workflows.identify.fits import fit_presliding, fit_stribeck
from servo_cosim.scenarios.workflows.identify.procedure import identify
from servo_cosim.scenarios.workflows.identify.rig import Rig, run_stribeck
from servo_cosim.scenarios.workflows.identify.settings import ENCODER_20_BIT, Settings
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.language.scenario import load

PLANT = JointParameters()
COMMITTED = BUNDLED_DIR / "parameters" / "identified_default.toml"

# the reduced grid of these tests: the rule velocities +-0.002, +-0.2, +-1 are on it
SLOW = (0.002, 0.005, 0.01, 0.02)
FAST = (0.05, 0.2, 0.5, 1.0)
TEST_SETTINGS = dict(slow_velocities=SLOW, fast_velocities=FAST, slow_segment_duration=2.0,
                     presliding_period=8.0)


def main(argv):
    """``servo-cosim identify ARGV``; returns the exit status."""
    return servo_cosim(["identify", *argv])


def implied_stribeck(v):
    """g(v) [N.m] of the default plant, from its parameters (docs/method.md#plant)."""
    if v >= 0.0:
        fc, fs = PLANT.Fc_pos, PLANT.Fs_pos
    else:
        fc, fs = PLANT.Fc_neg, PLANT.Fs_neg
    return fc + (fs - fc) * math.exp(-abs(v / PLANT.vs) ** PLANT.stribeck_exponent)


def implied_level(v):
    """Steady-sliding friction magnitude [N.m]: the Stribeck level plus the viscous part."""
    return implied_stribeck(v) + PLANT.sigma2 * abs(v)


def relative_error(measured, implied):
    return abs(measured / implied - 1.0)


def assert_identified(values, identification, tolerance):
    """Identified sigma0, d0, levels, rule levels and alpha_i within ``tolerance`` of the plant's."""
    assert relative_error(values["sigma0"], PLANT.sigma0) < tolerance, values["sigma0"]
    assert relative_error(values["d0"], PLANT.sigma2) < tolerance, values["d0"]
    velocity = identification["velocity"]
    assert sorted(round(abs(v), 4) for v in velocity) == sorted(2 * [*SLOW, *FAST])  # every segment steady
    for v, level in zip(velocity, identification["friction_level"]):
        assert relative_error(level, implied_level(v)) < tolerance, (v, level, implied_level(v))
    n = values["n_rules"]
    for i in range(n):
        v = values[f"rule_velocity[{i + 1}]"]
        alpha = values[f"rule_alpha[{i + 1}]"]
        if v == 0.0:
            assert alpha == 0.0
            continue
        level = identification["rule_level"][i]
        assert relative_error(level, implied_stribeck(v)) < tolerance, (v, level)
        assert relative_error(alpha, -PLANT.sigma0 * abs(v) / implied_stribeck(v)) < tolerance, (v, alpha)
    for side in ("pos", "neg"):
        for name in ("Fc", "Fs"):
            key = f"{name}_{side}"
            assert relative_error(values[key], getattr(PLANT, key)) < tolerance, key
    assert relative_error(values["vs"], PLANT.vs) < tolerance


def test_identify_command_on_the_default_plant_is_within_5_percent(tmp_path):
    out = tmp_path / "identify"
    status = main(["--out", str(out), "--slow-velocities", ",".join(map(str, SLOW)),
                   "--fast-velocities", ",".join(map(str, FAST)), "--slow-duration", "2",
                   "--presliding-period", "8"])
    assert status == 0
    values = load_parameter_file(out / "identified.toml")
    identification = read_parameter_file(out / "identified.toml")["identification"]
    assert_identified(values, identification, 0.05)
    assert "rule_gain[1]" not in values  # the gains are design's job
    for figure in ("presliding.png", "stribeck.png"):
        data = (out / figure).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20000


def test_identify_with_a_20_bit_encoder_is_within_10_percent():
    settings = Settings(**TEST_SETTINGS)
    with Rig(plant_parameters={"encoder_resolution": ENCODER_20_BIT}) as rig:
        result = identify(rig, settings)
    # the encoder really is quantized: the presliding displacement is a few tens of counts
    counts = result.presliding_records[0]["position"] / ENCODER_20_BIT
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert 10 <= np.ptp(np.round(counts)) <= 40
    v, total, g = result.stribeck_levels()
    values = {"sigma0": result.presliding.sigma0, "d0": result.d0, "n_rules": len(result.rule_velocity),
              "Fc_pos": result.stribeck.Fc_pos, "Fs_pos": result.stribeck.Fs_pos, "Fc_neg": result.stribeck.Fc_neg,
              "Fs_neg": result.stribeck.Fs_neg, "vs": result.stribeck.vs}
    for i, (rule_v, alpha) in enumerate(zip(result.rule_velocity, result.rule_alpha)):
        values[f"rule_velocity[{i + 1}]"], values[f"rule_alpha[{i + 1}]"] = rule_v, alpha
    assert_identified(values, {"velocity": list(v), "friction_level": list(total), "rule_level": result.rule_level},
                      0.10)


def test_the_paper_s_low_gain_loop_stick_slips_and_the_segment_is_flagged():
    settings = Settings(pd_gain=0.1, pd_lambda=25.0, stribeck_step=1e-3)
    with Rig() as rig:
        low_gain = run_stribeck(rig, [0.014], 2.5, settings)[0]
        ours = run_stribeck(rig, [0.014], 2.5, Settings())[0]
    assert not low_gain.steady and low_gain.ripple > 0.25
    assert ours.steady and relative_error(ours.level, implied_level(0.014)) < 0.01


def test_dahl_fit_recovers_sigma0_from_quantized_virgin_curves():
    sigma0, breakaway = 980.0, (0.06, 0.08)
    curves = []
    for sign, fb in zip((1.0, -1.0), breakaway):
        torque = sign * np.linspace(0.0, 0.8 * fb, 4000)[1:]
        position = -sign * (fb / sigma0) * np.log1p(-np.abs(torque) / fb) + 1.5e-6
        curves.append((torque, ENCODER_20_BIT * np.round(position / ENCODER_20_BIT)))
    fit = fit_presliding(curves)
    assert relative_error(fit.sigma0, sigma0) < 0.02
    assert relative_error(fit.breakaway_pos, 0.06) < 0.02 and relative_error(fit.breakaway_neg, 0.08) < 0.02
    # a straight line through the same points is biased low by the bend of the curve
    assert fit.secant_sigma0 < 0.95 * sigma0


def test_stribeck_fit_recovers_an_asymmetric_curve():
    v = np.array([s * x for s in (1, -1) for x in (0.001, 0.003, 0.01, 0.02, 0.04, 0.1, 0.5)])
    g = np.array([implied_stribeck(x) for x in v])
    fit = fit_stribeck(v, g)
    for name, expected in (("Fc_pos", PLANT.Fc_pos), ("Fs_pos", PLANT.Fs_pos), ("Fc_neg", PLANT.Fc_neg),
                           ("Fs_neg", PLANT.Fs_neg), ("vs", PLANT.vs), ("delta", PLANT.stribeck_exponent)):
        assert relative_error(getattr(fit, name), expected) < 1e-4, name


def test_a_missing_plant_output_is_a_usage_error(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--position-output", "encoder"]) == 2
    error = capsys.readouterr().err
    assert "has no variable 'encoder'" in error and "q_measured" in error


def test_committed_parameter_file_is_the_default_plant_s_identification():
    values = load_parameter_file(COMMITTED)
    identification = read_parameter_file(COMMITTED)["identification"]
    assert relative_error(values["sigma0"], PLANT.sigma0) < 0.05
    assert relative_error(values["d0"], PLANT.sigma2) < 0.05
    assert len(identification["velocity"]) == 30  # the command's full grid, both directions
    for v, level in zip(identification["velocity"], identification["friction_level"]):
        assert relative_error(level, implied_level(v)) < 0.05, v
    assert [values[f"rule_velocity[{i + 1}]"] for i in range(values["n_rules"])] == \
        [-1.0, -0.2, -0.002, 0.0, 0.002, 0.2, 1.0]


def test_load_parameter_file_gives_fmi_names_the_scenario_loader_accepts():
    values = load_parameter_file(COMMITTED)
    assert isinstance(values["n_rules"], int) and values["n_rules"] == 7
    assert {f"rule_alpha[{i}]" for i in range(1, 8)} <= set(values) and "rule_alpha" not in values
    scenario = load("paper", stop=0.01)
    scenario.components["controller"].parameters.update(values)
    system = load_system(scenario)
    settings = {variable.name: value for variable, value in system.values["fuzzy_observer"]["controller"]}
    assert settings["rule_alpha[2]"] == values["rule_alpha[2]"] and settings["sigma0"] == values["sigma0"]
    assert simulate(system, "fuzzy_observer").status == "ok"


def test_load_parameter_file_rejects_a_file_without_controller_table(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[identification]\nsigma0 = 980.0\n")
    with pytest.raises(ValueError, match=r"no \[controller\] table"):
        load_parameter_file(path)
    path.write_text('[controller]\nsigma0 = "stiff"\n')
    with pytest.raises(ValueError, match="expected a number"):
        load_parameter_file(path)


def test_identify_fails_clearly_when_the_joint_does_not_slide_steadily(tmp_path, capsys):
    status = main(["--out", str(tmp_path), "--slow-velocities", "0.01", "--fast-velocities", "0.2,0.5",
                   "--loop-gain", "0.1", "--loop-lambda", "25", "--loop-step", "0.001", "--no-plots"])
    assert status == 1
    error = capsys.readouterr().err
    assert "steady segment(s) below 0.2 rad/s on the positive side" in error and "--loop-gain" in error
    assert not (tmp_path / "identified.toml").exists()


@pytest.mark.slow
def test_an_encoder_too_coarse_for_presliding_says_so_and_keeps_the_sliding_fits(tmp_path, capsys):
    """16 bits: one count (9.6e-5 rad) is larger than the presliding deflection (about 6e-5 rad)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # none may reach the user
        status = main(["--encoder-bits", "16", "--out", str(tmp_path), "--no-plots",
                              "--slow-velocities", ",".join(map(str, SLOW)),
                              "--fast-velocities", ",".join(map(str, FAST)), "--slow-duration", "2",
                              "--presliding-period", "8"])
    err = capsys.readouterr().err
    assert status == 0, err
    resolution = 2 * math.pi / 2 ** 16
    assert (f"the encoder resolution {resolution:.3g} rad is too coarse for presliding: the deflection it "
            f"measured is ") in err
    bits = int(err.split("an encoder of at least ", 1)[1].split(" bits", 1)[0])
    assert 17 <= bits <= 20  # 20 bits resolve it (test_identify_with_a_20_bit_encoder_is_within_10_percent)
    assert "sigma0 is NOT identified" in err
    values = load_parameter_file(tmp_path / "identified.toml")
    identification = read_parameter_file(tmp_path / "identified.toml")["identification"]
    assert identification["sigma0_identified"] is False
    assert relative_error(values["d0"], PLANT.sigma2) < 0.05  # the sliding fits still stand
    assert relative_error(values["Fs_pos"], PLANT.Fs_pos) < 0.05


def test_debug_gives_the_traceback_of_an_identify_error(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--position-output", "encoder"]) == 2
    assert "Traceback" not in capsys.readouterr().err
    assert main(["--debug", "--out", str(tmp_path), "--position-output", "encoder"]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "has no variable 'encoder'" in err


@pytest.mark.parametrize("options, named", [
    (["--plant-param", "no_such=1"], "--plant-param no_such: "),
    (["--torque-input", "torque"], "--torque-input: "),
    (["--slow-duration", "0.1"], "--slow-duration: "),
    (["--inertia", "0"], "--inertia: "),
])
def test_identify_errors_name_the_option_not_the_internal_scenario(tmp_path, capsys, options, named):
    assert main(["--out", str(tmp_path / "out"), "--no-plots", *options]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"servo-cosim: error: {named}"), err
    assert "identify.toml" not in err and "components." not in err and "connections[" not in err
