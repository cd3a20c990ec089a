"""Put the native FMI 2.0 layer of ``fmu_src/native/`` into a built FMU.

pythonfmu's linux64 binary leaves the Python C API undefined, so it loads only
into a process that already runs Python, and it can return only fmi2OK,
fmi2Discard or fmi2Fatal. :func:`add_native_layer` compiles
``fmu_src/native/fmi2_layer.c`` with gcc and makes it the FMU's
``binaries/linux64/<id>.so``; pythonfmu's binary moves to
``binaries/linux64/<id>_pythonfmu.so`` and the layer forwards every FMI call to
it. The layer

* finds a CPython (``MIN_PYTHON`` or newer) on the host when the host process
  has no Python, so plain C hosts can run the FMU (the search order is in
  ``fmu_src/native/python_runtime.h``; no path of the build machine is
  compiled in);
* turns a message a slave logs with status fmi2Error into an fmi2Error return
  and keeps the instance in the error state until fmi2Reset;
* enforces the FMI 2.0 call sequence (``fmi2_lifecycle.c``), checks the GUID
  (the build's is compiled in), the resource location and pythonfmu's binary
  (``fmi2_checks.c``) before anything reaches pythonfmu, and every handle a
  host passes (a freed or foreign one is an fmi2Error, never a crash);
* starts Python under one lock that every servo-cosim FMU of the process
  shares (``process_shared.c``), so that different FMUs instantiated on
  several threads at once start one interpreter;
* refuses an instance whose Python code differs from the code the process
  already runs under the same module name (``code_identity.c``: a digest of
  the sources, :func:`code_digest`; the build's is compiled in for the
  message), as a copy of an FMU edited after its build would bring;
* keeps the Real inputs a host sets and the Real outputs it reads in C, and
  makes one Python call per ``fmi2DoStep``, the slave's ``do_step``
  (``hot_path.c``; ``SERVO_COSIM_HOT_PATH=0`` forwards every call instead).

pythonfmu's Windows DLL (``binaries/win64/``) is removed from the FMU: it would
bypass the layer, and nothing tests it (``DROPPED_PLATFORMS``).

The CPython versions the FMU supports (``"3.N+"``) are written to
``resources/python_version.txt``.

This module runs at build time only (standard library and gcc).
"""
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree

NATIVE_DIR = Path(__file__).resolve().parent / "native"
# C shared with the native FMUs: the decoding of a resource location (a file URI) and the UTF-8 check,
# and what reaches the host's logger and when
SHARED_C_DIR = Path(__file__).resolve().parent / "native_fmus" / "common"
LAYER_SOURCE = NATIVE_DIR / "fmi2_layer.c"
RUNTIME_SOURCE = NATIVE_DIR / "python_runtime.c"  # finds a CPython on the host at run time
# the layer's other C files: the FMI 2.0 state machine, the checks of what reaches pythonfmu, the CPython
# lookup, the hot path of a step (inputs and outputs kept in C, one Python call per doStep), what all
# servo-cosim FMUs of a process share (the lock that starts Python), the digest of the Python code
LAYER_PARTS = [NATIVE_DIR / "fmi2_lifecycle.c", NATIVE_DIR / "fmi2_checks.c", RUNTIME_SOURCE,
               NATIVE_DIR / "hot_path.c", NATIVE_DIR / "process_shared.c", NATIVE_DIR / "code_identity.c",
               SHARED_C_DIR / "resource_uri.c", SHARED_C_DIR / "host_log.c"]
C_SOURCES = [LAYER_SOURCE, *LAYER_PARTS]
HEADERS = [NATIVE_DIR / "fmi2_abi.h", NATIVE_DIR / "fmi2_lifecycle.h", NATIVE_DIR / "fmi2_checks.h",
           NATIVE_DIR / "python_runtime.h", NATIVE_DIR / "hot_path.h", NATIVE_DIR / "process_shared.h",
           NATIVE_DIR / "code_identity.h", SHARED_C_DIR / "resource_uri.h", SHARED_C_DIR / "host_log.h"]
SOURCES = [*C_SOURCES, *HEADERS, Path(__file__).resolve()]
INCLUDES = [f"-I{SHARED_C_DIR}", f"-I{NATIVE_DIR}"]  # the shared headers include fmi2_abi.h  # a change makes layered FMUs stale
# The oldest CPython the Python code inside the FMUs runs on (checked with vermin and by running
# the FMUs in a C host under each CPython; the native layer refuses older ones).
MIN_PYTHON = (3, 10)
# The CPython versions tests/test_portability.py runs every FMU with (a C host, each version).
TESTED_PYTHONS = ("3.10", "3.11", "3.12", "3.13")
PYTHON_VARIABLE = "SERVO_COSIM_PYTHON"  # must match PYTHON_RUNTIME_ENV in python_runtime.h
# pythonfmu also ships a Windows DLL; it would bypass the layer and nothing tests it: left out
DROPPED_PLATFORMS = ("binaries/win64/",)
PLATFORM = "linux64"
INNER_SUFFIX = "_pythonfmu.so"  # must match INNER_SUFFIX in fmi2_layer.c
RESOURCES = "resources/"
VERSION_FILE = RESOURCES + "python_version.txt"


class NativeLayerError(RuntimeError):
    """The native layer cannot be built or inserted (the message names the fix)."""


def supported_python():
    """The CPython versions the FMUs claim, as ``"3.N+"`` (from ``MIN_PYTHON``)."""
    return f"{MIN_PYTHON[0]}.{MIN_PYTHON[1]}+"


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


FNV_OFFSET, FNV_PRIME = 0xcbf29ce484222325, 0x100000001b3  # 64-bit FNV-1a, as in code_identity.c


def code_digest(sources):
    """The digest of an FMU's Python sources, as ``code_digest`` in ``fmu_src/native/code_identity.c``.

    Parameters
    ----------
    sources : dict
        Path relative to ``resources/`` ('/'-separated) -> contents (bytes) of
        every ``*.py`` file there.

    Returns
    -------
    str
        16 hex digits: 64-bit FNV-1a over, for each file in byte order of its
        path, the path, a NUL byte, its size as 8 little-endian bytes, its
        contents.
    """
    digest = FNV_OFFSET
    for path in sorted(sources, key=os.fsencode):
        data = sources[path]
        for chunk in (os.fsencode(path) + b"\0", len(data).to_bytes(8, "little"), data):
            for byte in chunk:
                digest = ((digest ^ byte) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return f"{digest:016x}"


def compile_layer(output, cc=None, guid="", code=""):
    """Compile the native layer into the shared library ``output``.

    Nothing of the build machine goes into the library: the CPython it loads
    in a host without Python is found on the host at run time
    (``fmu_src/native/python_runtime.c``).

    Parameters
    ----------
    output : str or pathlib.Path
        The ``.so`` to write.
    cc : str, optional
        C compiler; default ``$CC`` or ``gcc``.
    guid : str, optional
        The GUID of the FMU build; fmi2Instantiate refuses any other
        (``""``: not checked).
    code : str, optional
        The :func:`code_digest` of the build's Python sources, named in the
        message that refuses a copy with other code under the same module
        name (``""``: unknown).

    Returns
    -------
    pathlib.Path
        ``output``.

    Raises
    ------
    NativeLayerError
        No compiler, or a compilation error.
    """
    compiler = find_compiler(cc)
    output = Path(output)
    command = [
        compiler, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-fvisibility=hidden", "-pthread",
        f"-DPYTHON_MIN_MINOR={MIN_PYTHON[1]}",
        f"-DLAYER_GUID={_c_string(guid)}",
        f"-DLAYER_CODE_DIGEST={_c_string(code)}",
        # no file names or build folders in the library (debug info is not emitted either)
        f"-ffile-prefix-map={NATIVE_DIR}=.", f"-ffile-prefix-map={SHARED_C_DIR}=.", *INCLUDES,
        # nodelete: the layer's exit handler must stay mapped until exit (see fmi2_layer.c)
        "-Wl,-z,nodelete", "-o", str(output), *map(str, C_SOURCES), "-lm", "-ldl",
    ]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise NativeLayerError(
            f"compiling the native FMI layer failed ({' '.join(command)}):\n{result.stderr.strip()}")
    return output


def add_native_layer(fmu_path, model_identifier, cc=None):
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
    cc : str, optional
        C compiler; default ``$CC`` or ``gcc``.

    Raises
    ------
    NativeLayerError
        No compiler, a compilation error, or an FMU that
        is not a pythonfmu co-simulation FMU named ``model_identifier``.
    """
    fmu_path = Path(fmu_path)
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
        sources = {name[len(RESOURCES):]: data for name, data in members.items()
                   if name.startswith(RESOURCES) and name.endswith(".py")}
        layer = compile_layer(Path(scratch) / f"{model_identifier}.so", cc, guid=root.get("guid", ""),
                              code=code_digest(sources)).read_bytes()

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
                if name.startswith(DROPPED_PLATFORMS):
                    continue
                if name == binary:  # pythonfmu's binary, first time: keep it under its new name
                    archive.writestr(_library_info(inner, info), members[name])
                else:
                    archive.writestr(info, members[name])
            archive.writestr(_library_info(binary, by_name[binary]), layer)
            version = zipfile.ZipInfo(VERSION_FILE, date_time=by_name[binary].date_time)
            version.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(version, supported_python() + "\n")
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
