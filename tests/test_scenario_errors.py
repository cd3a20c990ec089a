"""Bad input gets one clear line naming the file, the key and the fix, exit status 2 and no traceback.

Scenario files (structure, types, variables against the FMUs' model
descriptions), FMU files, command-line options, and values an FMU rejects
when it is set up (before the first step).
"""
import json
from pathlib import Path
import re
import shutil
import sys

import pytest

from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios import BUNDLED_DIR, bundled_scenarios

# (replace this, with that) in the toy scenario -> fragments the message must contain
CASES = {
    "typo in a key": (
        "stop = 1.0", "stpo = 1.0",
        ["experiment.stpo: unknown key 'stpo' in experiment (did you mean 'stop'?); "
         "allowed keys: start, stop, step, ordering, clock"]),
    "unknown clock": (
        "stop = 1.0", 'stop = 1.0\nclock = "nanosecond"',
        ["experiment.clock: unknown clock 'nanosecond' (did you mean 'nanoseconds'?)"]),
    "a step libcosim's clock cannot hold": (
        "stop = 1.0", 'stop = 1.0\nclock = "nanoseconds"\nstart = 1e-10',
        ["experiment.start: 1e-10 s is not a whole number of nanoseconds"]),
    "typo in a table name": (
        "[record]", "[recrod]",
        ["recrod: unknown key 'recrod' in top level (did you mean 'record'?)", "allowed keys: description,"]),
    "unknown output": (
        'from = "plant.y"', 'from = "plant.yy"',
        ["connections[2].from: ToyPlant ('plant') has no variable 'yy' (did you mean 'y'?); its outputs: y"]),
    "unknown component": (
        'from = "clock.r"', 'from = "clok.r"',
        ["connections[1].from: unknown component 'clok' (did you mean 'clock'?); "
         "components: controller, plant, clock"]),
    "not component.variable": (
        'from = "clock.r"', 'from = "clock"',
        ["connections[1].from: 'clock' is not of the form component.variable"]),
    "an input as source": (
        'from = "plant.y"', 'from = "controller.r"',
        ["connections[2].from: 'controller.r' is input Real; expected output"]),
    "two sources for one input": (
        'to = "controller.y"', 'to = "controller.r"',
        ["connections[2].to: input 'controller.r' already has a source ('clock.r' in an earlier connection)"]),
    "a Real for an Integer": (
        "controller.gain = 1.0 }", "controller.gain = 1.0, plant.fail_mode = 2.0 }",
        ["runs[1].parameters.plant.fail_mode: 'fail_mode' is an Integer; got 2.0",
         "write a whole number without a decimal point, e.g. 2"]),
    "a string for a Real": (
        "gain = 5.0", 'gain = "five"',
        ["components.controller.parameters.gain: expected a Real value for 'gain', e.g. 0.5; got 'five' (a string)"]),
    "unknown parameter": (
        "controller.gain = 1.0", "controller.gian = 1.0",
        ["runs[1].parameters.controller.gian: ToyController ('controller') has no parameter or input 'gian' "
         "(did you mean 'gain'?)"]),
    "setting an output": (
        "y0 = 0.25", "y = 0.25",
        ["components.plant.parameters.y: 'plant.y' is output Real; only parameters and input start values"]),
    "setting a connected input": (
        "y0 = 0.25", "u = 0.25",
        ["components.plant.parameters.u: input 'plant.u' is connected to 'controller.u'; it cannot also be set"]),
    "wrong type of step": (
        "step = 0.01", 'step = "fast"',
        ["experiment.step: expected communication step in s, e.g. step = 0.001; got 'fast' (a string)"]),
    "stop not on the step grid": (
        "stop = 1.0", "stop = 1.005",
        ["experiment.stop: stop - start = 1.005 s is not a whole number of steps of 0.01 s"]),
    "unknown ordering": (
        'ordering = "gauss-seidel"', 'ordering = "gauss"',
        ["experiment.ordering: unknown ordering 'gauss' (did you mean 'gauss-seidel'?)"]),
    "negative delay": (
        "delay = 0", "delay = -1",
        ["connections[3].delay: expected delay = N, a whole number of communication steps >= 0; got -1"]),
    "missing FMU file": (
        "ToyPlant.fmu", "ToyPlnt.fmu",
        ["components.plant.fmu: FMU file not found:", "ToyPlnt.fmu"]),
    "unknown FMU name": (
        None, ("fmu = ", 'fmu = "FrictionJiont"  # '),
        ["components.controller.fmu: unknown FMU 'FrictionJiont' (did you mean 'FrictionJoint'?); expected one of "
         "FrictionJoint, FuzzyFrictionController, ReferenceTrajectory or a path ending in .fmu"]),
    "unknown baseline": (
        'baseline = "slow"', 'baseline = "pd"',
        ["metrics.baseline: no run named 'pd'; runs: slow, fast"]),
    "duplicate run": (
        'name = "fast"', 'name = "slow"',
        ["runs[2].name: a run named 'slow' already exists"]),
    "TOML syntax": (
        "[experiment]", "[experiment",
        ["TOML syntax error: Expected ']' at the end of a table declaration (at line 3, column 12)"]),
    "a boolean for a Real": (
        "gain = 5.0", "gain = true",
        ["components.controller.parameters.gain: expected a Real value for 'gain', e.g. 0.5; got True (a boolean)"]),
    "a boolean for an Integer": (
        "controller.gain = 1.0 }", "controller.gain = 1.0, plant.fail_mode = true }",
        ["runs[1].parameters.plant.fail_mode: 'fail_mode' is an Integer; got True (a boolean)"]),
    "an Integer beyond 32 bits": (
        "controller.gain = 1.0 }", "controller.gain = 1.0, plant.fail_mode = 4294967297 }",
        ["runs[1].parameters.plant.fail_mode: 'fail_mode' is an Integer (32 bits); 4294967297 is outside "
         "-2147483648..2147483647"]),
    "a non-finite Real": (
        "gain = 5.0", "gain = nan",
        ["components.controller.parameters.gain: expected a Real value for 'gain', e.g. 0.5; got nan, "
         "which is not a finite number"]),
    "an infinite stop time": (
        "stop = 1.0", "stop = inf",
        ["experiment.stop: expected stop time in s, e.g. stop = 10.0; got inf, which is not a finite number"]),
    "stop before start": (
        "stop = 1.0", "start = 2.0\nstop = 1.0",
        ["experiment.stop: must be greater than start = 2.0 s; got 1.0"]),
    "a zero step": (
        "step = 0.01", "step = 0.0",
        ["experiment.step: must be > 0 s; got 0.0"]),
    "a step longer than the run": (
        "step = 0.01", "step = 2.0",
        ["experiment.step: 2.0 s is longer than the run (stop - start = 1.0 s); choose a step that divides it"]),
    "an output as destination": (
        'to = "controller.y"', 'to = "plant.y"',
        ["connections[2].to: 'plant.y' is output Real; expected input"]),
    "a connection to a parameter": (
        'to = "controller.y"', 'to = "controller.gain"',
        ["connections[2].to: 'controller.gain' is parameter Real; expected input"]),
    "a parameter as source": (
        'from = "plant.y"', 'from = "plant.y0"',
        ["connections[2].from: 'plant.y0' is parameter Real; expected output"]),
    "unknown recorded variable": (
        '"plant.u"]', '"plant.uu"]',
        ["record.variables[7]: ToyPlant ('plant') has no variable 'uu' (did you mean 'u'?)"]),
    "missing parameters_file": (
        "parameters = { gain = 5.0 }", 'parameters_file = "nosuch.toml"\nparameters = { gain = 5.0 }',
        ["components.controller.parameters_file: no such parameter file: ",
         "nosuch.toml (looked in ", " only: a relative path starts at the scenario file's folder, "
         "bundled:PATH at the bundled scenarios' folder)"]),
}


def bad_file(toy_scenario, old, new):
    path = toy_scenario()
    text = path.read_text()
    if old is None:  # replace the first occurrence only
        old, new = new
        text = text.replace(old, new, 1)
    else:
        assert old in text, old
        text = text.replace(old, new)
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", CASES)
def test_bad_scenario_gets_one_clear_line(toy_scenario, case, capsys):
    old, new, fragments = CASES[case]
    path = bad_file(toy_scenario, old, new)
    with pytest.raises(ScenarioError) as caught:
        load_system(load(path), build=False)
    message = str(caught.value)
    assert message.startswith(f"{path}: "), message
    for fragment in fragments:
        assert fragment in message
    # the command line prints the same line, no traceback, and exits 2
    assert main(["run", str(path), "--out", str(path.parent / "out")]) == 2
    captured = capsys.readouterr()
    assert captured.err == f"servo-cosim: error: {message}\n"
    assert "Traceback" not in captured.out + captured.err


def test_typo_in_a_bundled_scenario_copy_names_the_key(tmp_path, capsys):
    from servo_cosim.scenarios import BUNDLED_DIR
    text = (BUNDLED_DIR / "paper.toml").read_text()
    assert "reversal_velocity =" in text
    path = tmp_path / "my_paper.toml"
    path.write_text(text.replace("reversal_velocity =", "reversal_velocty ="))
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert err == (f"servo-cosim: error: {path}: metrics.reversal_velocty: unknown key 'reversal_velocty' in "
                   f"metrics (did you mean 'reversal_velocity'?); allowed keys: reference, position, "
                   f"reference_velocity, transient, reversal_velocity, baseline, mode, diverged_error\n")


def test_unknown_scenario_name_lists_the_bundled_ones(capsys):
    assert main(["run", "papr"]) == 2
    err = capsys.readouterr().err
    names = ", ".join(bundled_scenarios())
    assert err == (f"servo-cosim: error: unknown scenario 'papr' (did you mean 'paper'?); bundled scenarios: "
                   f"{names}; or give the path of a .toml file\n")


def test_debug_shows_the_traceback(toy_scenario, capsys):
    path = bad_file(toy_scenario, "stop = 1.0", "stpo = 1.0")
    assert main(["run", str(path), "--debug"]) == 2
    assert "Traceback" in capsys.readouterr().err


def test_bad_command_line_arguments_exit_2(capsys):
    with pytest.raises(SystemExit) as caught:
        main(["run", "paper", "--ordering", "sideways"])
    assert caught.value.code == 2
    assert "invalid choice: 'sideways'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as caught:
        main(["run", "paper", "--jobs", "0"])
    assert caught.value.code == 2


def test_bad_override_values_name_the_option(toy_scenario, capsys):
    path = toy_scenario()
    assert main(["run", str(path), "--stop-time", "-1"]) == 2
    assert capsys.readouterr().err == (f"servo-cosim: error: {path}: experiment.stop (--stop-time): must be "
                                       f"greater than start = 0.0 s; got -1.0\n")
    assert main(["run", str(path), "--step", "0"]) == 2
    assert "experiment.step (--step): must be > 0 s; got 0.0" in capsys.readouterr().err
    assert main(["run", str(path), "--runs", "fsat"]) == 2
    assert f"{path}: --runs: no run named 'fsat' (did you mean 'fast'?); runs: slow, fast" in capsys.readouterr().err


def run_cli(capsys, *args):
    """``(exit status, stderr)`` of ``servo-cosim run ...``; stdout is dropped."""
    status = main(["run", *map(str, args)])
    return status, capsys.readouterr().err


def test_parameters_file_with_an_unknown_key_names_the_file(toy_scenario, capsys):
    path = bad_file(toy_scenario, "parameters = { gain = 5.0 }",
                    'parameters_file = "tuned.toml"\nparameters = { gain = 5.0 }')
    tuned = path.parent / "tuned.toml"
    tuned.write_text("[controller]\ngian = 2.0\n")
    status, err = run_cli(capsys, path, "--out", path.parent / "out")
    assert status == 2 and "Traceback" not in err
    assert err == (f"servo-cosim: error: {path}: components.controller.parameters_file: {tuned} [controller] gian: "
                   f"ToyController ('controller') has no parameter or input 'gian' (did you mean 'gain'?); its "
                   f"parameters and inputs: r, y, gain\n")


def test_parameters_table_wins_over_the_parameters_file(toy_scenario):
    path = bad_file(toy_scenario, "parameters = { gain = 5.0 }",
                    'parameters_file = "tuned.toml"\nparameters = { gain = 5.0 }')
    (path.parent / "tuned.toml").write_text("[controller]\ngain = 3.0\n")
    system = load_system(load(path), build=False)
    assert system.value("fast", load(path).metrics.mode) == 5.0


def _rewrite(source, target, change):
    """Copy the FMU archive ``source`` to ``target``, passing each member through ``change(name, data)``."""
    import zipfile
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for info in old.infolist():
            data = change(info.filename, old.read(info.filename))
            if data is not None:
                new.writestr(info, data)
    return target


def _model_exchange_only(name, data):
    import re
    if name != "modelDescription.xml":
        return data
    return re.sub(rb"<CoSimulation\b[^>]*?(/>|>.*?</CoSimulation>)", b'<ModelExchange modelIdentifier="ToyPlant"/>',
                  data, flags=re.S)


def _without_this_platform(name, data):
    from fmpy import platform
    return None if name.startswith(f"binaries/{platform}/") else data


def _text_file(fmu, target):
    target.write_text("not an FMU")
    return target


def _truncated(fmu, target):
    target.write_bytes(fmu.read_bytes()[:2000])
    return target


BROKEN_FMUS = {
    "a text file": (_text_file,
                    "(File is not a zip file); expected an FMI 2.0 FMU, a zip archive with a modelDescription.xml"),
    "a truncated copy": (_truncated, "(File is not a zip file); expected an FMI 2.0 FMU"),
    "a zip without modelDescription.xml": (
        lambda fmu, target: _rewrite(fmu, target, lambda n, d: None if n == "modelDescription.xml" else d),
        "There is no item named 'modelDescription.xml' in the archive"),
    "a model exchange FMU": (lambda fmu, target: _rewrite(fmu, target, _model_exchange_only),
                             "is not a co-simulation FMU (model exchange only); servo-cosim runs FMI 2.0 "
                             "co-simulation FMUs"),
    "no binary for this platform": (lambda fmu, target: _rewrite(fmu, target, _without_this_platform),
                                    "has no binary for this platform"),
}


@pytest.mark.parametrize("case", BROKEN_FMUS)
def test_a_broken_fmu_is_refused_before_any_instance(toy_scenario, toy_fmus, case, capsys):
    make, fragment = BROKEN_FMUS[case]
    path = toy_scenario()
    broken = make(toy_fmus["ToyPlant"], path.parent / "Broken.fmu")
    path.write_text(path.read_text().replace(str(toy_fmus["ToyPlant"]), str(broken)))
    out = path.parent / "out"
    status, err = run_cli(capsys, path, "--out", out)
    assert status == 2
    assert err.startswith(f"servo-cosim: error: {path}: components.plant.fmu: ") and err.count("\n") == 1
    assert fragment in err and "Traceback" not in err
    assert not out.exists()  # refused before anything ran or was written


def test_debug_shows_the_traceback_of_an_fmu_error(toy_scenario, toy_fmus, capsys):
    path = toy_scenario()
    broken = path.parent / "Broken.fmu"
    broken.write_text("not an FMU")
    path.write_text(path.read_text().replace(str(toy_fmus["ToyPlant"]), str(broken)))
    status, err = run_cli(capsys, path, "--debug")
    assert status == 2
    assert "Traceback" in err and err.endswith("expected an FMI 2.0 FMU, a zip archive with a modelDescription.xml\n")


def test_fmu_dir_without_the_fmu_is_an_error_and_is_left_alone(tmp_path, capsys):
    empty = tmp_path / "fmus"
    empty.mkdir()
    status, err = run_cli(capsys, "step", "--fmu-dir", empty, "--out", tmp_path / "out")
    assert status == 2 and "Traceback" not in err
    assert err == (f"servo-cosim: error: {BUNDLED_DIR / 'step.toml'}: components.controller.fmu: --fmu-dir {empty}: "
                   f"FMU file not found: {empty / 'FuzzyFrictionController.fmu'} (run `servo-cosim build --fmu-dir "
                   f"{empty}`)\n")
    assert list(empty.iterdir()) == []  # nothing built into a folder the user named
    status, err = run_cli(capsys, "step", "--fmu-dir", tmp_path / "nowhere")
    assert status == 2 and f"--fmu-dir: {tmp_path / 'nowhere'} is not a folder" in err


def test_out_that_cannot_hold_the_results(toy_scenario, tmp_path, capsys):
    path = toy_scenario()
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    status, err = run_cli(capsys, path, "--out", a_file)
    assert status == 2 and err == f"servo-cosim: error: --out: {a_file} is a file, not a folder; give a folder " \
                                  f"for the results\n"
    status, err = run_cli(capsys, path, "--out", a_file / "sub")
    assert status == 2 and err == (f"servo-cosim: error: --out: cannot create the folder {a_file / 'sub'}: "
                                   f"{a_file} is a file; give a folder for the results\n")
    locked = Path("/proc/self")  # a folder nobody, not even root, can create files in
    if sys.platform.startswith("linux") and locked.is_dir():
        status, err = run_cli(capsys, path, "--out", locked / "out")
        assert status == 2 and err == (f"servo-cosim: error: --out: cannot write in {locked} (permission denied); "
                                       f"give a folder you can write to\n")


def test_bad_runs_option(toy_scenario, capsys):
    path = toy_scenario()
    for text in ("", ", ,"):
        status, err = run_cli(capsys, path, "--runs", text)
        assert status == 2 and err == f"servo-cosim: error: {path}: --runs: no run name given; runs: slow, fast\n"
    status, err = run_cli(capsys, path, "--runs", "fast,slow,fast")
    assert status == 2 and err == f"servo-cosim: error: {path}: --runs: 'fast' is listed twice; give each run once\n"


def test_a_folder_given_as_scenario(tmp_path, capsys):
    status, err = run_cli(capsys, tmp_path)
    assert status == 2
    assert err == f"servo-cosim: error: {tmp_path}: is a folder; give a scenario .toml file or a bundled scenario name\n"


def test_a_run_too_long_for_the_memory_is_refused_before_it_starts(toy_scenario, tmp_path, capsys):
    out = tmp_path / "out"
    # 1e9 steps, the most a run may have: about 320 GB
    status, err = run_cli(capsys, toy_scenario(), "--stop-time", "1e7", "--out", out)
    assert status == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "experiment: 1000000000 steps of 0.01 s need about" in err
    assert "GB of memory for the recorded values; this computer has" in err
    assert not out.exists()


def test_a_value_the_fmu_rejects_at_set_up_exits_2_with_its_log(toy_scenario, tmp_path, capsys):
    path = bad_file(toy_scenario, "y0 = 0.25", "y0 = 500.0")
    out = tmp_path / "out"
    status, err = run_cli(capsys, path, "--out", out, "--jobs", "1", "--no-plots")
    assert status == 2
    # one line for both runs: the component, the FMI function, the FMU's own message
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"servo-cosim: error: {path}: every run: FMU 'plant' (ToyPlant, ToyPlant.fmu) returned "
                          f"fmi2Fatal from fmi2ExitInitializationMode at t = 0 s; its log: ")
    assert "y0 = 500.0 is out of range: allowed -100..100" in err
    assert err.endswith("(at set-up, before the first step: check the parameter values)\n")
    summary = json.loads((out / "summary.json").read_text())
    assert [(e["status"], e["steps_done"], e["csv"]) for e in summary["runs"]] == [("failed", 0, None)] * 2
    assert not list(out.glob("*.csv"))


def test_a_value_one_run_sets_names_that_run(toy_scenario, tmp_path, capsys):
    path = toy_scenario(extra="parameters = { plant.y0 = -101.0 }")
    status, err = run_cli(capsys, path, "--out", tmp_path / "out", "--jobs", "2", "--no-plots")
    assert status == 2 and err.count("\n") == 1
    assert err.startswith(f"servo-cosim: error: {path}: run 'fast': FMU 'plant' (ToyPlant, ToyPlant.fmu) returned ")
    assert "y0 = -101.0 is out of range" in err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [e["status"] for e in summary["runs"]] == ["ok", "failed"]


def test_a_failure_at_the_first_step_is_a_simulation_failure(toy_scenario, tmp_path, capsys):
    path = toy_scenario(extra="parameters = { plant.fail_mode = 2, plant.fail_time = 0.0 }")
    status, err = run_cli(capsys, path, "--out", tmp_path / "out", "--jobs", "1", "--no-plots")
    assert status == 1
    assert "servo-cosim: run 'fast': FMU 'plant' (ToyPlant, ToyPlant.fmu) returned fmi2Discard from fmi2DoStep " \
           "at t = 0 s" in err


def test_the_joint_fmu_rejecting_a_parameter_exits_2(tmp_path, capsys):
    text = (BUNDLED_DIR / "step.toml").read_text()
    path = tmp_path / "step.toml"
    # Fs_pos = 0.01 is inside its declared range; only the FMU knows it must be >= Fc_pos (0.015 N.m)
    path.write_text(text.replace('fmu = "FrictionJoint"', 'fmu = "FrictionJoint"\nparameters = { Fs_pos = 0.01 }'))
    status, err = run_cli(capsys, path, "--out", tmp_path / "out", "--stop-time", "0.01", "--runs", "pd_only",
                          "--no-plots")
    assert status == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"servo-cosim: error: {path}: run 'pd_only': FMU 'plant' (FrictionJoint, "
                          f"FrictionJoint.fmu) returned fmi2")
    assert re.search(r"\bFs_pos = 0\.01\b", err.split("its log: ", 1)[1]), err  # the FMU names the value


def test_identify_and_design_check_out_before_any_work(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    assert main(["identify", "--out", str(a_file)]) == 2
    assert capsys.readouterr().err == (f"servo-cosim: error: --out: {a_file} is a file, not a folder; "
                                       f"give a folder for the results\n")
    params = BUNDLED_DIR / "parameters" / "identified_default.toml"
    assert main(["design", "--params", str(params), "--out", str(a_file / "sub")]) == 2
    assert capsys.readouterr().err == (f"servo-cosim: error: --out: cannot create the folder {a_file / 'sub'}: "
                                       f"{a_file} is a file; give a folder for the results\n")


def test_identify_with_a_broken_plant_fmu(tmp_path, capsys):
    broken = tmp_path / "Broken.fmu"
    broken.write_text("not an FMU")
    assert main(["identify", "--plant", str(broken), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.endswith(f"servo-cosim: error: --plant: cannot read {broken} as an FMU (File is not a zip "
                        f"file); expected an FMI 2.0 FMU, a zip archive with a modelDescription.xml\n")


def test_identify_with_a_plant_value_the_fmu_rejects(tmp_path, capsys):
    # Fs_pos = 0.01 passes its declared range; the FMU refuses it at initialization (it must be >= Fc_pos)
    assert main(["identify", "--plant-param", "Fs_pos=0.01", "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("servo-cosim: error: --plant-param: the identification co-simulation could not start: "
                          "FMU 'plant' (FrictionJoint, FrictionJoint.fmu) returned fmi2")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", [["run"], ["export-ssp", "--out", "x.ssp"]])
def test_a_failing_fmu_build_exits_1_with_one_line(toy_scenario, monkeypatch, capsys, command, tmp_path):
    import servo_cosim.scenarios.cli.common

    def broken_build(*args, **kwargs):
        raise RuntimeError("gcc: command not found")
    monkeypatch.setattr(servo_cosim.scenarios.cli.common, "load_system", broken_build)
    argv = [command[0], str(toy_scenario())] + command[1:]
    argv = [a if a != "x.ssp" else str(tmp_path / "x.ssp") for a in argv]
    if command[0] == "run":
        argv += ["--out", str(tmp_path / "out")]
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert captured.err == "servo-cosim: error: building the FMUs failed: gcc: command not found\n"


def test_a_relative_parameters_file_is_looked_for_in_the_scenario_folder_only(tmp_path, capsys):
    """A relative parameters_file never silently gets the bundled file of that name."""
    text = (BUNDLED_DIR / "step.toml").read_text().replace('"bundled:parameters/identified_default.toml"',
                                                           '"parameters/identified_default.toml"')
    path = tmp_path / "step.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as error:
        load(path)
    message = str(error.value)
    assert f"no such parameter file: {tmp_path / 'parameters' / 'identified_default.toml'}" in message
    assert f"looked in {tmp_path} only" in message
    assert 'parameters_file = "bundled:parameters/identified_default.toml"' in message
    # the explicit prefix takes the bundled file; a file beside the scenario is the one used
    path.write_text(text.replace('"parameters/identified_default.toml"', '"bundled:parameters/identified_default.toml"'))
    assert load(path).components["controller"].parameters
    (tmp_path / "parameters").mkdir()
    (tmp_path / "parameters" / "identified_default.toml").write_text("[controller]\nK = 0.2\n")
    path.write_text(text)
    assert load(path).components["controller"].parameters["K"] == 0.2


@pytest.mark.parametrize("where", ["--set", "scenario", "parameters file"])
def test_a_value_on_an_excluded_bound_is_refused_before_any_fmu_is_instantiated(tmp_path, capsys, monkeypatch,
                                                                                 where):
    """J > 0: FMI's min = 0.0 is inclusive, the joint's bound is not; the refusal names the bound."""
    import servo_cosim.scenarios.engine.master

    def no_instance(*args, **kwargs):
        raise AssertionError("an FMU was instantiated")
    monkeypatch.setattr(servo_cosim.scenarios.engine.master.Master, "run", no_instance)
    text = (BUNDLED_DIR / "step.toml").read_text()
    argv = ["run", str(tmp_path / "step.toml"), "--out", str(tmp_path / "out"), "--jobs", "1", "--no-plots"]
    if where == "--set":
        argv += ["--set", "plant.J=0"]
        key = "--set plant.J"
    elif where == "scenario":
        text = text.replace('fmu = "FrictionJoint"', 'fmu = "FrictionJoint"\nparameters = { J = 0.0 }')
        key = "components.plant.parameters.J"
    else:
        params = (BUNDLED_DIR / "parameters" / "identified_default.toml").read_text()
        start = params.index("\nlambda = ")
        end = params.index("\n", start + 1)
        (tmp_path / "zero.toml").write_text(params[:start] + "\nlambda = 0.0" + params[end:])
        text = text.replace('"bundled:parameters/identified_default.toml"', '"zero.toml"')
        key = f"components.controller.parameters_file: {tmp_path / 'zero.toml'} [controller] lambda"
    (tmp_path / "step.toml").write_text(text)
    assert main(argv) == 2
    err = capsys.readouterr().err
    variable, unit = ("J", "kg.m2") if where != "parameters file" else ("lambda", "1/s")
    assert err == (f"servo-cosim: error: {tmp_path / 'step.toml'}: {key}: 0.0 is on the excluded lower bound of "
                   f"'{variable}': it must be > 0.0 {unit}\n")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["paper", "step", "reversal", "load_disturbance"])
def test_a_bundled_scenario_copied_to_an_empty_folder_runs_there(tmp_path, monkeypatch, capsys, name):
    folder = tmp_path / "mine"
    folder.mkdir()
    shutil.copy(BUNDLED_DIR / f"{name}.toml", folder / f"{name}.toml")
    monkeypatch.chdir(folder)
    assert main(["run", f"{name}.toml", "--stop-time", "0.05", "--runs", "pd_only", "--no-plots"]) == 0, \
        capsys.readouterr().err
    assert (folder / "results" / name / "pd_only.csv").is_file()


def test_the_bundled_study_copied_to_an_empty_folder_finds_its_scenario(tmp_path):
    from servo_cosim.scenarios.language.study import load_study

    shutil.copy(BUNDLED_DIR / "studies" / "robustness.toml", tmp_path / "robustness.toml")
    assert load_study(tmp_path / "robustness.toml").scenario.resolve() == (BUNDLED_DIR / "paper.toml").resolve()
