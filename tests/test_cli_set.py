"""``--set COMPONENT.VARIABLE=VALUE`` on ``run`` and ``export-ssp``: applied to every run, checked, recorded."""
import json
import zipfile

import pytest

from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.language.settings import apply_settings, parse_settings
from test_ssp import parameter_values


def test_a_set_value_reaches_every_run_and_summary_json(tmp_path):
    out = tmp_path / "out"
    assert main(["run", "step", "--out", str(out), "--stop-time", "0.3", "--runs", "pd_only,fuzzy_observer",
                 "--no-plots", "--set", "plant.sigma0=500.0", "--set", "plant.noise_seed=7",
                 "--set", "plant.sigma0=600.0"]) == 0  # the later one wins
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"] == {"plant.sigma0": 600.0, "plant.noise_seed": 7}
    plain = tmp_path / "plain"
    assert main(["run", "step", "--out", str(plain), "--stop-time", "0.3", "--runs", "pd_only", "--no-plots"]) == 0
    set_rms = summary["runs"][0]["rms_error"]
    assert json.loads((plain / "summary.json").read_text())["runs"][0]["rms_error"] != set_rms
    assert json.loads((plain / "summary.json").read_text())["settings"] == {}


def test_a_set_value_wins_over_the_runs_own_overrides(tmp_path):
    out = tmp_path / "out"
    assert main(["run", "step", "--out", str(out), "--stop-time", "0.1", "--no-plots", "--jobs", "1",
                 "--set", "controller.mode=1"]) == 0
    assert {entry["mode"] for entry in json.loads((out / "summary.json").read_text())["runs"]} == {1}


@pytest.mark.parametrize("setting, fragment", [
    ("plant.sigma=1.0", "--set plant.sigma: FrictionJoint ('plant') has no parameter or input 'sigma' "
                        "(did you mean 'sigma2'?)"),
    ("plnt.J=1.0", "--set plnt.J: no component 'plnt' (did you mean 'plant'?)"),
    ("plant.noise_seed=1.5", "--set plant.noise_seed: 'noise_seed' is an Integer; got 1.5"),
    ("plant.position_noise_std=-1.0", "-1.0 is outside the range the FMU declares for 'position_noise_std'"),
    ("plant.J=abc", "cannot read 'abc' as a value"),
    ("plant.J", "expected COMPONENT.VARIABLE=VALUE"),
    ("J=1.0", "expected COMPONENT.VARIABLE=VALUE"),
    ("plant.q=1.0", "'plant.q' is output Real; only parameters and input start values can be set"),
    ("experiment.step=0.01", "--set experiment.step: --set sets FMU parameters, and the experiment is no "
                             "component: to change experiment.step, give `--step H`"),
    ("experiment.stop=1", "to change experiment.stop, give `--stop-time T`"),
    ("experiment.ordering=\"jacobi\"", "to change experiment.ordering, give `--ordering NAME`"),
    ("experiment.clock=\"nanoseconds\"", "to change experiment.clock, give `--clock NAME`"),
    ("experiment.start=0.5", "to change experiment.start, edit the [experiment] table of the scenario file"),
])
def test_a_bad_set_exits_2_with_one_line_naming_it(tmp_path, capsys, setting, fragment):
    assert main(["run", "step", "--out", str(tmp_path / "out"), "--set", setting]) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


def test_values_are_read_as_toml_values():
    scenario = load("step")
    assert parse_settings(["plant.J=0.002", "plant.friction_model=2", "controller.x=true",
                           'controller.s="a b"', "plant.gms_fraction=[0.5, 0.5]"], scenario) == {
        "plant": {"J": 0.002, "friction_model": 2, "gms_fraction": [0.5, 0.5]},
        "controller": {"x": True, "s": "a b"}}
    with pytest.raises(ScenarioError, match="no component 'nope'"):
        parse_settings(["nope.x=1"], scenario)


def test_export_ssp_writes_the_set_value_into_the_parameter_set(tmp_path):
    package = tmp_path / "step.ssp"
    assert main(["export-ssp", "step", "--out", str(package), "--set", "plant.sigma0=500.0"]) == 0
    with zipfile.ZipFile(package) as archive:
        values = parameter_values(archive.read("resources/plant.ssv"))
    assert ("sigma0", "Real", 500.0) in values
    assert main(["export-ssp", "step", "--out", str(package), "--set", "plant.sigma=1.0"]) == 2


def test_an_array_sets_its_leading_elements_and_the_rest_keep_their_values(tmp_path, capsys):
    from servo_cosim.controller.parameter_file import load_parameter_file
    from servo_cosim.scenarios import BUNDLED_DIR
    from servo_cosim.scenarios.engine.fmus import load_system

    designed = load_parameter_file(BUNDLED_DIR / "parameters" / "identified_default.toml")
    scenario = load("step")
    scenario.components["plant"].parameters["ts_rule_velocity"] = [-2.0]  # in the scenario's own table
    system = load_system(apply_settings(scenario, ["controller.rule_gain=[0.5, 0.25]"]))
    for run in scenario.runs:
        values = {variable.name: value for component in ("plant", "controller")
                  for variable, value in system.values[run.name][component]}
        assert values["rule_gain[1]"] == 0.5 and values["rule_gain[2]"] == 0.25
        assert values["rule_gain[3]"] == designed["rule_gain[3]"]  # the parameter file's, unchanged
        assert values["ts_rule_velocity[1]"] == -2.0 and "ts_rule_velocity[2]" not in values  # the FMU's own
    too_long = "[" + ", ".join(["0.1"] * 16) + "]"
    assert main(["run", "step", "--out", str(tmp_path / "out"), "--set", f"controller.rule_gain={too_long}"]) == 2
    assert "'rule_gain' has 15 elements (rule_gain[1]..rule_gain[15]); got an array of 16 values" \
        in capsys.readouterr().err
