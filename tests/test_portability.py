"""FMUs that run on another machine: no build path inside, any supported CPython, one platform.

* Every file of every FMU is free of the build machine's paths.
* The Python code in ``resources/`` needs no newer CPython than the FMUs claim
  (``vermin``), and runs under each CPython of ``native_layer.TESTED_PYTHONS``
  found in the pyenv versions folder: a plain C host (``tests/c_host/host.c``)
  runs each FMU with the build interpreter's prefix hidden (a private mount
  namespace with a tmpfs over it; needs root and ``unshare``), without
  LD_PRELOAD or PYTHONHOME, and gives fmpy's numbers (in this interpreter) to
  1e-12. Each lookup route of ``fmu_src/native/python_runtime.c`` is taken
  once; a host with no CPython at all gets NULL from fmi2Instantiate and one
  message.
* fmpy in a virtual environment of another CPython minor version runs the
  paper's experiment for 5 s and gives the same numbers (slow: it installs the
  project into that environment once per machine).
"""
import os
import platform
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

import pytest

if not (sys.platform.startswith("linux") and platform.machine() == "x86_64"):
    pytest.skip("the FMUs are built for linux64 only", allow_module_level=True)
if shutil.which("gcc") is None:
    pytest.skip("gcc not found on the PATH: the native layer and the C host cannot be compiled",
                allow_module_level=True)

from fmpy import extract, read_model_description  # noqa: E402

from servo_cosim import build_fmus  # noqa: E402
from servo_cosim.fmu_src import native_layer  # noqa: E402
from test_native_layer import run_fmpy  # noqa: E402  (the C host's call sequence through fmpy)

ROOT = Path(__file__).resolve().parents[1]
HOST_SOURCE = Path(__file__).resolve().parent / "c_host" / "host.c"
BUILD_PREFIX = Path(sys.base_prefix).resolve()  # the build interpreter's installation
N_STEPS = 200
STEP = 1e-3


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """{name: (model description, .fmu, extracted folder)}, freshly built."""
    dest = tmp_path_factory.mktemp("portable_fmus")
    out = {}
    for path in build_fmus.build(dest=dest):
        out[path.stem] = (read_model_description(str(path)), path,
                          Path(extract(str(path), str(tmp_path_factory.mktemp(path.stem)))))
    return out


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("c_host") / "host"
    result = subprocess.run(["gcc", "-O2", "-o", str(exe), str(HOST_SOURCE), "-ldl"], capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stderr
    return exe


# -- no build path -------------------------------------------------------------------------------
def build_paths():
    """Absolute paths of this build that must not appear in an FMU."""
    paths = {str(ROOT), str(BUILD_PREFIX), sys.prefix, sys.exec_prefix, sys.base_prefix,
             os.path.dirname(sys.executable), str(Path.home()) + "/", tempfile.gettempdir() + "/"}
    return sorted(p for p in paths if p not in ("/", ""))


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_no_file_of_the_fmu_holds_a_build_path(fmus, name):
    _, fmu, _ = fmus[name]
    found = []
    with zipfile.ZipFile(fmu) as archive:
        for member in archive.namelist():
            data = archive.read(member)
            found += [(member, p) for p in build_paths() if os.fsencode(p) in data]
    assert found == []


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_only_the_linux64_layer_is_shipped(fmus, name):
    _, fmu, _ = fmus[name]
    with zipfile.ZipFile(fmu) as archive:
        platforms = {m.split("/")[1] for m in archive.namelist() if m.startswith("binaries/")}
    assert platforms == {"linux64"}


def test_vermin_finds_nothing_newer_than_claimed(fmus):
    pytest.importorskip("vermin", reason="vermin is in the test extras: pip install -e '.[test]'")
    target = "{}.{}-".format(*native_layer.MIN_PYTHON)
    for name, (_, _, folder) in fmus.items():
        result = subprocess.run([sys.executable, "-c", "import sys, vermin; sys.exit(vermin.main())", "--no-tips", "--violations", f"-t={target}",
                                 "--eval-annotations", "--feature", "union-types", str(folder / "resources")],
                                capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, f"{name}:\n{result.stdout}{result.stderr}"
        assert "Analyzing" in result.stdout  # it read the files


# -- a C host under each CPython ------------------------------------------------------------------
def pyenv_versions():
    """The pyenv versions folder (PYENV_ROOT or ~/.pyenv), or None."""
    root = os.environ.get("PYENV_ROOT") or str(Path.home() / ".pyenv")
    folder = Path(root) / "versions"
    return folder if folder.is_dir() else None


def pyenv_python(minor_version):
    """(prefix, interpreter, libpython) of the newest pyenv CPython ``3.N`` with a shared library, or None."""
    folder = pyenv_versions()
    if folder is None:
        return None
    found = []
    for prefix in folder.glob(f"{minor_version}.*"):
        if not re.fullmatch(rf"{re.escape(minor_version)}\.\d+", prefix.name):
            continue
        library = prefix / "lib" / f"libpython{minor_version}.so.1.0"
        interpreter = prefix / "bin" / f"python{minor_version}"
        if library.is_file() and interpreter.is_file():
            found.append((int(prefix.name.split(".")[2]), prefix, interpreter, library))
    return max(found)[1:] if found else None


def distribution_libpython(minor_version):
    """The Linux distribution's libpython3.N.so.1.0 from the ldconfig cache (not a pyenv one), or None."""
    try:
        listing = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    except OSError:
        return None
    for line in listing.splitlines():
        if line.strip().startswith(f"libpython{minor_version}.so.1.0 ") and "=>" in line:
            return Path(line.split("=>")[1].strip())
    return None


def can_hide_folders():
    return (os.geteuid() == 0 and shutil.which("unshare") is not None
            and subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode == 0)


def run_hidden(host, folder, md, inputs, outputs, env, hide=(), blank=(), n_steps=N_STEPS):
    """Run the C host in a private mount namespace: tmpfs over ``hide``, /dev/null over ``blank``.

    The environment has no LD_PRELOAD, PYTHONHOME, PYTHONPATH or SERVO_COSIM_PYTHON
    beyond ``env``; LD_DEBUG=files makes the loader name every library it maps.
    Returns (CompletedProcess, rows, names of the libpython files loaded).
    """
    clean = {k: v for k, v in os.environ.items()
             if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH", "LD_LIBRARY_PATH", native_layer.PYTHON_VARIABLE)}
    clean.update(env, LD_DEBUG="files")
    mount = shutil.which("mount")  # absolute: the host's PATH may be empty
    mounts = [f"{mount} -t tmpfs none '{p}'" for p in hide] + [f"{mount} --bind /dev/null '{p}'" for p in blank]
    args = [str(host), str(folder), md.coSimulation.modelIdentifier, md.guid, repr(STEP), str(n_steps),
            ",".join(f"{vr}={value!r}" for vr, value in inputs.items()), ",".join(map(str, outputs))]
    script = " && ".join(mounts + ['exec "$@"'])
    result = subprocess.run([shutil.which("unshare"), "-m", shutil.which("sh"), "-c", script, "sh", *args], capture_output=True, text=True,
                            env=clean, timeout=300)
    lines = result.stdout.strip().splitlines()
    rows = [[float(x) for x in line.split(",")] for line in lines[1:]]
    loaded = set(re.findall(r"file=\S*?(libpython3\.\d+\.so\.1\.0) \[0\];\s+generating link map", result.stderr))
    return result, rows, loaded


def drive(name, md):
    """Constant inputs (by value reference) and the outputs to compare for each FMU."""
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    if name == "FrictionJoint":
        return {by_name["tau"]: 0.12, by_name["tau_load"]: -0.005}, outputs
    if name == "FuzzyFrictionController":
        return {by_name["q_ref"]: 0.3, by_name["qd_ref"]: 0.2, by_name["q"]: 0.1, by_name["qd"]: -0.05}, outputs
    return {}, outputs


@pytest.fixture(scope="module")
def fmpy_rows(fmus):
    out = {}
    for name, (md, _, folder) in fmus.items():
        inputs, outputs = drive(name, md)
        out[name] = run_fmpy(str(folder), md, STEP, N_STEPS, inputs, outputs, instance=f"portability_{name}")
    return out


def route_for(version):
    """How the C host is pointed at CPython ``version``: one lookup route per version.

    Returns (environment, libpython file name expected, folders to hide besides the build prefix,
    files to blank), or a skip reason (str).
    """
    if version == "3.11":  # the distribution's, found through the ldconfig cache with nothing set
        library = distribution_libpython(version)
        if library is None or BUILD_PREFIX in library.resolve().parents:
            return "no distribution libpython3.11.so.1.0 in the ldconfig cache"
        return {}, [], []
    python = pyenv_python(version)
    if python is None:
        return f"no CPython {version} with a shared library under the pyenv versions folder"
    prefix, interpreter, library = python
    if BUILD_PREFIX == prefix.resolve():
        return f"CPython {version} is the build interpreter"
    if version == "3.10":  # older than the distribution's: named by the variable (an interpreter)
        return {native_layer.PYTHON_VARIABLE: str(interpreter)}, [], []
    if version == "3.12":  # the variable names the library itself
        return {native_layer.PYTHON_VARIABLE: str(library)}, [], []
    return {"LD_LIBRARY_PATH": str(library.parent)}, [], []  # newest on the library search path


@pytest.mark.slow
@pytest.mark.parametrize("version", native_layer.TESTED_PYTHONS)
def test_c_host_runs_every_fmu_under_each_cpython(fmus, host, fmpy_rows, version):
    if not can_hide_folders():
        pytest.skip("hiding the build prefix needs root and `unshare -m` (a private mount namespace)")
    route = route_for(version)
    if isinstance(route, str):
        pytest.skip(route)
    env, hide, blank = route
    for name, (md, _, folder) in fmus.items():
        inputs, outputs = drive(name, md)
        result, rows, loaded = run_hidden(host, folder, md, inputs, outputs, env, hide=[BUILD_PREFIX, *hide],
                                          blank=blank)
        assert result.returncode == 0, f"{name}: {result.stderr[-3000:]}"
        assert loaded == {f"libpython{version}.so.1.0"}, name
        assert_rows_close(rows, fmpy_rows[name], name)


def assert_rows_close(rows, reference, label):
    """Every row there and every value within 1e-12 of fmpy's."""
    assert len(rows) == len(reference) == N_STEPS + 1, label
    for k, (row, expected) in enumerate(zip(rows, reference)):
        assert row == pytest.approx(expected, rel=0, abs=1e-12), f"{label} row {k}"


@pytest.mark.slow
def test_c_host_takes_python3_on_the_path(fmus, host, fmpy_rows, tmp_path):
    """The last route: no libpython on the library path, a python3 on PATH names its own."""
    if not can_hide_folders():
        pytest.skip("needs root and `unshare -m`")
    python = pyenv_python("3.12") or pyenv_python("3.13")
    if python is None:
        pytest.skip("no CPython 3.12 or 3.13 with a shared library under the pyenv versions folder")
    prefix, interpreter, library = python
    bin_folder = tmp_path / "bin"
    bin_folder.mkdir()
    (bin_folder / "python3").symlink_to(interpreter)
    system = [p for p in (distribution_libpython(f"3.{m}") for m in range(9, 41)) if p is not None]
    md, _, folder = fmus["ReferenceTrajectory"]
    inputs, outputs = drive("ReferenceTrajectory", md)
    result, rows, loaded = run_hidden(host, folder, md, inputs, outputs,
                                      {"PATH": f"{bin_folder}:/usr/bin:/bin"}, hide=[BUILD_PREFIX], blank=system)
    assert result.returncode == 0, result.stderr[-3000:]
    assert loaded == {library.name}
    assert_rows_close(rows, fmpy_rows["ReferenceTrajectory"], "ReferenceTrajectory")


def test_c_host_without_any_cpython_gets_null_and_one_message(fmus, host, tmp_path):
    if not can_hide_folders():
        pytest.skip("needs root and `unshare -m`")
    system = [p for p in (distribution_libpython(f"3.{m}") for m in range(9, 41)) if p is not None]
    hide = [BUILD_PREFIX] + ([pyenv_versions()] if pyenv_versions() else [])
    empty = tmp_path / "empty_bin"
    empty.mkdir()
    md, _, folder = fmus["FrictionJoint"]
    result, rows, loaded = run_hidden(host, folder, md, {}, [0], {"PATH": str(empty)}, hide=hide, blank=system,
                                      n_steps=1)
    assert result.returncode == 4, result.stderr[-3000:]  # fmi2Instantiate returned NULL
    messages = [line for line in result.stderr.splitlines() if line.startswith("log ")]
    assert len(messages) == 1, messages
    message = messages[0]
    assert message.startswith("log Error [host] logStatusError: FrictionJoint: found no CPython "
                              f"3.{native_layer.MIN_PYTHON[1]} or newer")
    for searched in ("$SERVO_COSIM_PYTHON (not set)", f"down to libpython3.{native_layer.MIN_PYTHON[1]}.so.1.0",
                     "libpython3.so", "python3 on PATH", "LD_LIBRARY_PATH", "--enable-shared"):
        assert searched in message, searched
    assert loaded == set()


# -- fmpy under another CPython minor version ----------------------------------------------------
OTHER_MINOR = "3.13" if sys.version_info[:2] != (3, 13) else "3.12"


def source_path(tmp_path):
    """A folder for ``PYTHONPATH`` where ``servo_cosim`` is this checkout (the root is the package)."""
    folder = tmp_path / "source"
    folder.mkdir(exist_ok=True)
    link = folder / "servo_cosim"
    if not link.exists():
        link.symlink_to(ROOT, target_is_directory=True)
    return folder


@pytest.fixture(scope="module")
def other_venv():
    """A virtual environment of CPython OTHER_MINOR with this project installed (kept between runs)."""
    python = pyenv_python(OTHER_MINOR)
    if python is None:
        pytest.skip(f"no CPython {OTHER_MINOR} under the pyenv versions folder")
    venv = Path(tempfile.gettempdir()) / f"servo-cosim-venv-{OTHER_MINOR}"
    ready = venv / ".servo-cosim-installed"
    exe = venv / "bin" / "python"
    if not ready.exists():
        subprocess.run([str(python[1]), "-m", "venv", "--clear", str(venv)], check=True, timeout=300)
        result = subprocess.run([str(exe), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                                 "fmpy>=0.3.20", "pythonfmu>=0.7,<0.8", "numpy>=1.24"],  # --no-plots: no matplotlib
                                capture_output=True, text=True, timeout=1200)
        if result.returncode != 0:
            pytest.skip(f"cannot install fmpy into a CPython {OTHER_MINOR} environment: "
                        f"{result.stderr.strip().splitlines()[-1:]}")
        ready.touch()
    return exe


@pytest.mark.slow
def test_fmpy_under_another_minor_version_runs_paper_like_this_one(fmus, other_venv, tmp_path):
    fmu_dir = next(iter(fmus.values()))[1].parent
    runs = {}
    for label, python in (("build", sys.executable), ("other", str(other_venv))):
        out = tmp_path / label
        env = {**os.environ, "PYTHONPATH": str(source_path(tmp_path))}  # the project's sources, not an installed copy
        result = subprocess.run([python, "-m", "servo_cosim.scenarios.cli.main", "run", "paper", "--stop-time", "5",
                                 "--runs", "fuzzy_observer", "--fmu-dir", str(fmu_dir), "--no-plots",
                                 "--out", str(out)], capture_output=True, text=True, env=env, timeout=600,
                                cwd=tmp_path)
        assert result.returncode == 0, f"{label}: {result.stderr[-3000:]}"
        csvs = sorted(out.rglob("*.csv"))
        assert csvs, f"{label}: no CSV written"
        runs[label] = {p.relative_to(out): p.read_text() for p in csvs}
    version = subprocess.run([str(other_venv), "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                             capture_output=True, text=True).stdout.strip()
    assert version == OTHER_MINOR
    assert runs["other"].keys() == runs["build"].keys()
    for path, text in runs["build"].items():
        assert_csv_close(runs["other"][path], text, str(path))


def assert_csv_close(text, reference, label, tolerance=1e-12):
    rows, expected = text.splitlines(), reference.splitlines()
    assert len(rows) == len(expected), label
    assert rows[0] == expected[0], label  # the header
    for k, (row, want) in enumerate(zip(rows[1:], expected[1:]), start=1):
        a, b = row.split(","), want.split(",")
        assert len(a) == len(b), f"{label} row {k}"
        for x, y in zip(a, b):
            try:
                assert float(x) == pytest.approx(float(y), rel=tolerance, abs=tolerance), f"{label} row {k}"
            except ValueError:
                assert x == y, f"{label} row {k}"


def test_c_host_refuses_a_cpython_older_than_claimed(fmus, host):
    old = f"3.{native_layer.MIN_PYTHON[1] - 1}"
    python = pyenv_python(old)
    if python is None:
        pytest.skip(f"no CPython {old} with a shared library under the pyenv versions folder")
    _, interpreter, library = python
    md, _, folder = fmus["ReferenceTrajectory"]
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}
    env[native_layer.PYTHON_VARIABLE] = str(interpreter)
    result = subprocess.run([str(host), str(folder), "ReferenceTrajectory", md.guid, "0.001", "1", "", "0"],
                            capture_output=True, text=True, env=env, timeout=120)
    assert result.returncode == 4, result.stderr  # fmi2Instantiate returned NULL
    assert f"is CPython {old}, older than {native_layer.supported_python()[:-1]}" in result.stderr
    assert f"SERVO_COSIM_PYTHON={interpreter} names no usable CPython" in result.stderr
