"""``summary.json`` says where a result comes from, and a results folder holds the results of one run only."""
import hashlib
import json

from fmpy import read_model_description

from servo_cosim.scenarios.cli.main import main


def test_a_second_run_into_a_folder_removes_the_files_of_the_first(toy_scenario, tmp_path, capsys):
    path, out = toy_scenario(), tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 0
    assert {"slow.csv", "fast.csv", "comparison.png", "fast.png"} <= {p.name for p in out.iterdir()}
    (out / "notes.txt").write_text("mine")
    assert main(["run", str(path), "--out", str(out), "--runs", "slow", "--no-plots"]) == 0
    assert "removed the results of an earlier run" in capsys.readouterr().out
    names = {p.name for p in out.iterdir()}
    assert "fast.csv" not in names and "fast.png" not in names and "comparison.png" not in names
    assert {"slow.csv", "summary.json", "notes.txt"} <= names  # a file it did not write stays
    assert [e["name"] for e in json.loads((out / "summary.json").read_text())["runs"]] == ["slow"]


def test_summary_records_parameters_fmus_scenario_version_clock_and_units(toy_scenario, toy_fmus, tmp_path):
    path, out = toy_scenario(), tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    origin = summary["provenance"]
    assert origin["scenario_text"] == path.read_text()
    assert origin["scenario_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert origin["servo_cosim_version"] and origin["clock"] == "seconds"
    for name, model in (("controller", "ToyController"), ("plant", "ToyPlant"), ("clock", "ToyClock")):
        fmu = toy_fmus[model]
        assert origin["fmus"][name]["sha256"] == hashlib.sha256(fmu.read_bytes()).hexdigest()
        assert origin["fmus"][name]["guid"] == read_model_description(str(fmu)).guid
    runs = {e["name"]: e for e in summary["runs"]}
    # every value set on every FMU: the run's override wins over the component's table
    assert runs["slow"]["parameters"] == {"controller": {"gain": 1.0}, "plant": {"y0": 0.25}, "clock": {}}
    assert runs["fast"]["parameters"]["controller"] == {"gain": 5.0}
    assert set(summary["units"]) == {"time", "clock.r", "plant.y", "controller.u", "controller.e",
                                     "controller.r", "controller.y", "plant.u"}


def test_units_come_from_the_model_descriptions(tmp_path):
    out = tmp_path / "out"
    assert main(["run", "step", "--out", str(out), "--stop-time", "0.01", "--runs", "pd_only", "--no-plots"]) == 0
    units = json.loads((out / "summary.json").read_text())["units"]
    assert units["time"] == "s" and units["plant.q"] == "rad" and units["controller.tau"] == "N.m"
