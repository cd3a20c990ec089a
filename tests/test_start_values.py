"""The controller FMU's start values are the identified and designed set of the paper's experiment.

``build_fmus.build`` bakes ``scenarios/bundled/parameters/identified_default.toml`` (or the
file of ``servo-cosim build --params FILE``) into the controller FMU: its
``modelDescription.xml`` start values, what an instance holds before anything is
set, and its page all say the same. A scenario that sets nothing on the
controller but its mode reproduces the paper run.
"""
import hashlib
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from servo_cosim import build_fmus
from servo_cosim.controller.parameter_file import load_parameter_file
from servo_cosim.controller.parameters import ControllerParameters
from servo_cosim.scenarios.engine.fmus import Unpacked, load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.output.metrics import run_metrics
from servo_cosim.scenarios.language.scenario import load

ROOT = Path(__file__).resolve().parents[1]
NAME = "FuzzyFrictionController"
PAPER_SET = load_parameter_file(build_fmus.DEFAULT_PARAMETER_FILE)


def start_values(fmu):
    with zipfile.ZipFile(fmu) as archive:
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    out = {}
    for variable in root.iter("ScalarVariable"):
        element = variable[0]
        if element.get("start") is not None:
            text = element.get("start")
            out[variable.get("name")] = int(text) if element.tag == "Integer" else float(text)
    return out


@pytest.fixture(scope="module")
def controller(tmp_path_factory):
    (fmu,) = build_fmus.build([NAME], tmp_path_factory.mktemp("baked"))
    return fmu


def test_paper_set_is_the_start_values(controller):
    starts = start_values(controller)
    assert len(PAPER_SET) >= 30  # the identified friction model, the rules, the designed gains
    for name, value in PAPER_SET.items():
        assert starts[name] == value, name  # exact: no 16-digit rounding
    defaults = build_fmus.start_values_by_name(NAME)  # the core's own defaults
    untouched = [name for name in starts if name not in PAPER_SET and starts[name] != defaults[name]]
    assert untouched == []
    assert starts["mode"] == ControllerParameters().mode


def test_an_instance_holds_the_start_values_before_anything_is_set(controller, tmp_path):
    md = read_model_description(str(controller))
    folder = extract(str(controller), str(tmp_path / "unzipped"))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=NAME, instanceName="baked")
    fmu.instantiate()
    try:
        reals = [v for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"]
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()  # values can be read from initialization mode on (FMI 2.0 state machine)
        held = dict(zip((v.name for v in reals), fmu.getReal([v.valueReference for v in reals])))
        sigma0 = next(v.valueReference for v in reals if v.name == "sigma0")
        fmu.setReal([sigma0], [5.0])
        fmu.exitInitializationMode()  # the baked set passes the controller's validate()
        fmu.reset()  # back to the start values, not to the core's defaults
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        assert fmu.getReal([sigma0]) == [PAPER_SET["sigma0"]]
        fmu.exitInitializationMode()
        fmu.terminate()
    finally:
        fmu.freeInstance()
    for name, value in PAPER_SET.items():
        if name in held:
            assert held[name] == value, name
    assert held["sigma0"] != ControllerParameters().sigma0  # the identified value, not the default


def test_other_fmus_keep_their_cores_defaults(tmp_path):
    (fmu,) = build_fmus.build(["ReferenceTrajectory"], tmp_path)
    assert start_values(fmu) == {k: v for k, v in build_fmus.start_values_by_name("ReferenceTrajectory").items()
                                 if k in start_values(fmu)}
    with zipfile.ZipFile(fmu) as archive:
        assert "resources/start_values.json" not in archive.namelist()


def other_set(tmp_path, **changes):
    """A copy of the paper's parameter file with ``changes`` in its [controller] table."""
    text = build_fmus.DEFAULT_PARAMETER_FILE.read_text(encoding="utf-8")
    for key, value in changes.items():
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        if n == 0:
            text = text.replace("[controller]\n", f"[controller]\n{key} = {value}\n", 1)
    path = tmp_path / "my_rig.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_build_params_bakes_another_set_and_names_it_on_the_page(tmp_path):
    params = other_set(tmp_path, K=0.2, sigma0=1200.5)
    result = subprocess.run([sys.executable, "-m", "servo_cosim.scenarios.cli.main", "build", NAME, "--fmu-dir", str(tmp_path / "out"),
                             "--params", str(params)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr
    fmu = tmp_path / "out" / f"{NAME}.fmu"
    starts = start_values(fmu)
    assert starts["K"] == 0.2 and starts["sigma0"] == 1200.5
    assert starts["rule_gain[1]"] == PAPER_SET["rule_gain[1]"]
    with zipfile.ZipFile(fmu) as archive:
        page = archive.read("documentation/index.html").decode("utf-8")
    assert '<code id="parameter-file">my_rig.toml</code>' in page
    assert hashlib.sha256(params.read_bytes()).hexdigest() in page
    assert str(tmp_path) not in page  # the file's name, not where it was on the build machine


@pytest.mark.parametrize("changes, message", [
    ({"no_such_gain": 1.0}, "[controller] no_such_gain is not a parameter of FuzzyFrictionController"),
    ({"sigma0": -5.0}, "sigma0 = -5.0 is invalid; allowed: > 0"),
    ({"n_rules": 2.5}, "n_rules = 2.5: FuzzyFrictionController.n_rules is an Integer"),
])
def test_a_bad_parameter_file_is_refused_with_its_name(tmp_path, changes, message):
    params = other_set(tmp_path, **changes)
    result = subprocess.run([sys.executable, "-m", "servo_cosim.scenarios.cli.main", "build", NAME, "--fmu-dir", str(tmp_path / "out"),
                             "--params", str(params)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert result.returncode != 0
    assert str(params) in result.stderr and message in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "out" / f"{NAME}.fmu").exists()


def bare_controller_scenario(tmp_path, stop):
    """paper.toml with nothing set on the controller (no parameters_file, no parameters): only the run's mode."""
    text = (ROOT / "scenarios" / "bundled" / "paper.toml").read_text(encoding="utf-8")
    text, n_file = re.subn(r'(?m)^parameters_file = "bundled:parameters/identified_default.toml"\n', "", text)
    text, n_parameters = re.subn(r"(?m)^parameters = \{ J = .*\}\n", "", text)
    assert n_file == 1 and n_parameters == 1
    path = tmp_path / "bare_controller.toml"
    path.write_text(text, encoding="utf-8")
    scenario = load(path, stop=stop)
    assert scenario.components["controller"].parameters == {}
    return scenario


@pytest.mark.slow
def test_a_bare_controller_gives_the_paper_runs_rms(tmp_path):
    """The paper's fuzzy_observer RMS error with the FMUs' start values alone (10 s of the experiment)."""
    rms = {}
    for label, scenario in (("paper", load("paper", stop=10.0)), ("bare", bare_controller_scenario(tmp_path, 10.0))):
        system = load_system(scenario)
        with Unpacked(system) as unpacked:
            result = simulate(system, "fuzzy_observer", unpacked.dirs)
        assert result.status == "ok", result.message
        rms[label] = run_metrics(result.signals, system.scenario.metrics)["rms_error"]
    assert rms["bare"] == pytest.approx(rms["paper"], rel=0.01)
