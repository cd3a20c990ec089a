"""SSP export: schema validity, package contents, the CLI, and the paper system run in libcosim.

The libcosim cross-check runs the exported paper package in libcosim (an
independent C++ master, fixed-step Jacobi) in a separate process
(``tests/libcosim_host.py``) and compares ``plant.q`` with the servo-cosim
master's Jacobi run of the same run at every communication point.
"""
import io
import json
import os
from pathlib import Path
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
import zipfile

import fmpy
import numpy as np
import pytest

from servo_cosim.scenarios import BUNDLED_DIR
from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.language.scenario import VariableRef, load
from servo_cosim.scenarios.output.results import read_csv
from servo_cosim.scenarios.output.ssp import NAMESPACES, OSP_ANNOTATION_TYPE, SSD_NAME, caveats, export_ssp

SCHEMAS = Path(fmpy.__file__).resolve().parent / "ssp" / "schema"
HOST = Path(__file__).resolve().parent / "libcosim_host.py"
NS = NAMESPACES


def q(prefix, name):
    return f"{{{NS[prefix]}}}{name}"


@pytest.fixture(scope="module")
def paper_system():
    """The paper scenario (100 s, Gauss-Seidel as written) bound to the servo-cosim FMUs."""
    return load_system(load("paper"))


@pytest.fixture(scope="module")
def paper_ssp(paper_system, tmp_path_factory):
    """The paper scenario's principal run (fuzzy_observer) exported to a .ssp file."""
    return export_ssp(paper_system, tmp_path_factory.mktemp("ssp") / "paper.ssp")


def members(package):
    with zipfile.ZipFile(package) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def parameter_values(ssv_bytes):
    """``[(name, FMI type, value)]`` of an .ssv file, values converted from their text."""
    convert = {"Real": float, "Integer": int, "Boolean": lambda text: text == "true", "String": str}
    out = []
    for parameter in ET.fromstring(ssv_bytes).find(q("ssv", "Parameters")):
        (typed,) = list(parameter)
        kind = typed.tag.split("}")[1]
        out.append((parameter.get("name"), kind, convert[kind](typed.get("value"))))
    return out


# -- (a) the SSP 1.0 schemas ----------------------------------------------------------------------

def test_ssd_and_ssv_files_validate_against_the_ssp_1_0_schemas(paper_ssp):
    from lxml import etree

    ssd_schema = etree.XMLSchema(etree.parse(str(SCHEMAS / "SystemStructureDescription.xsd")))
    ssv_schema = etree.XMLSchema(etree.parse(str(SCHEMAS / "SystemStructureParameterValues.xsd")))
    files = members(paper_ssp)
    ssd = etree.fromstring(files[SSD_NAME])
    assert ssd_schema.validate(ssd), ssd_schema.error_log
    ssv_names = [name for name in files if name.endswith(".ssv")]
    assert len(ssv_names) == 3
    for name in ssv_names:
        assert ssv_schema.validate(etree.fromstring(files[name])), (name, ssv_schema.error_log)
    # the schemas do reject a broken file: a connector kind SSP does not know, a Real that is not a number
    broken = files[SSD_NAME].replace(b'kind="output"', b'kind="sideways"', 1)
    assert not ssd_schema.validate(etree.fromstring(broken))
    broken = files["resources/plant.ssv"].replace(b'value="3e-05"', b'value="fast"')
    assert not ssv_schema.validate(etree.fromstring(broken))


# -- (b) what the package holds -------------------------------------------------------------------

def test_package_holds_each_fmu_byte_for_byte_where_the_ssd_points(paper_system, paper_ssp):
    files = members(paper_ssp)
    ssd = ET.fromstring(files[SSD_NAME])
    components = ssd.find(q("ssd", "System")).find(q("ssd", "Elements")).findall(q("ssd", "Component"))
    assert [c.get("name") for c in components] == ["controller", "plant", "reference"]
    for component in components:
        fmu_path = paper_system.components[component.get("name")].fmu_path
        assert component.get("source") == f"resources/{fmu_path.name}"
        assert files[component.get("source")] == fmu_path.read_bytes()
        (binding,) = component.find(q("ssd", "ParameterBindings"))
        assert binding.get("source") in files
    assert sorted(files) == sorted([SSD_NAME] + [f"resources/{n}.ssv" for n in ("controller", "plant", "reference")]
                                   + [f"resources/{n}.fmu" for n in ("FuzzyFrictionController", "FrictionJoint",
                                                                      "ReferenceTrajectory")])


@pytest.mark.parametrize("run", ["fuzzy_observer", "pd_only"])
def test_parameter_sets_hold_exactly_the_values_the_master_sets(paper_system, tmp_path, run):
    package = paper_ssp_of(paper_system, tmp_path, run)
    files = members(package)
    for component in ("controller", "plant", "reference"):
        written = parameter_values(files[f"resources/{component}.ssv"])
        expected = [(variable.name, variable.type, value) for variable, value in paper_system.values[run][component]]
        assert written == expected  # names, types and values, bit for bit, in the master's order
        assert ET.fromstring(files[f"resources/{component}.ssv"]).get("name") == run
    controller = {name: value for name, _, value in parameter_values(files["resources/controller.ssv"])}
    plant = {name: value for name, _, value in parameter_values(files["resources/plant.ssv"])}
    # the run override, the scenario's parameters, and the values of its parameters_file
    assert controller["mode"] == {"fuzzy_observer": 3, "pd_only": 1}[run]
    assert controller["K"] == 0.1 and controller["z_hat0"] == 0.0 and plant == {"friction_model": 3, "z0": 3e-5}
    designed = tomllib.loads((BUNDLED_DIR / "parameters" / "identified_default.toml").read_text())["controller"]
    assert controller["sigma0"] == designed["sigma0"]
    assert [controller[f"rule_gain[{i + 1}]"] for i in range(7)] == designed["rule_gain"]


def paper_ssp_of(system, folder, run):
    return export_ssp(system, folder / f"paper_{run}.ssp", run)


def test_ssd_connections_connectors_units_and_fixed_step(paper_system, paper_ssp):
    ssd = ET.fromstring(members(paper_ssp)[SSD_NAME])
    system = ssd.find(q("ssd", "System"))
    connections = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
                   for c in system.find(q("ssd", "Connections"))]
    assert connections == [(c.source.component, c.source.variable, c.target.component, c.target.variable)
                           for c in paper_system.scenario.connections]
    connectors = {(component.get("name"), connector.get("name")): connector
                  for component in system.find(q("ssd", "Elements"))
                  for connector in component.find(q("ssd", "Connectors"))}
    for element, name, kind in [(s, c, "output") for s, c, _, _ in connections] + \
                               [(e, c, "input") for _, _, e, c in connections]:
        assert connectors[(element, name)].get("kind") == kind
    assert connectors[("controller", "mode")].get("kind") == "parameter"
    assert connectors[("controller", "mode")].find(q("ssc", "Integer")) is not None
    assert connectors[("plant", "q")].find(q("ssc", "Real")).get("unit") == "rad"
    assert connectors[("controller", "tau")].find(q("ssc", "Real")).get("unit") == "N.m"
    units = {u.get("name"): u.find(q("ssc", "BaseUnit")).attrib for u in ssd.find(q("ssd", "Units"))}
    assert units["rad"] == {"rad": "1"} and units["N.m"] == {"kg": "1", "m": "2", "s": "-2"}
    experiment = ssd.find(q("ssd", "DefaultExperiment"))
    assert (float(experiment.get("startTime")), float(experiment.get("stopTime"))) == (0.0, 100.0)
    (annotation,) = experiment.find(q("ssd", "Annotations"))
    assert annotation.get("type") == OSP_ANNOTATION_TYPE == "com.opensimulationplatform"
    algorithm = annotation.find(q("osp", "Algorithm")).find(q("osp", "FixedStepAlgorithm"))
    assert NS["osp"] == "http://opensimulationplatform.com/SSP/OSPAnnotations"
    assert float(algorithm.get("baseStepSize")) == 0.001
    # libcosim reads element names by prefix: the prefixes themselves are part of the format
    text = members(paper_ssp)[SSD_NAME].decode()
    for tag in ("<ssd:System ", "<ssd:Component ", "<ssc:Real ", "<ssc:Annotation ", "<osp:FixedStepAlgorithm "):
        assert tag in text


def test_caveats_name_gauss_seidel_ordering_and_each_delay(toy_scenario, tmp_path):
    gauss_seidel = load_system(load(toy_scenario(delay=1)))
    notes = caveats(gauss_seidel)
    assert len(notes) == 2
    assert "gauss-seidel" in notes[0] and "--ordering jacobi" in notes[0]
    assert "connections[3] (controller.u -> plant.u) has delay = 1" in notes[1]
    files = members(export_ssp(gauss_seidel, tmp_path / "toy.ssp"))
    ssd = ET.fromstring(files[SSD_NAME])
    delayed = ssd.find(q("ssd", "System")).find(q("ssd", "Connections"))[2]
    assert delayed.get("endConnector") == "u" and "delay = 1" in delayed.get("description")
    # the toy clock gets no value in any run: no parameter set, no binding
    assert sorted(n for n in files if n.endswith(".ssv")) == ["resources/controller.ssv", "resources/plant.ssv"]
    clock = ssd.find(q("ssd", "System")).find(q("ssd", "Elements"))[2]
    assert clock.get("name") == "clock" and clock.find(q("ssd", "ParameterBindings")) is None
    assert caveats(load_system(load(toy_scenario(ordering="jacobi")))) == []


# -- the command line -----------------------------------------------------------------------------

def test_cli_writes_the_package_and_says_what_libcosim_will_run(paper_ssp, tmp_path, capsys):
    out = tmp_path / "out" / "paper.ssp"
    assert main(["export-ssp", "paper", "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert f"wrote {out}: scenario paper, run fuzzy_observer, 3 components, 6 connections" in stdout
    assert "note: 'paper' steps gauss-seidel" in stdout and "--ordering jacobi" in stdout
    assert members(out) == members(paper_ssp)  # the same bytes as the API writes
    assert os.listdir(out.parent) == ["paper.ssp"]  # no temporary file left behind


@pytest.mark.parametrize("argv, message", [
    (["--run", "fuzzy_observr"], "--run: no run named 'fuzzy_observr' (did you mean 'fuzzy_observer'?); "
                                 "runs: pd_only, fuzzy_model, fuzzy_observer, static_feedforward, lugre_observer"),
    (["--out", "OUT.zip"], "--out: 'OUT.zip' must name a .ssp file"),
])
def test_cli_user_errors_exit_2_with_one_line_and_leave_the_old_file(tmp_path, capsys, argv, message):
    out = tmp_path / "paper.ssp"
    out.write_bytes(b"the previous package")
    argv = ["export-ssp", "paper", "--out", str(out)] + argv
    argv = [str(tmp_path / a) if a == "OUT.zip" else a for a in argv]
    assert main(argv) == 2
    stderr = capsys.readouterr().err
    assert stderr.count("\n") == 1 and message.replace("OUT.zip", str(tmp_path / "OUT.zip")) in stderr
    assert "Traceback" not in stderr
    assert out.read_bytes() == b"the previous package" and sorted(os.listdir(tmp_path)) == ["paper.ssp"]


# -- (c) the paper system in libcosim -------------------------------------------------------------

@pytest.fixture(scope="module")
def paper_native_ssp(tmp_path_factory):
    """``servo-cosim export-ssp paper --native``: the principal run with the native FMUs (C, no Python)."""
    out = tmp_path_factory.mktemp("ssp") / "paper_native.ssp"
    assert main(["export-ssp", "paper", "--native", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_paper_package_in_libcosim_equals_the_jacobi_master(request, tmp_path, native):
    """libcosim and servo-cosim's Jacobi master agree on plant.q bit for bit at all 5001 points of 5 s.

    So they do with the native FMUs (``export-ssp paper --native``, each
    master running the native FMUs): the package holds them, and libcosim
    loads their linux64 binaries with no Python in them.

    Initialization differs in form, not in effect: libcosim sets the
    parameters before fmi2EnterInitializationMode and passes outputs to
    inputs during initialization, servo-cosim sets them in initialization
    mode and passes nothing until it has left it; the slaves read only their
    parameters when initialization ends, and both masters set every connected
    input from the initialized outputs before the first doStep. The time base
    does differ: libcosim counts integer nanoseconds and gives doStep
    t_k+1 - t_k, which is not 0.001 s in the last bit at most steps. The paper
    loop amplifies that round-off to about 1.5e-6 rad at the slow velocity
    reversal near t = 3.5 s, so the master runs with clock = "nanoseconds",
    libcosim's time base (docs/timing.md#clocks).
    """
    pytest.importorskip("libcosimpy", reason="libcosimpy (the libcosim cross-check) is not installed: "
                                             "pip install -e \".[test]\" on linux x86_64 or win64")
    paper_ssp = request.getfixturevalue("paper_native_ssp" if native else "paper_ssp")
    fmus = {name: data for name, data in members(paper_ssp).items() if name.endswith(".fmu")}
    assert len(fmus) == 3
    for data in fmus.values():  # the native builds, and only they, need no execution tool
        with zipfile.ZipFile(io.BytesIO(data)) as fmu:
            assert fmu.read("modelDescription.xml").count(b'needsExecutionTool="false"') == native
    n_steps = 5000  # 5 s at the package's 1 ms step
    out = tmp_path / "libcosim.json"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # the FMUs bring their own code
    host = subprocess.run([sys.executable, str(HOST), str(paper_ssp), str(n_steps), str(out),
                           "plant.q", "controller.tau"], capture_output=True, text=True, env=env, timeout=300)
    assert host.returncode == 0, host.stdout + host.stderr  # a crash at teardown shows here (e.g. -11)
    log = host.stdout + host.stderr
    assert "[warning]" not in log and "[error]" not in log, log  # every parameter of the package was set
    libcosim = json.loads(out.read_text())

    scenario = load("paper", stop=n_steps * 0.001, ordering="jacobi", clock="nanoseconds", native=native)
    scenario.record, scenario.decimation = [VariableRef("controller", "tau")], 1
    system = load_system(scenario)
    assert scenario.metrics.position == VariableRef("plant", "q")  # signals["position"] is plant.q
    ours = simulate(system, "fuzzy_observer")  # the scenario's clock, as `run --clock nanoseconds` sets it
    assert ours.status == "ok", ours.message

    # the same time grid: steps 0..5000, t_k = k ms exactly, on both sides
    assert libcosim["step"] == list(range(n_steps + 1))
    assert libcosim["time_ns"] == [k * 1_000_000 for k in range(n_steps + 1)]
    np.testing.assert_array_equal(ours.signals["time"], np.array(libcosim["time_ns"]) / 1e9)
    q_libcosim, q_ours = np.array(libcosim["values"]["plant.q"]), ours.signals["position"]
    assert len(q_libcosim) == len(q_ours) == 5001
    assert np.ptp(q_ours) > 0.1  # the joint moves: eq. 13 over 5 s
    # bit for bit (1e-9 rad would do; the same time base gives exactly the same numbers)
    np.testing.assert_array_equal(q_libcosim, q_ours)
    tau_libcosim, tau_ours = np.array(libcosim["values"]["controller.tau"]), ours.data[:, 1]
    np.testing.assert_array_equal(tau_libcosim, tau_ours)

    # the same from the files: the CSV of `servo-cosim run paper --ordering jacobi --clock nanoseconds`
    # holds every digit, so its rows (every 10th step) are libcosim's values bit for bit
    out = tmp_path / "run"
    assert main(["run", "paper", "--runs", "fuzzy_observer", "--stop-time", str(n_steps * 0.001), "--ordering",
                 "jacobi", "--clock", "nanoseconds", "--out", str(out), "--no-plots"]) == 0
    columns, rows = read_csv(out / "fuzzy_observer.csv")
    every = load("paper").decimation  # the CSV keeps every 10th communication point
    np.testing.assert_array_equal(rows[:, 0], np.array(libcosim["time_ns"][::every]) / 1e9)
    np.testing.assert_array_equal(rows[:, columns.index("plant.q")], q_libcosim[::every])
    np.testing.assert_array_equal(rows[:, columns.index("controller.tau")], tau_libcosim[::every])
