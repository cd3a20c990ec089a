"""The native FMUs in the project's own runs: the same CSV files, byte for byte, as the pythonfmu FMUs.

Every bundled scenario is run with the pythonfmu FMUs and with ``--native`` over its first
half second and the CSV files are compared byte for byte; ``check NAME --native`` passes
against the reference CSVs; the container of native FMUs runs in a plain C host (no
Python anywhere) and under Wine. Skipped until every FMU has its native core.
"""
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import pytest

from servo_cosim import build_fmus
from servo_cosim.fmu_src import FMUS
from servo_cosim.scenarios import bundled_scenarios
from servo_cosim.scenarios.cli.main import main

HOST = Path(__file__).resolve().parent / "c_host" / "loop_host.c"
MISSING = [name for name in FMUS if not build_fmus.has_native_core(name)]
pytestmark = pytest.mark.skipif(bool(MISSING), reason=f"no native C core yet for {', '.join(MISSING)}")
STOP = "0.5"  # [s] of every run compared


@pytest.mark.parametrize("name", bundled_scenarios())
def test_a_native_run_writes_the_same_csv_files_byte_for_byte(name, tmp_path, capsys):
    for how, extra in (("python", []), ("native", ["--native"])):
        assert main(["run", name, "--stop-time", STOP, "--jobs", "1", "--no-plots", "--out", str(tmp_path / how),
                     *extra]) == 0, capsys.readouterr().err
    written = sorted(p.name for p in (tmp_path / "python").glob("*.csv"))
    assert written and written == sorted(p.name for p in (tmp_path / "native").glob("*.csv"))
    for csv in written:
        assert (tmp_path / "native" / csv).read_bytes() == (tmp_path / "python" / csv).read_bytes(), csv


@pytest.mark.parametrize("name", bundled_scenarios())
def test_check_passes_with_the_native_fmus(name, capsys):
    assert main(["check", name, "--native"]) == 0, capsys.readouterr().err
    assert "(native ones in native/)" in capsys.readouterr().out


@pytest.fixture(scope="module")
def container(tmp_path_factory):
    """The paper's fuzzy_observer loop as a container of native FMUs, extracted: (folder, GUID, run CSV)."""
    folder = tmp_path_factory.mktemp("native_container")
    assert main(["export-container", "paper", "--native", "--out", str(folder / "loop.fmu")]) == 0
    assert main(["run", "paper", "--native", "--runs", "fuzzy_observer", "--stop-time", "1", "--jobs", "1",
                 "--no-plots", "--out", str(folder / "run")]) == 0
    with zipfile.ZipFile(folder / "loop.fmu") as archive:
        archive.extractall(folder / "loop")
        text = archive.read("modelDescription.xml").decode()
    guid = text.split('guid="', 1)[1].split('"', 1)[0]
    vr = {name: int(text.split(f'name="{name}" valueReference="', 1)[1].split('"', 1)[0]) for name in ("q", "q_ref")}
    return folder / "loop", guid, vr, folder / "run" / "fuzzy_observer.csv"


def test_the_native_container_holds_no_python(container):
    folder = container[0]
    binaries = [p for p in folder.rglob("*.so")]
    assert len(binaries) == 4  # the container's and its three FMUs'
    assert not list(folder.rglob("*.py")) and not list(folder.rglob("python_version.txt"))
    for binary in binaries:
        needed = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True, check=True).stdout
        assert "python" not in needed.lower(), binary


def _host_rows(folder, guid, vr, command_prefix, directory, env=None, n=1000):
    arguments = [*command_prefix, "0.001", str(n), "1", "loop", directory, guid, "", f"0:{vr['q']},0:{vr['q_ref']}"]
    done = subprocess.run(arguments, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return [[float(x) for x in line.split(",")] for line in done.stdout.splitlines()]


def test_the_native_container_runs_the_loop_in_a_plain_c_host(container, tmp_path):
    folder, guid, vr, csv = container
    host = tmp_path / "loop_host"
    subprocess.run(["gcc", "-O2", "-o", str(host), str(HOST), "-ldl"], check=True)
    rows = _host_rows(folder, guid, vr, [str(host)], str(folder))
    header, *lines = csv.read_text().splitlines()
    columns = header.split(",")
    recorded = {round(float(line.split(",")[0]), 9): line.split(",") for line in lines}
    compared = 0
    for t, q, q_ref in rows:  # the CSV holds every 10th step, each value exactly (as the host prints it)
        if round(t, 9) in recorded:
            line = recorded[round(t, 9)]
            assert float(line[columns.index("plant.q")]) == q, t
            assert float(line[columns.index("reference.q_ref")]) == q_ref, t
            compared += 1
    assert compared == 101


@pytest.mark.skipif(not (shutil.which("x86_64-w64-mingw32-gcc") and shutil.which("wine")),
                    reason="MinGW-w64 or Wine is not installed (apt-get install gcc-mingw-w64-x86-64 wine64 wine)")
def test_the_native_container_runs_under_wine_as_on_linux_up_to_the_c_librarys_last_bits(container, tmp_path):
    folder, guid, vr, _ = container
    linux, windows = tmp_path / "loop_host", tmp_path / "loop_host.exe"
    subprocess.run(["gcc", "-O2", "-o", str(linux), str(HOST), "-ldl"], check=True)
    subprocess.run(["x86_64-w64-mingw32-gcc", "-O2", "-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", "-o",
                    str(windows), str(HOST)], check=True)
    env = dict(os.environ, WINEPREFIX=str(Path(tempfile.gettempdir()) / f"servo-cosim-wine-{os.getuid()}"),
               WINEDEBUG="-all", WINEDLLOVERRIDES="winedbg.exe=d")
    try:
        under_wine = _host_rows(folder, guid, vr, ["wine", str(windows)], "Z:" + str(folder).replace("/", "\\"), env)
    finally:
        subprocess.run(["wineserver", "-k"], env=env, capture_output=True)
    on_linux = _host_rows(folder, guid, vr, [str(linux)], str(folder))
    # Wine's sin, cos, exp ... differ from glibc's in the last bit at some arguments (test_native_win64.py)
    assert max(abs(w[1] - l[1]) for w, l in zip(under_wine, on_linux)) < 1e-7  # q [rad]
    assert max(abs(w[2] - l[2]) for w, l in zip(under_wine, on_linux)) <= 2 ** -52  # q_ref [rad]


def test_the_cross_check_folders_of_the_native_fmus_include_win64(tmp_path, capsys):
    assert main(["export-cross-check", "--native", "--out", str(tmp_path)]) == 0, capsys.readouterr().err
    for model in FMUS:
        [linux] = list(tmp_path.glob(f"fmus/2.0/cs/linux64/servo-cosim/*/{model}"))
        [windows] = list(tmp_path.glob(f"fmus/2.0/cs/win64/servo-cosim/*/{model}"))
        for name in (f"{model}.fmu", f"{model}_ref.csv", f"{model}_ref.opt"):
            assert (windows / name).read_bytes() == (linux / name).read_bytes(), name
        with zipfile.ZipFile(linux / f"{model}.fmu") as archive:
            assert archive.read("modelDescription.xml").count(b'needsExecutionTool="false"') == 1
        readme = (windows / "ReadMe.md").read_text()
        assert "Nothing but the platform's C runtime" in readme and "computed with the FMU's linux64 binary" in readme
        assert "CPython" not in (linux / "ReadMe.md").read_text()


def test_random_calls_to_the_native_fmus_never_crash_nor_end_fatal():
    import fmi_fuzz

    dest = build_fmus.native_fmu_dir()
    stale = [name for name in FMUS if build_fmus.is_native_stale(name, dest)]
    if stale:
        build_fmus.build_native(stale, dest)
    tally = fmi_fuzz.fuzz(600, seed=25, batch=300, dist=dest, report=lambda line: None)
    assert tally.cases == 600 and tally.calls > 6000
    assert tally.signals == [] and tally.fatal == [] and tally.silent_errors == []
    assert tally.statuses.get("OK", 0) > 1500  # the cases reach the stepping states, not only refusals


MISTAKES = {  # FMU -> (parameters that exitInitializationMode refuses, a step size doStep refuses, a parameter)
    "FrictionJoint": ({"J": -1.0}, 0.0, "sigma0"),
    "FuzzyFrictionController": ({"lambda": 0.0}, -1e-3, "K"),
    "ReferenceTrajectory": ({"frequency": -0.1}, float("nan"), "amplitude"),
}


def _answers(fmus, name):
    """The outcomes and messages (instance name taken out) of the same mistakes made to FMU ``name``."""
    from fmi_driver import Driver

    md, folder = fmus[name]
    bad_parameters, bad_step, parameter = MISTAKES[name]
    answers = []

    def record(driver, outcome_messages):
        outcome, messages = outcome_messages[:2]
        answers.append((outcome, [m.replace(f"'{driver.instance_name}'", "'NAME'") for m in messages]))

    driver = Driver(md, folder, "mistakes")
    try:
        record(driver, driver.start(bad_parameters))
        driver.ok("reset")
        record(driver, driver.start({}))
        record(driver, driver.call("doStep", 0.0, bad_step))
        driver.ok("reset")
        driver.start({})
        record(driver, driver.call(*driver.setter(parameter, 1.0)))
        driver.ok("reset")
        driver.start({})
        record(driver, driver.call("getReal", [10_000]))
        record(driver, driver.call("doStep", 0.0, 1e-3))  # in the error state
    finally:
        driver.slave.freeInstance()
    return answers


@pytest.mark.parametrize("name", list(FMUS))
def test_the_native_fmus_answer_mistakes_with_the_python_fmus_messages(name, extracted_fmus, native_extracted):
    python, native = _answers(extracted_fmus, name), _answers(native_extracted, name)
    assert [outcome for outcome, _ in python] == ["error", "ok", "error", "error", "error", "error"]
    assert native == python


