"""Put the native FMI 2.0 layer of ``fmu_src/native/`` into a built FMU.

pythonfmu's linux64 binary leaves the Python C API undefined, so it loads only
into a process that already runs Python, and it can return only fmi2OK,
fmi2Discard or fmi2Fatal. :func:`add_native_layer` compiles
``fmu_src/native/fmi2_layer.c`` with gcc and makes it the FMU's
``binaries/linux64/<id>.so``; pythonfmu's binary moves to
``binaries/linux64/<id>_pythonfmu.so`` and the layer forwards every FMI call to
it. The layer

* loads the build interpreter's libpython (its path is compiled in, with the
  soname as a fallback on the default library search path) when the host
  process has no Python, so plain C hosts can run the FMU;
* turns a message a slave logs with status fmi2Error into an fmi2Error return
  and keeps the instance in the error state until fmi2Reset;
* enforces the FMI 2.0 call sequence (``fmi2_lifecycle.c``), checks the GUID
  (the build's is compiled in), the resource location and pythonfmu's binary
  (``fmi2_checks.c``) before anything reaches pythonfmu.

The Python version the FMU needs (``major.minor``) is written to
``resources/python_version.txt``.

This module runs at build time only (standard library and gcc).
"""
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

NATIVE_DIR = Path(__file__).resolve().parent / "native"
LAYER_SOURCE = NATIVE_DIR / "fmi2_layer.c"
# the layer's other C files: the FMI 2.0 state machine, and the checks of what reaches pythonfmu
LAYER_PARTS = [NATIVE_DIR / "fmi2_lifecycle.c", NATIVE_DIR / "fmi2_checks.c"]
HEADERS = [NATIVE_DIR / "fmi2_abi.h", NATIVE_DIR / "fmi2_lifecycle.h", NATIVE_DIR / "fmi2_checks.h"]
SOURCES = [LAYER_SOURCE, *LAYER_PARTS, *HEADERS, Path(__file__).resolve()]  # a change makes layered FMUs stale
PLATFORM = "linux64"
INNER_SUFFIX = "_pythonfmu.so"  # must match INNER_SUFFIX in fmi2_layer.c
VERSION_FILE = "resources/python_version.txt"


class NativeLayerError(RuntimeError):
    """The native layer cannot be built or inserted (the message names the fix)."""


@dataclass(frozen=True)
class PythonRuntime:
    """The libpython an FMU's layer loads in a host without Python.

    Attributes
    ----------
    version : str
        ``"major.minor"``, e.g. ``"3.11"``.
    libpython_path : str
        Absolute path of the shared libpython, e.g.
        ``/root/.pyenv/versions/3.11.7/lib/libpython3.11.so.1.0``.
    soname : str
        Its soname, tried on the default library search path when the path
        is absent on the host (``libpython3.11.so.1.0``).
    linkname : str
        The development name (``libpython3.11.so``), tried last.
    executable : str
        The interpreter whose standard library goes with ``libpython_path``;
        the layer names it as the program before Python starts in a C host.
    """

    version: str
    libpython_path: str
    soname: str
    linkname: str
    executable: str = ""


def python_runtime():
    """Describe the shared libpython of the running interpreter.

    Returns
    -------
    PythonRuntime

    Raises
    ------
    NativeLayerError
        When no shared libpython of this interpreter exists (a static-only
        build): a C host would then have no Python to load.
    """
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    multiarch = sysconfig.get_config_var("MULTIARCH") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or f"libpython{version}.so.1.0"
    ldlibrary = sysconfig.get_config_var("LDLIBRARY") or ""
    linkname = ldlibrary if ldlibrary.endswith(".so") else f"libpython{version}.so"
    if ".so" not in soname:  # static-only builds name the archive here
        soname = f"libpython{version}.so.1.0"
    folders = [Path(libdir), Path(libdir) / multiarch] if libdir else []
    for folder in folders:
        for name in (soname, linkname):
            candidate = folder / name
            if candidate.is_file():
                # the base interpreter, not a virtual environment's, which is more often deleted
                executable = os.path.abspath(getattr(sys, "_base_executable", "") or sys.executable)
                return PythonRuntime(version, str(candidate.resolve()), soname, linkname, executable)
    raise NativeLayerError(
        f"Python {version} at {sys.executable} has no shared libpython (looked for {soname} and "
        f"{linkname} in {', '.join(map(str, folders)) or 'no LIBDIR'}; Py_ENABLE_SHARED="
        f"{sysconfig.get_config_var('Py_ENABLE_SHARED')}), so the FMUs could not load Python in a host "
        f"without Python. Build the FMUs with a Python that has a shared library (pyenv: "
        f"`PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install {version}`; Debian/Ubuntu: "
        f"`apt-get install libpython{version}`)")


def _c_string(text):
    """``text`` as a C string literal (octal escapes for anything but plain printable ASCII)."""
    out = []
    for byte in os.fsencode(text):
        char = chr(byte)
        if char in '"\\' or not 0x20 <= byte < 0x7F:
            out.append(f"\\{byte:03o}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def find_compiler(cc=None):
    """Path of the C compiler (``cc``, else ``$CC``, else ``gcc``).

    Raises
    ------
    NativeLayerError
        When it is not on the PATH.
    """
    name = cc or os.environ.get("CC") or "gcc"
    path = shutil.which(name)
    if path is None:
        raise NativeLayerError(
            f"C compiler {name!r} not found on the PATH: the FMUs' native FMI layer "
            f"(fmu_src/native/fmi2_layer.c) is compiled when the FMUs are built. Install gcc "
            f"(Debian/Ubuntu: `apt-get install gcc`) or point CC to a C compiler, then rebuild "
            f"with `python build_fmus.py`")
    return path


def compile_layer(output, runtime=None, cc=None, guid=""):
    """Compile the native layer into the shared library ``output``.

    Parameters
    ----------
    output : str or pathlib.Path
        The ``.so`` to write.
    runtime : PythonRuntime, optional
        The libpython to record; default :func:`python_runtime` of this
        interpreter (tests pass a fake one to exercise a missing libpython).
    cc : str, optional
        C compiler; default ``$CC`` or ``gcc``.
    guid : str, optional
        The GUID of the FMU build; fmi2Instantiate refuses any other
        (``""``: not checked).

    Returns
    -------
    pathlib.Path
        ``output``.

    Raises
    ------
    NativeLayerError
        No compiler, no shared libpython, or a compilation error.
    """
    runtime = runtime or python_runtime()
    compiler = find_compiler(cc)
    output = Path(output)
    command = [
        compiler, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-fvisibility=hidden", "-pthread",
        f"-DLAYER_PYTHON_VERSION={_c_string(runtime.version)}",
        f"-DLAYER_LIBPYTHON_PATH={_c_string(runtime.libpython_path)}",
        f"-DLAYER_LIBPYTHON_SONAME={_c_string(runtime.soname)}",
        f"-DLAYER_LIBPYTHON_LINKNAME={_c_string(runtime.linkname)}",
        f"-DLAYER_PYTHON_EXECUTABLE={_c_string(runtime.executable)}",
        f"-DLAYER_GUID={_c_string(guid)}",
        # nodelete: the layer's exit handler must stay mapped until exit (see fmi2_layer.c)
        "-Wl,-z,nodelete", "-o", str(output), str(LAYER_SOURCE), *map(str, LAYER_PARTS), "-lm", "-ldl",
    ]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise NativeLayerError(
            f"compiling the native FMI layer failed ({' '.join(command)}):\n{result.stderr.strip()}")
    return output


def add_native_layer(fmu_path, model_identifier, runtime=None, cc=None):
    """Make the native layer the linux64 binary of an FMU built by pythonfmu.

    The FMU is rewritten in place (through a temporary file in the same
    folder, so it is never left half-written). Calling it again on a layered
    FMU replaces the layer and keeps pythonfmu's binary.

    Parameters
    ----------
    fmu_path : str or pathlib.Path
        The ``.fmu`` archive.
    model_identifier : str
        Its co-simulation model identifier (checked against
        ``modelDescription.xml``).
    runtime : PythonRuntime, optional
        The libpython to record; default that of this interpreter.
    cc : str, optional
        C compiler; default ``$CC`` or ``gcc``.

    Raises
    ------
    NativeLayerError
        No compiler, no shared libpython, a compilation error, or an FMU that
        is not a pythonfmu co-simulation FMU named ``model_identifier``.
    """
    fmu_path = Path(fmu_path)
    runtime = runtime or python_runtime()
    binary = f"binaries/{PLATFORM}/{model_identifier}.so"
    inner = f"binaries/{PLATFORM}/{model_identifier}{INNER_SUFFIX}"

    with zipfile.ZipFile(fmu_path) as archive:
        infos = archive.infolist()
        members = {info.filename: archive.read(info.filename) for info in infos}
    root = ElementTree.fromstring(members["modelDescription.xml"])
    co_simulation = root.find("CoSimulation")
    declared = co_simulation.get("modelIdentifier") if co_simulation is not None else None
    if declared != model_identifier:
        raise NativeLayerError(f"{fmu_path}: its co-simulation model identifier is {declared!r}, "
                               f"not {model_identifier!r}; pass the identifier of modelDescription.xml")
    if binary not in members:
        raise NativeLayerError(f"{fmu_path} has no {binary}: build it with pythonfmu first")

    with tempfile.TemporaryDirectory(prefix="native_layer_") as scratch:
        layer = compile_layer(Path(scratch) / f"{model_identifier}.so", runtime, cc,
                              guid=root.get("guid", "")).read_bytes()

    by_name = {info.filename: info for info in infos}
    already_layered = inner in members
    handle, temporary = tempfile.mkstemp(prefix=f".{fmu_path.name}.", dir=fmu_path.parent)
    os.close(handle)
    try:
        with zipfile.ZipFile(temporary, "w", zipfile.ZIP_DEFLATED) as archive:
            for info in infos:
                name = info.filename
                if name == VERSION_FILE or (name == binary and already_layered):
                    continue
                if name == binary:  # pythonfmu's binary, first time: keep it under its new name
                    archive.writestr(_library_info(inner, info), members[name])
                else:
                    archive.writestr(info, members[name])
            archive.writestr(_library_info(binary, by_name[binary]), layer)
            version = zipfile.ZipInfo(VERSION_FILE, date_time=by_name[binary].date_time)
            version.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(version, runtime.version + "\n")
        os.replace(temporary, fmu_path)
    except BaseException:
        os.unlink(temporary)
        raise


def remove_native_layer(fmu_path, model_identifier):
    """Undo :func:`add_native_layer`: pythonfmu's binary becomes ``<id>.so`` again.

    For comparisons with plain pythonfmu FMUs. An FMU without the layer is
    left as it is.

    Parameters
    ----------
    fmu_path : str or pathlib.Path
        The ``.fmu`` archive, rewritten in place.
    model_identifier : str
        Its co-simulation model identifier.
    """
    fmu_path = Path(fmu_path)
    binary = f"binaries/{PLATFORM}/{model_identifier}.so"
    inner = f"binaries/{PLATFORM}/{model_identifier}{INNER_SUFFIX}"
    with zipfile.ZipFile(fmu_path) as archive:
        infos = archive.infolist()
        members = {info.filename: archive.read(info.filename) for info in infos}
    if inner not in members:
        return
    handle, temporary = tempfile.mkstemp(prefix=f".{fmu_path.name}.", dir=fmu_path.parent)
    os.close(handle)
    try:
        with zipfile.ZipFile(temporary, "w", zipfile.ZIP_DEFLATED) as archive:
            for info in infos:
                if info.filename in (binary, VERSION_FILE):
                    continue
                if info.filename == inner:
                    archive.writestr(_library_info(binary, info), members[inner])
                else:
                    archive.writestr(info, members[info.filename])
        os.replace(temporary, fmu_path)
    except BaseException:
        os.unlink(temporary)
        raise


def _library_info(name, template):
    """Zip entry for a shared library: the template's date, rwxr-xr-x, deflated."""
    info = zipfile.ZipInfo(name, date_time=template.date_time)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o100755 << 16
    return info
