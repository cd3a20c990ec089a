"""servo-cosim design (docs/method.md#stability): stability region, refusals, the chosen schedule.

The Routh-Hurwitz conditions and the error matrix are written out here from
docs/method.md#stability, independently of ``servo_cosim.controller.stability`` and of the
code under test.
"""
import numpy as np
import pytest

from servo_cosim.controller import error_poles
from servo_cosim.controller.parameters import DEFAULT_RULE_GAIN
from servo_cosim.scenarios import BUNDLED_DIR
from servo_cosim.scenarios.cli.main import main as servo_cosim
from servo_cosim.scenarios.workflows.design.choose import choose_schedule
from servo_cosim.scenarios.workflows.design.model import PAPER_SIGN_GAIN, DesignSettings, model_from_file
from servo_cosim.scenarios.workflows.design.paper import paper_rms
from servo_cosim.scenarios.workflows.design.stability import (check_schedule, error_poles_grid, pole_measures, sampled_check,
                                                  stability_boundary)
from servo_cosim.controller.parameter_file import load_parameter_file, read_parameter_file

COMMITTED = BUNDLED_DIR / "parameters" / "identified_default.toml"
MODEL, _ = model_from_file(COMMITTED)
N = MODEL.n_rules
VELOCITY = np.array(MODEL.rule_velocity[:N])
ALPHA = np.array(MODEL.rule_alpha[:N])
J, K, LAMBDA, SIGMA0 = MODEL.J, MODEL.K, MODEL.lambda_, MODEL.sigma0


def main(argv):
    """``servo-cosim design ARGV``; returns the exit status."""
    return servo_cosim(["design", *argv])


def routh(alpha, L):
    """Routh-Hurwitz margins of p(s) = s^3 + a2 s^2 + a1 s + a0 (docs/method.md#stability); stable iff all > 0."""
    a2 = K / J - alpha
    a1 = K * LAMBDA / J - alpha * K / J + SIGMA0 * L / J
    a0 = -alpha * K * LAMBDA / J + SIGMA0 * LAMBDA * L / J
    return a2, a0, a2 * a1 - a0


def routh_boundary(alpha):
    """Smallest stabilizing L from the Routh margins solved for L (linear in L)."""
    k, s = K / J, SIGMA0 / J
    return np.maximum(alpha * K / SIGMA0, -(k * k * LAMBDA - alpha * k * k + alpha * alpha * k) / (s * (k - alpha - LAMBDA)))


def matrix(alpha, L):
    return np.array([[alpha, -LAMBDA * L, -L], [0.0, 0.0, 1.0], [SIGMA0 / J, -K * LAMBDA / J, -K / J]])


def test_batched_poles_are_controller_stability_poles():
    rng = np.random.default_rng(7)
    alpha = -np.concatenate([[0.0], 10.0 ** rng.uniform(-2, 5, 40)])
    L = np.concatenate([[0.003], 10.0 ** rng.uniform(-5, 1.5, 40)])
    batched = error_poles_grid(alpha, L, MODEL)
    assert np.all(np.diff(np.abs(batched), axis=-1) >= 0.0)  # sorted by modulus
    order = lambda poles: sorted(poles, key=lambda s: (round(abs(s), 6), s.imag))
    for a, l, poles in zip(alpha, L, batched):
        expected = error_poles(a, l, J, K, LAMBDA, SIGMA0)
        np.testing.assert_allclose(order(poles), order(expected), rtol=1e-7, atol=1e-9)


def test_stable_region_agrees_with_routh_hurwitz_on_a_grid():
    alpha = np.concatenate([[0.0], -np.geomspace(1e-3, 1e5, 120)])
    L = np.concatenate([-np.geomspace(100.0, 1e-7, 120), [0.0], np.geomspace(1e-7, 100.0, 120)])
    AA, LL = np.meshgrid(alpha, L)
    reported = pole_measures(error_poles_grid(AA, LL, MODEL))["max_real"] < 0.0
    margins = routh(AA, LL)
    expected = np.all([m > 0.0 for m in margins], axis=0)
    # points within rounding of the boundary (relative margin 1e-9) prove nothing either way
    scale = [np.abs(K / J) + np.abs(AA), np.abs(SIGMA0 * LAMBDA * LL / J) + np.abs(AA * K * LAMBDA / J),
             np.abs(margins[0] * (K * LAMBDA / J + SIGMA0 * np.abs(LL) / J + np.abs(AA) * K / J)) + np.abs(margins[1])]
    decided = np.all([np.abs(m) > 1e-9 * sc for m, sc in zip(margins, scale)], axis=0)
    assert decided.sum() > 0.99 * decided.size
    assert reported.any() and (~reported).any()
    np.testing.assert_array_equal(reported[decided], expected[decided])
    # the boundary the design reports (bisection on eigenvalues) is Routh's L_min(alpha)
    np.testing.assert_allclose(stability_boundary(alpha, MODEL), routh_boundary(alpha), rtol=1e-6, atol=1e-15)
    assert routh_boundary(np.array([0.0]))[0] == 0.0  # L = 0 is marginal at v = 0


def test_paper_positive_sign_gains_are_reported_unstable_at_v0():
    gains = [-x for x in PAPER_SIGN_GAIN]  # the paper's "-l r" sign: L = -l
    check = check_schedule(MODEL, gains, DesignSettings(points_per_interval=200))
    assert not check["stable"]
    assert 0.0 in [v for v, _, _ in check["unstable_rules"]]
    assert any(a <= 0.0 <= b for a, b in check["unstable_ranges"])


def test_design_refuses_the_paper_gains_naming_the_velocity(tmp_path, capsys):
    gains = ",".join(str(-x) for x in PAPER_SIGN_GAIN)
    assert main(["--params", str(COMMITTED), "--out", str(tmp_path), f"--gains={gains}", "--no-plots"]) == 2
    error = capsys.readouterr().err
    assert "is unstable at v = " in error and "v = 0 rad/s (rule L = -0.01" in error and "refusing" in error
    assert not (tmp_path / "designed.toml").exists()
    # the same schedule written into a parameter file is refused as well
    given = tmp_path / "given.toml"
    text = COMMITTED.read_text()
    start = text.index("\nrule_gain = ")
    end = text.index("\n", start + 1)
    given.write_text(text[:start] + f"\nrule_gain = [{gains}]" + text[end:])
    assert load_parameter_file(given)["rule_gain[3]"] == -0.05
    assert main(["--params", str(given), "--out", str(tmp_path), "--no-plots"]) == 2
    assert "v = 0 rad/s (rule L = -0.01" in capsys.readouterr().err


def test_paper_gains_with_the_sign_flipped_are_stable_but_below_the_damping_floor():
    check = check_schedule(MODEL, list(PAPER_SIGN_GAIN), DesignSettings(points_per_interval=400))
    assert check["stable"]
    assert check["min_damping"] < 0.5 and not check["meets_criteria"]


@pytest.fixture(scope="module")
def chosen():
    """The default chooser's schedule for the committed model."""
    return choose_schedule(MODEL, DesignSettings())


def test_chosen_schedule_meets_the_criteria_between_rules_too(chosen):
    settings = DesignSettings()
    # an independent check on a grid finer than (and offset from) the design's, matrices written out here
    v = np.unique(np.concatenate([np.linspace(VELOCITY[i], VELOCITY[i + 1], 3001) for i in range(N - 1)]))
    poles = np.linalg.eigvals(np.array([matrix(a, l) for a, l in zip(np.interp(v, VELOCITY, ALPHA),
                                                                       np.interp(v, VELOCITY, chosen))]))
    poles = np.take_along_axis(poles, np.argsort(np.abs(poles), axis=-1), axis=-1)
    assert np.min(-poles.real / np.abs(poles)) >= settings.min_damping - 1e-4
    assert np.min(-poles.real.max(axis=-1)) >= settings.min_rate
    assert np.max(np.abs(poles[:, 1])) <= settings.max_modulus * (1 + 1e-4)
    # and it uses the room: the gains at +-0.2 rad/s are at least the controller's hand-tuned 1 in total
    assert chosen[1] + chosen[5] >= 2.0
    assert all(g > 0.0 for g in chosen)


def test_bandwidth_bound_keeps_the_sampled_loop_stable(chosen):
    # L = 20 at +-0.2 rad/s: the frozen continuous analysis sees damping 1 at those rules, but the
    # loop sampled at 1 ms (zero-order hold, exact observer update) is unstable there
    large = list(chosen)
    large[1] = large[5] = 20.0
    continuous = check_schedule(MODEL, large, DesignSettings(points_per_interval=400))
    assert continuous["stable"]
    assert continuous["per_rule"][1]["min_damping"] == pytest.approx(1.0)
    assert not continuous["meets_criteria"] and continuous["loop_modulus"] > 500.0
    assert not sampled_check(MODEL, large, 1e-3)["stable"]
    assert sampled_check(MODEL, chosen, 1e-3)["stable"]


def test_committed_schedule_is_the_chooser_s_design_of_the_committed_model(chosen):
    committed = read_parameter_file(COMMITTED)
    np.testing.assert_allclose(committed["controller"]["rule_gain"], chosen, rtol=1e-5)
    assert committed["design"]["criterion"] == "max-gain"


def test_max_damping_criterion_throws_the_injection_away_except_at_v0():
    gains = choose_schedule(MODEL, DesignSettings(criterion="max-damping", points_per_interval=400))
    at_zero = int(np.flatnonzero(VELOCITY == 0.0)[0])
    assert gains[at_zero] > 0.0
    # damping 1 is reached with L = 0 on every rule with alpha < 0 (and between them)
    assert [g for i, g in enumerate(gains) if i != at_zero] == [0.0] * (N - 1)


def test_design_command_writes_the_schedule_and_accepts_it_back(tmp_path, capsys):
    source = tmp_path / "identified.toml"
    text = COMMITTED.read_text()
    start = text.index("\nrule_gain = ")
    end = text.index("\n", start + 1)
    source.write_text(text[:start] + text[end:])  # an identify output: no rule_gain
    out = tmp_path / "design"
    assert main(["--params", str(source), "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "chosen schedule" in stdout and "paper eq. 12 pairings" in stdout
    designed = out / "designed.toml"
    assert read_parameter_file(designed)["controller"]["rule_gain"] == pytest.approx(
        read_parameter_file(COMMITTED)["controller"]["rule_gain"], rel=1e-9)
    for figure in ("damping_low_velocity.png", "damping_high_velocity.png", "schedule.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG"
    # a designed file carries a given schedule: design checks it and accepts it
    assert main(["--params", str(designed), "--out", str(tmp_path / "again"), "--no-plots"]) == 0
    assert "given schedule" in capsys.readouterr().out


def test_chosen_schedule_tracks_the_paper_trajectory_at_least_as_well_as_the_default_gains():
    values = load_parameter_file(COMMITTED)
    chosen = read_parameter_file(COMMITTED)["controller"]["rule_gain"]
    # the first 10 s of the paper's 100 s run (`servo-cosim design --params FILE --paper-check 100` runs the whole)
    rms = paper_rms(values, {"chosen": chosen, "default": list(DEFAULT_RULE_GAIN)}, stop=10.0, jobs=1)
    assert rms["chosen"]["rms_error"] <= rms["default"]["rms_error"], rms
