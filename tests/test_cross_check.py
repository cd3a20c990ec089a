"""``servo-cosim export-cross-check``: FMI Cross-Check folders another FMI importer can replay.

Each folder must pass fmpy's cross-check validator, and simulating its FMU
with its ``_in.csv`` and ``_ref.opt`` through fmpy's ``simulate_fmu`` must
give its ``_ref.csv`` (``validate_result`` passes; the same host gives the
same numbers). The experiments must show something: the plant's torque
crosses the break-away level both ways, the controller's inputs are the paper
run's, and its torque is the closed loop's.
"""
import contextlib
import io
import os

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
from fmpy.util import read_ref_opt_file

from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.workflows.cross_check import MAX_CSV_BYTES, folder_of, read_table, reproduce

MODELS = ("FrictionJoint", "FuzzyFrictionController", "ReferenceTrajectory")


@pytest.fixture(scope="module")
def repository(tmp_path_factory):
    """The folder written by ``servo-cosim export-cross-check --out DIR``, and what the command printed."""
    out = tmp_path_factory.mktemp("cross-check")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["export-cross-check", "--out", str(out)]) == 0
    return out, printed.getvalue()


def test_the_layout_is_the_cross_check_repositorys(repository):
    out, printed = repository
    for model in MODELS:
        folder = folder_of(out, model)
        assert folder.relative_to(out).parts[:4] == ("fmus", "2.0", "cs", "linux64")
        assert folder.relative_to(out).parts[4] == "servo-cosim"
        expected = {f"{model}.fmu", f"{model}_ref.csv", f"{model}_ref.opt", "ReadMe.md"}
        if model != "ReferenceTrajectory":
            expected.add(f"{model}_in.csv")
        assert set(os.listdir(folder)) == expected
        assert f"wrote {folder}/" in printed
        for name in os.listdir(folder):
            if name.endswith(".csv"):
                assert (folder / name).stat().st_size <= MAX_CSV_BYTES


@pytest.mark.parametrize("model", MODELS)
def test_fmpys_validator_finds_no_problem(repository, model):
    assert validate_test_fmu(str(folder_of(repository[0], model))) == []


@pytest.mark.parametrize("model", MODELS)
def test_simulate_fmu_with_the_inputs_and_options_reproduces_the_reference(repository, model):
    verdict, deviation = reproduce(folder_of(repository[0], model))
    assert verdict is None
    assert deviation == 0.0  # the same FMU on the same host: the same numbers


def test_the_plants_torque_crosses_the_breakaway_level_both_ways(repository):
    folder = folder_of(repository[0], "FrictionJoint")
    md = read_model_description(str(folder / "FrictionJoint.fmu"))
    start = {v.name: v.start for v in md.modelVariables}
    torque, result = read_table(folder / "FrictionJoint_in.csv"), read_table(folder / "FrictionJoint_ref.csv")
    assert torque["tau"].max() > float(start["Fs_pos"]) and torque["tau"].min() < -float(start["Fs_neg"])
    np.testing.assert_array_equal(torque["time"], result["time"])
    # stuck at first (presliding: z carries the torque), then sliding forward, then backward
    below = np.abs(torque["tau"]) < float(start["Fc_pos"])
    assert np.max(np.abs(result["qd"][below & (torque["time"] < 0.5)])) < 1e-3
    assert result["qd"].max() > 0.1 and result["qd"].min() < -0.1
    options = read_ref_opt_file(str(folder / "FrictionJoint_ref.opt"))
    assert options["StopTime"] == torque["time"][-1] and options["StepSize"] == torque["time"][1]


def test_the_controllers_inputs_and_torque_are_the_paper_runs(repository):
    folder = folder_of(repository[0], "FuzzyFrictionController")
    inputs = read_table(folder / "FuzzyFrictionController_in.csv")
    assert set(inputs.dtype.names[1:]) == {"q_ref", "qd_ref", "qdd_ref", "q", "qd"}
    assert np.ptp(inputs["q"]) > 1e-3 and np.ptp(inputs["q_ref"]) > 1e-3  # the closed loop moves
    readme = (folder / "ReadMe.md").read_text()
    assert "the FMU's start values are the values that run sets" in readme
    line = next(line for line in readme.splitlines() if "servo-cosim master's closed-loop run differ" in line)
    assert float(line.split("at most ")[1].split()[0]) < 1e-12


def test_the_reference_has_no_inputs_and_the_readme_names_the_host(repository):
    folder = folder_of(repository[0], "ReferenceTrajectory")
    assert not (folder / "ReferenceTrajectory_in.csv").exists()
    result = read_table(folder / "ReferenceTrajectory_ref.csv")
    assert np.ptp(result["q_ref"]) > 0.1
    for model in MODELS:
        readme = (folder_of(repository[0], model) / "ReadMe.md").read_text()
        assert "CPython 3.10 (newer is fine)" in readme and "## The experiment" in readme


def test_an_out_that_is_a_file_exits_2_with_one_line(tmp_path, capsys):
    out = tmp_path / "file"
    out.write_text("x")
    assert main(["export-cross-check", "--out", str(out)]) == 2
    stderr = capsys.readouterr().err
    assert stderr.count("\n") == 1 and "is a file; give a folder" in stderr and "Traceback" not in stderr
