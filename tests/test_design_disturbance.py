"""The disturbance observer in the design: the sampled loop, its check, the bandwidth choice."""
import numpy as np
import pytest
from scipy.linalg import expm

from servo_cosim.controller import ControllerParameters, FuzzyFrictionController
from servo_cosim.scenarios import BUNDLED_DIR
from servo_cosim.scenarios.workflows.design.disturbance import (BandwidthChoice, choose_bandwidth, eso_check, inertia_margin,
                                                    sampled_eso_loop_matrix)
from servo_cosim.scenarios.workflows.design.model import model_from_file
from servo_cosim.scenarios.workflows.design.stability import schedule_grid

COMMITTED = BUNDLED_DIR / "parameters" / "identified_default.toml"
MODEL, _ = model_from_file(COMMITTED)
GAINS = list(MODEL.rule_gain[:MODEL.n_rules])
H = 1e-3


def frozen_controller(alpha, L, velocity_source, J=1e-3):
    """The controller with one pole and one gain at every velocity (two equal rules)."""
    p = ControllerParameters(n_rules=2, rule_velocity=[-1.0, 1.0] + [0.0] * 13, rule_alpha=[alpha, alpha] + [0.0] * 13,
                             rule_gain=[L, L] + [0.0] * 13, disturbance_observer=1, velocity_source=velocity_source,
                             J=J)
    controller = FuzzyFrictionController(p)
    controller.reset()
    return p, controller


@pytest.mark.parametrize("alpha, L, velocity_source, ratio", [(-32.9, 0.004, 1, 1.0), (-32.9, 0.004, 3, 1.0),
                                                              (-9800.0, 0.95, 3, 1.0), (0.0, 0.0036, 3, 1.0),
                                                              (-24.7, 0.004, 3, 2.0)])
def test_the_loop_matrix_is_the_controller_on_the_local_plant(alpha, L, velocity_source, ratio):
    p, controller = frozen_controller(alpha, L, velocity_source)
    J_true = ratio * p.J
    augmented = np.zeros((4, 4))
    augmented[0, 0], augmented[0, 2], augmented[1, 2] = alpha, 1.0, 1.0
    augmented[2, 0], augmented[2, 2], augmented[2, 3] = -p.sigma0 / J_true, -p.d0 / J_true, 1.0 / J_true
    E = expm(augmented * H)
    x = np.array([2e-5, 1e-3, 0.01])  # plant z, q, v

    def plant_step(x):
        controller.q, controller.qd = x[1], x[2]
        controller.step(H)
        return E[:3, :3] @ x + E[:3, 3] * controller.tau

    x = plant_step(x)  # the first sample starts the observer
    state = np.array([*x, controller.get_state()["z_next"], *controller._eso_state])
    for _ in range(300):
        x = plant_step(x)
    M = sampled_eso_loop_matrix(alpha, L, p, H, 200.0, velocity_source, ratio)
    assert np.linalg.matrix_power(M, 300) @ state == pytest.approx(
        np.array([*x, controller.get_state()["z_next"], *controller._eso_state]), rel=1e-7, abs=1e-14)


def test_at_v0_the_split_and_the_plants_invariant_are_two_eigenvalues_at_1():
    moduli = np.sort(np.abs(np.linalg.eigvals(sampled_eso_loop_matrix(0.0, 0.0036, MODEL, H, 200.0, 3))))
    assert moduli[-2:] == pytest.approx([1.0, 1.0], abs=1e-9) and moduli[-3] < 0.9999
    # the split direction: z_hat + c, d_hat + sigma0 c, nothing else, is left as it is
    split = np.zeros(7)
    split[3], split[6] = 1.0, MODEL.sigma0
    assert sampled_eso_loop_matrix(0.0, 0.0036, MODEL, H, 200.0, 3) @ split == pytest.approx(split, abs=1e-9)
    # off v = 0 it decays (slowly)
    assert np.abs(np.linalg.eigvals(sampled_eso_loop_matrix(-1.0, 0.0036, MODEL, H, 200.0, 3))).max() < 1.0


def test_the_check_with_the_observers_velocity_is_stable_with_an_inertia_margin_around_1():
    check = eso_check(MODEL, GAINS, H, 200.0, 3, points_per_interval=20)
    assert check["stable"] and check["max_modulus"] < 1.0
    low, high = check["inertia_margin"]
    assert 0.3 < low < 1.0 < 2.0 < high
    # just outside the margin the loop (on the margin's grid) is unstable, just inside stable
    v, alpha, L, _ = schedule_grid(MODEL, GAINS, 9)
    for ratio, stable in ((low * 0.99, False), (low * 1.01, True), (high * 0.99, True), (high * 1.01, False)):
        M = sampled_eso_loop_matrix(alpha[alpha != 0.0], L[alpha != 0.0], MODEL, H, 200.0, 3, ratio)
        assert (np.abs(np.linalg.eigvals(M)).max() < 1.0) == stable, ratio
    assert inertia_margin(MODEL, GAINS, H, 200.0, 3) == check["inertia_margin"]


def test_the_check_finds_the_slow_growth_with_a_measured_velocity_near_the_small_rules():
    check = eso_check(MODEL, GAINS, H, 200.0, 1, points_per_interval=20)
    assert not check["stable"] and abs(check["v_max_modulus"]) <= 0.002 and check["max_modulus"] < 1.001
    assert np.isnan(check["inertia_margin"][0])
    assert eso_check(MODEL, GAINS, H, 400.0, 1, points_per_interval=20)["stable"]


def test_the_bandwidth_choice_is_the_most_accurate_admissible_one():
    choice = BandwidthChoice(candidates=(100.0, 200.0, 400.0), max_roughness=0.02)
    results = {100.0: {"rms_error": 3e-3, "torque_roughness": 0.01}, 200.0: {"rms_error": 2e-3, "torque_roughness": 0.02},
               400.0: {"rms_error": 1e-3, "torque_roughness": 0.05}}
    assert choose_bandwidth(results, choice, {100.0: True, 200.0: True, 400.0: True}) == 200.0
    assert choose_bandwidth(results, choice, {100.0: True, 200.0: False, 400.0: True}) == 100.0
    assert choose_bandwidth(results, BandwidthChoice(candidates=(400.0,), max_roughness=0.02), {400.0: True}) is None
    for bad in (dict(candidates=()), dict(candidates=(0.0,)), dict(encoder_resolution=-1.0), dict(max_roughness=0.0),
                dict(stop=0.0)):
        with pytest.raises(ValueError):
            BandwidthChoice(**bad).check()


@pytest.mark.slow
def test_design_chooses_the_bandwidth_by_the_paper_runs_and_writes_it(tmp_path, capsys):
    from servo_cosim.controller.parameter_file import read_parameter_file
    from servo_cosim.scenarios.cli.main import main

    common = ["design", "--params", str(COMMITTED), "--no-plots", "--choose-bandwidth", "--bandwidths", "100,400",
              "--bandwidth-stop", "0.5"]
    assert main(common + ["--out", str(tmp_path / "a"), "--max-roughness", "1.0"]) == 0
    out = capsys.readouterr().out
    rows = {float(line.split()[0]): float(line.split()[1]) for line in out.splitlines()
            if line.strip() and line.split()[0] in ("100", "400")}
    chosen = min(rows, key=rows.get)
    assert f"chosen bandwidth {chosen:g} rad/s" in out
    assert "its own v_hat (velocity_source 3): stable" in out
    document = read_parameter_file(tmp_path / "a" / "designed.toml")
    assert document["controller"]["disturbance_bandwidth"] == chosen
    assert document["design"]["disturbance_bandwidth_chosen"] is True and document["design"]["eso_v3_stable"]
    # a bound no candidate meets: one line, status 2
    assert main(common + ["--out", str(tmp_path / "b"), "--max-roughness", "1e-12"]) == 2
    err = capsys.readouterr().err
    assert "no candidate bandwidth is stable with a torque roughness <= 1e-12 N.m" in err
    assert len(err.strip().splitlines()) == 1
