"""The native FMUs' build (``build_fmus.build_native``, ``servo-cosim build --native``) and how scenarios name them.

The model description must be the pythonfmu FMU's (same variables, value references,
units, ranges, start values; derived by the same code), with its own GUID, no execution
tool and nothing of pythonfmu; the binaries need no Python; a missing compiler stops the
build with the fix named, never a half build.
"""
import dataclasses
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmpy.validation import validate_fmu

from servo_cosim import build_fmus
from servo_cosim.fmu_src import FMUS, default_fmu_dir
from servo_cosim.fmu_src.native_fmus import toolchains
from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.engine.fmus import locate
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import load

WITH_CORE = [name for name in FMUS if build_fmus.has_native_core(name)]
needs_a_core = pytest.mark.skipif(not WITH_CORE, reason="no native C core yet (fmu_src/native_fmus/<model>/*.c)")


def _variables(root):
    """Every ScalarVariable as (its attributes, its type element's tag and attributes)."""
    return [(dict(v.attrib), v[0].tag, dict(v[0].attrib)) for v in root.iter("ScalarVariable")]


@pytest.mark.parametrize("name", list(FMUS))
def test_the_model_description_is_the_pythonfmu_fmus_but_for_guid_and_execution_tool(name, extracted_fmus):
    python = ElementTree.parse(Path(extracted_fmus[name][1]) / "modelDescription.xml").getroot()
    native = ElementTree.fromstring(build_fmus.native_model_description(
        name, build_fmus.start_values(name), "{native-guid}", toolchains.PLATFORMS))
    assert _variables(native) == _variables(python)
    for tag in ("UnitDefinitions", "DefaultExperiment", "ModelStructure", "LogCategories"):
        assert ElementTree.tostring(native.find(tag)) == ElementTree.tostring(python.find(tag)), tag
    python_options, native_options = dict(python.find("CoSimulation").attrib), dict(native.find("CoSimulation").attrib)
    assert python_options.pop("needsExecutionTool") == "true" and native_options.pop("needsExecutionTool") == "false"
    assert native_options == python_options
    assert native.get("guid") == "{native-guid}" != python.get("guid")
    text = ElementTree.tostring(native, encoding="unicode")
    assert "pythonfmu" not in text.lower()
    files = [f.get("name") for f in native.find("CoSimulation").find("SourceFiles")]
    assert "fmi2_native.c" in files and f"{name}_glue.c" in files


def test_a_parameter_file_sets_the_native_controllers_start_values(tmp_path):
    params = tmp_path / "tuned.toml"
    params.write_text("[controller]\nK = 0.2\nlambda = 30.0\n")
    root = ElementTree.fromstring(build_fmus.native_model_description(
        "FuzzyFrictionController", build_fmus.start_values("FuzzyFrictionController", params), "{g}", ["linux64"]))
    starts = {v.get("name"): v[0].get("start") for v in root.iter("ScalarVariable")}
    assert starts["K"] == "0.2" and starts["lambda"] == "30.0"
    header = build_fmus.native_header("FuzzyFrictionController", params)
    assert ".K = 0.2," in header and ".lambda = 30.0," in header


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The native FMUs that have a C core, built for every platform whose compiler is here."""
    if not WITH_CORE:
        pytest.skip("no native C core yet")
    platforms = [p for p, t in toolchains.TOOLCHAINS.items() if _has(t)]
    return build_fmus.build_native(WITH_CORE, tmp_path_factory.mktemp("native"), platforms=platforms), platforms


def _has(toolchain):
    try:
        toolchain.command()
        return True
    except toolchains.NativeToolchainError:
        return False


@needs_a_core
def test_the_native_fmus_validate_and_need_no_python(built, tmp_path):
    paths, platforms = built
    for path in paths:
        assert validate_fmu(str(path)) == [], path
        if shutil.which("fmutool"):  # fmu-manipulation-toolbox's conformity and semantic checks
            checked = subprocess.run(["fmutool", "-input", str(path), "-check"], capture_output=True, text=True)
            assert "No semantic error" in checked.stdout + checked.stderr, checked.stdout + checked.stderr
            assert "compliant with FMI-2.0" in checked.stdout + checked.stderr
        with zipfile.ZipFile(path) as archive:
            archive.extractall(tmp_path / path.stem)
            names = archive.namelist()
        folder = tmp_path / path.stem
        assert sorted(n.split("/")[1] for n in names if n.startswith("binaries/")) == sorted(platforms)
        needed = subprocess.run(["readelf", "-d", str(folder / f"binaries/linux64/{path.stem}.so")],
                                capture_output=True, text=True, check=True).stdout
        libraries = [line.split("[")[1].rstrip("]") for line in needed.splitlines() if "(NEEDED)" in line]
        assert libraries and not [lib for lib in libraries if "python" in lib], libraries
        if "win64" in platforms:
            table = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(folder / f"binaries/win64/{path.stem}.dll")],
                                   capture_output=True, text=True, check=True).stdout
            assert sorted(l.split(":")[1].strip() for l in table.splitlines() if "DLL Name" in l) == \
                ["KERNEL32.dll", "msvcrt.dll"]
        page = (folder / "documentation" / "index.html").read_text()
        assert 'id="no-python"' in page and "pythonfmu" not in page
        assert (folder / "sources" / f"{path.stem}_variables.h").is_file()


def test_a_missing_compiler_stops_the_build_with_the_fix(tmp_path, monkeypatch):
    absent = dataclasses.replace(toolchains.TOOLCHAINS["win64"], compiler="no-such-mingw-gcc")
    monkeypatch.setitem(toolchains.TOOLCHAINS, "win64", absent)
    names = WITH_CORE or ["FuzzyFrictionController"]
    with pytest.raises(toolchains.NativeToolchainError, match=r"apt-get install gcc-mingw-w64-x86-64.*--platform "
                                                                r"linux64"):
        build_fmus.build_native(names, tmp_path / "native")
    assert not list((tmp_path / "native").glob("*.fmu")) if (tmp_path / "native").exists() else True


def test_the_command_line_reports_a_missing_compiler_in_one_line(tmp_path, monkeypatch, capsys):
    absent = dataclasses.replace(toolchains.TOOLCHAINS["win64"], compiler="no-such-mingw-gcc")
    monkeypatch.setitem(toolchains.TOOLCHAINS, "win64", absent)
    monkeypatch.chdir(tmp_path)
    if not WITH_CORE:
        pytest.skip("no native C core yet")
    assert main(["build", "--native"]) == 1
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "no-such-mingw-gcc is not installed" in error[0]


@needs_a_core
def test_a_run_builds_what_this_machine_can_and_says_what_it_left_out(tmp_path, monkeypatch):
    """On a machine without MinGW, `run --native` builds the linux64 binaries (`build --native` would refuse)."""
    absent = dataclasses.replace(toolchains.TOOLCHAINS["win64"], compiler="no-such-mingw-gcc")
    monkeypatch.setitem(toolchains.TOOLCHAINS, "win64", absent)
    monkeypatch.chdir(tmp_path)  # dist/ here: built on demand (a folder --fmu-dir names never is)
    said = []
    paths = locate(load("step", native=True), echo=said.append)
    native = [Path(p) for p in paths.values() if Path(p).parent.name == "native"]
    assert native and all(p.is_file() for p in native)
    with zipfile.ZipFile(native[0]) as archive:
        assert [n for n in archive.namelist() if n.startswith("binaries/")] == [f"binaries/linux64/{native[0].stem}.so"]
    assert any("without a win64 binary: no-such-mingw-gcc is not installed" in line for line in said), said


def test_platform_without_native_is_a_usage_error(capsys):
    assert main(["build", "--platform", "linux64"]) == 2
    assert "add --native" in capsys.readouterr().err


@needs_a_core
def test_a_linux64_only_build_when_asked(tmp_path):
    name = WITH_CORE[0]
    [path] = build_fmus.build_native([name], tmp_path, platforms=["linux64"])
    with zipfile.ZipFile(path) as archive:
        assert [n for n in archive.namelist() if n.startswith("binaries/")] == [f"binaries/linux64/{name}.so"]


@needs_a_core
def test_an_unknown_platform_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown platform darwin64; choose from linux64, win64"):
        build_fmus.build_native(WITH_CORE, tmp_path, platforms=["darwin64"])


@pytest.mark.skipif(len(WITH_CORE) == len(FMUS), reason="every FMU has its native core")
def test_an_fmu_without_a_core_is_refused(tmp_path):
    without = next(name for name in FMUS if name not in WITH_CORE)
    with pytest.raises(ValueError, match=f"no native C core for {without} yet"):
        build_fmus.build_native([without], tmp_path)


def _scenario(tmp_path, component):
    path = tmp_path / "s.toml"
    path.write_text(f'[experiment]\nstart = 0.0\nstop = 0.01\nstep = 0.001\n\n[components.ref]\n{component}\n')
    return path


def test_a_scenario_names_a_native_fmu_with_native_true(tmp_path):
    scenario = load(_scenario(tmp_path, 'fmu = "ReferenceTrajectory"\nnative = true'))
    assert scenario.components["ref"].native
    assert not load(_scenario(tmp_path, 'fmu = "ReferenceTrajectory"')).components["ref"].native
    assert load(_scenario(tmp_path, 'fmu = "ReferenceTrajectory"'), native=True).components["ref"].native
    (tmp_path / "dist" / "native").mkdir(parents=True)
    with pytest.raises(ScenarioError, match=r"dist/native/ReferenceTrajectory.fmu \(run `servo-cosim build "
                                            r"--native --fmu-dir"):
        locate(scenario, fmu_dir=tmp_path / "dist", build=False)


@pytest.mark.parametrize("component, message", [
    ('fmu = "ReferenceTrajectory"\nnative = 1', "components.ref.native: expected native = true"),
    ('fmu = "other.fmu"\nnative = true', "fmu = 'other.fmu' is not one"),
])
def test_a_wrong_native_key_is_one_clear_error(tmp_path, component, message):
    with pytest.raises(ScenarioError, match=message):
        load(_scenario(tmp_path, component))
