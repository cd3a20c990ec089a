"""``servo-cosim export-container``: the closed loop as one FMI 2.0 FMU built by fmu-manipulation-toolbox.

The container must pass ``fmpy validate`` and ``fmutool -check``, declare the
units of its variables, and run, under fmpy's ``simulate_fmu``, exactly the
servo-cosim master's run of the same ordering (sequential mode for
Gauss-Seidel, the default mode for Jacobi) at every communication point.
"""
import os
from pathlib import Path
import shutil
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.language.scenario import VariableRef, load
from servo_cosim.scenarios.output.results import read_csv
from servo_cosim.scenarios.workflows.container import caveats, export_container

STOP = 0.5  # s: 500 communication steps, the start-up from z0 and the first motion


@pytest.fixture(scope="module", params=["gauss-seidel", "jacobi"])
def exported(request, tmp_path_factory):
    """(system, container path) of the paper's fuzzy_observer run, 0.5 s, in one ordering."""
    system = load_system(load("paper", stop=STOP, ordering=request.param))
    out = tmp_path_factory.mktemp("container") / "paper_loop.fmu"
    rules = export_container(system, out, "fuzzy_observer")
    assert rules.sequential == (request.param == "gauss-seidel")
    return system, out


def test_the_container_runs_the_masters_run_bit_for_bit(exported):
    system, out = exported
    ours = simulate(system, "fuzzy_observer")
    assert ours.status == "ok", ours.message
    theirs = simulate_fmu(str(out), stop_time=STOP, output=["q", "q_ref"], output_interval=system.experiment.step)
    assert len(theirs) == len(ours.signals["position"]) == 501
    np.testing.assert_array_equal(theirs["time"], ours.signals["time"])
    assert np.ptp(ours.signals["position"]) > 1e-3  # the joint moves
    np.testing.assert_array_equal(theirs["q"], ours.signals["position"])
    np.testing.assert_array_equal(theirs["q_ref"], ours.signals["reference"])


def test_the_container_equals_the_run_csv_bit_for_bit(exported, tmp_path):
    """The documented agreement, checked from the file: the run's CSV holds every digit."""
    system, out = exported
    folder = tmp_path / "run"
    assert main(["run", "paper", "--runs", "fuzzy_observer", "--stop-time", str(STOP), "--ordering",
                 system.experiment.ordering, "--out", str(folder), "--no-plots"]) == 0
    columns, rows = read_csv(folder / "fuzzy_observer.csv")
    theirs = simulate_fmu(str(out), stop_time=STOP, output=["q", "tau"], output_interval=system.experiment.step)
    every = system.scenario.decimation  # the CSV keeps every 10th communication point
    np.testing.assert_array_equal(rows[:, 0], theirs["time"][::every])
    np.testing.assert_array_equal(rows[:, columns.index("plant.q")], theirs["q"][::every])
    np.testing.assert_array_equal(rows[:, columns.index("controller.tau")], theirs["tau"][::every])


def test_the_container_passes_fmpy_validate(exported):
    assert validate_fmu(str(exported[1])) == []


def test_the_container_passes_fmutool_check(exported):
    fmutool = shutil.which("fmutool") or str(Path(sys.executable).parent / "fmutool")
    result = subprocess.run([fmutool, "-input", str(exported[1]), "-check"], capture_output=True, text=True,
                            timeout=300)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "No semantic error against the FMI-2 standard" in output, output
    assert "ERROR" not in output and "WARNING" not in output, output


def test_outputs_carry_units_and_the_runs_values_are_start_values(exported):
    system, out = exported
    md = read_model_description(str(out))
    variables = {v.name: v for v in md.modelVariables}
    outputs = {name for name, v in variables.items() if v.causality == "output"}
    assert outputs == {ref.variable for ref in system.scenario.record}
    expected_units = {"q": "rad", "qd": "rad/s", "tau": "N.m", "friction_torque": "N.m", "z_hat": "rad"}
    assert {name: variables[name].unit for name in expected_units} == expected_units
    assert {u.name for u in md.unitDefinitions} >= set(expected_units.values())
    assert variables["tau_load"].causality == "input" and variables["tau_load"].unit == "N.m"
    amplitude = variables["amplitude"]  # the reference's parameters, settable from outside
    assert amplitude.causality == "parameter" and amplitude.unit == "rad"
    assert float(amplitude.start) == system.value("fuzzy_observer", VariableRef("reference", "amplitude"))
    experiment = md.defaultExperiment
    assert tuple(map(float, (experiment.startTime, experiment.stopTime, experiment.stepSize))) == \
        (0.0, STOP, system.experiment.step)


def test_the_reference_is_driven_from_outside(exported):
    out = exported[1]
    nominal = simulate_fmu(str(out), stop_time=0.2, output=["q_ref"])
    half = simulate_fmu(str(out), stop_time=0.2, output=["q_ref"], start_values={"amplitude": 0.5})
    assert np.max(np.abs(nominal["q_ref"])) > 0
    np.testing.assert_allclose(half["q_ref"], 0.5 * nominal["q_ref"], rtol=1e-12, atol=0)


def test_a_delay_is_named_as_what_the_container_cannot_express():
    scenario = load("paper", stop=STOP)
    torque = next(c for c in scenario.connections if c.target.variable == "tau")
    assert caveats(load_system(scenario)) == []
    torque.delay = 1
    (note,) = caveats(load_system(scenario))
    assert "delay = 1" in note and "connected directly" in note


@pytest.mark.parametrize("argv, message", [
    (["--run", "fuzzy_observr"], "--run: no run named 'fuzzy_observr' (did you mean 'fuzzy_observer'?)"),
    (["--out", "OUT.zip"], "must name a .fmu file"),
    (["--out", "paper-loop.fmu"], "must be a C identifier"),
])
def test_cli_user_errors_exit_2_with_one_line_and_leave_the_old_file(tmp_path, capsys, argv, message):
    out = tmp_path / "paper_loop.fmu"
    out.write_bytes(b"the previous container")
    argv = ["export-container", "paper", "--out", str(out)] + argv
    argv = [str(tmp_path / a) if a in ("OUT.zip", "paper-loop.fmu") else a for a in argv]
    assert main(argv) == 2
    stderr = capsys.readouterr().err
    assert stderr.count("\n") == 1 and message in stderr and "Traceback" not in stderr
    assert out.read_bytes() == b"the previous container" and os.listdir(tmp_path) == ["paper_loop.fmu"]


def test_cli_writes_the_container(tmp_path, capsys):
    out = tmp_path / "paper_loop.fmu"
    assert main(["export-container", "paper", "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert f"wrote {out}: scenario paper, run fuzzy_observer, 3 FMUs, 6 links, 10 outputs" in stdout
    assert "sequential (Gauss-Seidel, declared order)" in stdout
    assert validate_fmu(str(out)) == [] and os.listdir(tmp_path) == ["paper_loop.fmu"]
