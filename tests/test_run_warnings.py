"""Results that would look fine but are not: a diverged loop, a parameter the mode ignores, a step the gains
were not designed for."""
import json

from servo_cosim.scenarios import BUNDLED_DIR
from servo_cosim.scenarios.cli.main import main
from servo_cosim.controller.parameters import MODE_PARAMETERS, ignored_in_mode


def test_a_run_whose_error_grows_beyond_the_bound_stops_there_as_diverged(toy_scenario, tmp_path, capsys):
    # a negative gain: y runs away from the reference, e^(5 t), 10 rad at about 0.74 s; the FMUs all return OK
    path = toy_scenario(stop=20.0, extra="parameters = { controller.gain = -5.0 }")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-plots", "--jobs", "1"]) == 1
    captured = capsys.readouterr()
    runs = {e["name"]: e for e in json.loads((out / "summary.json").read_text())["runs"]}
    assert runs["slow"]["status"] == "ok" and runs["fast"]["status"] == "diverged"
    fast = runs["fast"]
    assert ("beyond metrics.diverged_error (default) = 10 rad (error clock.r - plant.y): the loop diverged"
            in fast["message"])
    assert 74 <= fast["steps_done"] < fast["n_steps"] == 2000  # stopped soon after the bound, not at the end
    # the record ends at the first point beyond the bound (steps of 10 ms), whatever the length of the chunks
    assert f"at t = {fast['steps_done'] * 0.01:.6g} s, beyond" in fast["message"]
    assert fast["improvement_over_baseline"] is None  # its errors cover the steps it ran only
    assert "run 'fast' diverged: the tracking error reached" in captured.err
    assert f"diverged at step {fast['steps_done']}/2000" in captured.out
    assert "* fast: partial (diverged), errors over t = 0 to" in captured.out


def test_the_divergence_bound_is_a_scenario_key(toy_scenario, tmp_path):
    path = toy_scenario()
    path.write_text(path.read_text().replace('mode = "controller.gain"', 'mode = "controller.gain"\ndiverged_error = 0.01'))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-plots"]) == 1
    runs = json.loads((out / "summary.json").read_text())["runs"]
    assert {e["status"] for e in runs} == {"diverged"}
    assert "beyond metrics.diverged_error = 0.01 rad" in runs[0]["message"]


def _step_copy(tmp_path, controller_parameters=""):
    text = (BUNDLED_DIR / "step.toml").read_text().replace(
        'parameters_file = "bundled:parameters/identified_default.toml"',
        'parameters_file = "bundled:parameters/identified_default.toml"' + controller_parameters)
    path = tmp_path / "my_step.toml"
    path.write_text(text)
    return path


def test_a_friction_parameter_the_mode_ignores_is_warned_about_naming_what_matters(tmp_path, capsys):
    path = _step_copy(tmp_path, "\nparameters = { Fc_pos = 0.018 }")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--stop-time", "0.01", "--runs", "fuzzy_observer,static_feedforward",
                 "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert ("run 'fuzzy_observer': controller.Fc_pos makes no difference: mode 3 (fuzzy observer-compensator "
            "with scheduled injection gains L_i) ignores 'Fc_pos'; its friction model is sigma0, d0, n_rules, "
            "rule_velocity, rule_alpha, rule_gain") in err
    assert "run 'static_feedforward': controller.Fc_pos" not in err  # mode 4 reads it
    assert json.loads((out / "summary.json").read_text())["warnings"]


def test_every_mode_reads_what_its_law_uses():
    assert ignored_in_mode(3, "rule_alpha[2]") is None and ignored_in_mode(4, "rule_alpha[2]")
    assert ignored_in_mode(2, "rule_gain[1]")  # the fuzzy model runs without injection
    assert ignored_in_mode(1, "sigma0").startswith("mode 1 (PD only")
    assert ignored_in_mode(3, "K") is None  # not a friction parameter: every mode reads it
    assert set(MODE_PARAMETERS[5]) >= set(MODE_PARAMETERS[4])


def test_a_step_other_than_the_designed_sample_period_is_warned_about(tmp_path, capsys):
    path = _step_copy(tmp_path)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--stop-time", "0.02", "--step", "0.002",
                 "--runs", "pd_only", "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert ("the gains were designed for a sample period of 0.001 s ([design] sample_period); this experiment "
            "steps 0.002 s") in err
    assert main(["run", str(path), "--out", str(out), "--stop-time", "0.02", "--runs", "pd_only", "--no-plots"]) == 0
    assert "sample period" not in capsys.readouterr().err


def test_metrics_of_a_run_gone_to_infinity_raise_no_runtime_warning():
    import warnings
    import numpy as np
    from servo_cosim.scenarios.output.metrics import divergence, run_metrics
    from servo_cosim.scenarios.language.scenario import MetricsSpec, VariableRef

    ref = VariableRef("reference", "q_ref")
    spec = MetricsSpec(reference=ref, position=ref, reference_velocity=ref, transient=0.0)
    t = np.linspace(0.0, 1.0, 5)
    signals = {"time": t, "reference": np.zeros(5), "reference_velocity": np.zeros(5),
               "position": np.array([0.0, 1e200, 1e300, np.inf, np.nan])}
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        metrics = run_metrics(signals, spec)
        reason = divergence(signals, spec)
    assert not np.isfinite(metrics["rms_error"])
    assert reason.startswith("the tracking error reached 1e+200 rad at t = 0.25 s, beyond metrics.diverged_error "
                             "(default) = 1 rad")
