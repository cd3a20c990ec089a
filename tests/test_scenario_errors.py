"""A malformed scenario file gets one clear line naming the file, the key and the expected form."""
import pytest

from scenarios.cli import main
from scenarios.fmus import load_system
from scenarios.scenario import ScenarioError, load
from scenarios import bundled_scenarios

# (replace this, with that) in the toy scenario -> fragments the message must contain
CASES = {
    "typo in a key": (
        "stop = 1.0", "stpo = 1.0",
        ["experiment.stpo: unknown key 'stpo' in experiment (did you mean 'stop'?); "
         "allowed keys: start, stop, step, ordering"]),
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
    from scenarios import BUNDLED_DIR
    text = (BUNDLED_DIR / "paper.toml").read_text()
    assert "reversal_velocity =" in text
    path = tmp_path / "my_paper.toml"
    path.write_text(text.replace("reversal_velocity =", "reversal_velocty ="))
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert err == (f"servo-cosim: error: {path}: metrics.reversal_velocty: unknown key 'reversal_velocty' in "
                   f"metrics (did you mean 'reversal_velocity'?); allowed keys: reference, position, "
                   f"reference_velocity, transient, reversal_velocity, baseline, mode\n")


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
