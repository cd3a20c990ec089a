"""The native FMI layer (fmu_src/native/): C hosts, the fmi2Error channel, unchanged fmpy results.

Everything here builds its own FMUs in temporary folders (``dist/`` is left
alone): the three servo-cosim FMUs with and without the layer, and a tiny
pythonfmu probe FMU whose slave logs an error, raises, or discards on request.
The C host of ``tests/c_host/host.c`` is compiled with gcc; without gcc the
module is skipped.
"""
import ctypes
import os
import platform
import shutil
import subprocess
import sys
import textwrap
import threading
import zipfile
from ctypes import CFUNCTYPE, c_char_p, c_int, c_void_p
from pathlib import Path

import pytest

if not (sys.platform.startswith("linux") and platform.machine() == "x86_64"):
    pytest.skip("the native layer is built for linux64 only", allow_module_level=True)
if shutil.which("gcc") is None:
    pytest.skip("gcc not found on the PATH: the native layer and the C host cannot be compiled "
                "(install gcc to run these tests)", allow_module_level=True)

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE,  # noqa: E402
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
from fmpy.validation import validate_fmu  # noqa: E402

from servo_cosim import build_fmus  # noqa: E402
from servo_cosim.fmu_src import native_layer  # noqa: E402

HOST_SOURCE = Path(__file__).resolve().parent / "c_host" / "host.c"
OK, WARNING, DISCARD, ERROR, FATAL = range(5)
FMI2_FUNCTIONS = """
    fmi2GetTypesPlatform fmi2GetVersion fmi2SetDebugLogging fmi2Instantiate fmi2FreeInstance
    fmi2SetupExperiment fmi2EnterInitializationMode fmi2ExitInitializationMode fmi2Terminate fmi2Reset
    fmi2GetReal fmi2GetInteger fmi2GetBoolean fmi2GetString fmi2SetReal fmi2SetInteger fmi2SetBoolean
    fmi2SetString fmi2GetFMUstate fmi2SetFMUstate fmi2FreeFMUstate fmi2SerializedFMUstateSize
    fmi2SerializeFMUstate fmi2DeSerializeFMUstate fmi2GetDirectionalDerivative
    fmi2SetRealInputDerivatives fmi2GetRealOutputDerivatives fmi2DoStep fmi2CancelStep fmi2GetStatus
    fmi2GetRealStatus fmi2GetIntegerStatus fmi2GetBooleanStatus fmi2GetStringStatus
""".split()

PROBE_SOURCE = '''
    import sys

    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
    from pythonfmu.enums import Fmi2Status

    # pythonfmu 0.7 drops a reference to this namespace at each instantiation (see
    # fmu_src/core_slave.py, hold_namespace): keep one more, in a module that lives on.
    sys.__dict__.setdefault("native_layer_probe_namespaces", []).append(globals())


    class ErrorProbe(Fmi2Slave):
        """x' = gain u. gain < 0 is a user error; action picks how do_step misbehaves."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.u = self.x = 0.0
            self.gain = 1.0
            self.action = 0.0  # 1 raise, 2 log an error, 3 return False, 4 log a warning
            self.register_variable(Real("u", causality=Fmi2Causality.input))
            self.register_variable(Real("x", causality=Fmi2Causality.output))
            for name in ("gain", "action"):
                self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                            variability=Fmi2Variability.tunable))

        def exit_initialization_mode(self):
            self.log(f"probe runs on Python {sys.version_info.major}.{sys.version_info.minor}")
            if self.gain < 0:
                self.log(f"gain must be >= 0, got {self.gain} (100% a user error: %s %n %d)",
                         Fmi2Status.error)

        def do_step(self, t, h):
            if self.action == 1:
                raise RuntimeError("probe exploded")
            if self.action == 2:
                self.log(f"step at t = {t:g} refused: 50% of the input is missing", Fmi2Status.error)
                return True
            if self.action == 3:
                return False
            if self.action == 4:
                self.log("probe is being careful", Fmi2Status.warning)
            self.x += h * self.gain * self.u
            return True
'''
PROBE_VR = {"u": 0, "x": 1, "gain": 2, "action": 3}

# -- a logger that needs no formatting proxy ------------------------------------------------------
# The layer always calls the host's logger as (env, instance, status, category, "%s", text). On
# x86-64 Linux the one variadic argument arrives like a sixth fixed one, so ctypes can take it
# directly. (fmpy's formatting proxy keeps one Python logger per process: installing one here
# would steal the messages of the scenario master's logger in later tests.)
MESSAGES = []  # (instance, status, category, format, text)
_LOGGER = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p, c_char_p)(
    lambda env, instance, status, category, fmt, text: MESSAGES.append(
        (instance.decode(), status, (category or b"").decode(), fmt, (text or b"").decode())))


def recording_callbacks():
    """fmi2CallbackFunctions whose logger appends to MESSAGES."""
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(ctypes.cast(_LOGGER, c_void_p).value)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return callbacks


def messages_of(instance):
    return [(status, category, text) for name, status, category, _, text in MESSAGES if name == instance]


def status_of(call, *args):
    """The fmi2Status of an fmpy call (fmpy raises for anything worse than a warning)."""
    try:
        call(*args)
    except FMICallException as error:
        return error.status
    return OK


# -- fixtures ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def servo_fmus(tmp_path_factory):
    """{name: (plain .fmu, layered .fmu)} of the three servo-cosim FMUs.

    Whether or not build_fmus.build applies the layer itself, "plain" is the
    FMU as pythonfmu built it and "layered" the same FMU with the layer.
    """
    plain = tmp_path_factory.mktemp("plain_fmus")
    layered = tmp_path_factory.mktemp("layered_fmus")
    out = {}
    for path in build_fmus.build(dest=plain):
        native_layer.remove_native_layer(path, path.stem)
        target = layered / path.name
        shutil.copy2(path, target)
        native_layer.add_native_layer(target, path.stem)
        out[path.stem] = (path, target)
    return out


@pytest.fixture(scope="module")
def unpacked(servo_fmus, tmp_path_factory):
    """{name: (model description, plain folder, layered folder)}."""
    out = {}
    for name, (plain, layered) in servo_fmus.items():
        out[name] = (read_model_description(str(layered)),
                     extract(str(plain), str(tmp_path_factory.mktemp(f"{name}_plain"))),
                     extract(str(layered), str(tmp_path_factory.mktemp(f"{name}_layered"))))
    return out


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    """(model description, extracted folder, .fmu) of the layered ErrorProbe FMU."""
    from pythonfmu import FmuBuilder

    folder = tmp_path_factory.mktemp("probe")
    script = folder / "error_probe.py"
    script.write_text(textwrap.dedent(PROBE_SOURCE))
    fmu = Path(FmuBuilder.build_FMU(script, dest=folder))
    native_layer.add_native_layer(fmu, "ErrorProbe")
    return read_model_description(str(fmu)), extract(str(fmu), str(folder / "unzipped")), fmu


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """Path of the compiled C host."""
    exe = tmp_path_factory.mktemp("c_host") / "host"
    result = subprocess.run(["gcc", "-O2", "-Wall", "-Wextra", "-o", str(exe), str(HOST_SOURCE), "-ldl"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stderr == "", f"the C host compiles with warnings:\n{result.stderr}"
    return exe


# -- helpers -------------------------------------------------------------------------------------
def vrs(md, causality):
    return [v.valueReference for v in md.modelVariables if v.causality == causality and v.type == "Real"]


def run_host(host, folder, md, step, n_steps, inputs, outputs, parameters=None, env=None):
    """Run the C host (``env``: extra environment variables); returns (CompletedProcess, rows of floats)."""
    env = {**{k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")},
           **(env or {})}
    args = [str(host), str(folder), md.coSimulation.modelIdentifier, md.guid, repr(step), str(n_steps),
            ",".join(f"{vr}={value!r}" for vr, value in inputs.items()), ",".join(map(str, outputs))]
    if parameters is not None:
        args.append(",".join(f"{vr}={value!r}" for vr, value in parameters.items()))
    result = subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)
    lines = result.stdout.strip().splitlines()
    rows = [[float(x) for x in line.split(",")] for line in lines[1:]]
    return result, rows


def run_fmpy(folder, md, step, n_steps, inputs, outputs, parameters=None, instance="fmpy"):
    """The C host's call sequence through fmpy; returns the rows (time, outputs...)."""
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=instance)
    fmu.instantiate(callbacks=recording_callbacks(), loggingOn=True)
    try:
        fmu.setupExperiment(startTime=0.0, stopTime=step * n_steps)
        fmu.enterInitializationMode()
        if parameters:
            fmu.setReal(list(parameters), list(parameters.values()))
        if inputs:
            fmu.setReal(list(inputs), list(inputs.values()))
        fmu.exitInitializationMode()
        rows = [[0.0] + fmu.getReal(outputs)]
        for k in range(1, n_steps + 1):
            if inputs:
                fmu.setReal(list(inputs), list(inputs.values()))
            fmu.doStep((k - 1) * step, step)
            rows.append([k * step] + fmu.getReal(outputs))
        fmu.terminate()
    finally:
        fmu.freeInstance()
    return rows


def assert_rows_close(rows, reference, tolerance=1e-12):
    """Same number of rows, every value within ``tolerance`` (absolute)."""
    assert len(rows) == len(reference)
    for k, (row, expected) in enumerate(zip(rows, reference)):
        assert row == pytest.approx(expected, rel=0, abs=tolerance), f"row {k}"


def open_probe(probe, instance, logging_on=True):
    md, folder, _ = probe
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="ErrorProbe", instanceName=instance)
    fmu.instantiate(callbacks=recording_callbacks(), loggingOn=logging_on)
    return fmu


def initialize(fmu, gain=1.0, action=0.0, u=1.0):
    """setupExperiment .. exitInitializationMode; returns exitInitializationMode's status."""
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([PROBE_VR["gain"], PROBE_VR["action"], PROBE_VR["u"]], [gain, action, u])
    return status_of(fmu.exitInitializationMode)


# -- the FMU archive -----------------------------------------------------------------------------
def test_layer_compiles_without_warnings(tmp_path):
    library = native_layer.compile_layer(tmp_path / "layer.so")
    command = ["gcc", "-fsyntax-only", "-Wall", "-Wextra", "-Wshadow", "-Wconversion", "-Werror",
               *native_layer.INCLUDES, *map(str, native_layer.C_SOURCES)]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0 and result.stderr == "", result.stderr
    assert library.stat().st_size > 0


def test_layer_exports_every_fmi2_function(tmp_path):
    library = ctypes.CDLL(str(native_layer.compile_layer(tmp_path / "layer.so")))
    missing = [name for name in FMI2_FUNCTIONS if not hasattr(library, name)]
    assert missing == []
    assert not hasattr(library, "load_runtime")  # internals stay hidden


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_archive_layout(servo_fmus, name):
    import pythonfmu

    plain, layered = servo_fmus[name]
    export = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    with zipfile.ZipFile(layered) as archive, zipfile.ZipFile(plain) as original:
        files = set(archive.namelist())
        kept = {f for f in original.namelist() if not f.startswith("binaries/win64/")}  # not shipped
        assert files == kept | {f"binaries/linux64/{name}_pythonfmu.so", "resources/python_version.txt"}
        assert archive.read(f"binaries/linux64/{name}_pythonfmu.so") == export.read_bytes()
        assert archive.read(f"binaries/linux64/{name}.so")[:4] == b"\x7fELF"
        assert archive.read(f"binaries/linux64/{name}.so") != export.read_bytes()
        version = archive.read("resources/python_version.txt").decode()
        assert version == native_layer.supported_python() + "\n"
        for member in kept:
            if member != f"binaries/linux64/{name}.so":
                assert archive.read(member) == original.read(member), member


def test_adding_the_layer_twice_keeps_pythonfmus_binary(servo_fmus, tmp_path):
    _, layered = servo_fmus["ReferenceTrajectory"]
    again = tmp_path / layered.name
    shutil.copy2(layered, again)
    native_layer.add_native_layer(again, "ReferenceTrajectory")
    with zipfile.ZipFile(layered) as first, zipfile.ZipFile(again) as second:
        assert sorted(first.namelist()) == sorted(second.namelist())
        for member in first.namelist():
            assert first.read(member) == second.read(member), member


def test_removing_the_layer_restores_the_pythonfmu_archive(servo_fmus, tmp_path):
    plain, layered = servo_fmus["FrictionJoint"]
    copy = tmp_path / layered.name
    shutil.copy2(layered, copy)
    native_layer.remove_native_layer(copy, "FrictionJoint")
    with zipfile.ZipFile(plain) as first, zipfile.ZipFile(copy) as second:
        assert sorted(first.namelist()) == sorted(second.namelist())
        for member in first.namelist():
            assert first.read(member) == second.read(member), member


def test_wrong_model_identifier_is_refused(servo_fmus, tmp_path):
    _, layered = servo_fmus["ReferenceTrajectory"]
    copy = tmp_path / layered.name
    shutil.copy2(layered, copy)
    with pytest.raises(native_layer.NativeLayerError, match="model identifier is 'ReferenceTrajectory'"):
        native_layer.add_native_layer(copy, "FrictionJoint")


def test_missing_compiler_names_the_fix(servo_fmus, tmp_path):
    _, layered = servo_fmus["ReferenceTrajectory"]
    copy = tmp_path / layered.name
    shutil.copy2(layered, copy)
    with pytest.raises(native_layer.NativeLayerError, match="not found on the PATH.*install gcc"):
        native_layer.add_native_layer(copy, "ReferenceTrajectory", cc="no-such-gcc")
    with zipfile.ZipFile(copy) as archive, zipfile.ZipFile(layered) as original:
        assert archive.read("binaries/linux64/ReferenceTrajectory.so") == \
            original.read("binaries/linux64/ReferenceTrajectory.so")  # untouched


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_fmpy_validate_finds_no_problem(servo_fmus, name):
    assert validate_fmu(str(servo_fmus[name][1])) == []


# -- fmpy: results unchanged ---------------------------------------------------------------------
def _drive(name, md):
    """Non-trivial constant inputs (by value reference) and parameters for each servo-cosim FMU."""
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    if name == "FrictionJoint":
        return {by_name["tau"]: 0.12, by_name["tau_load"]: -0.005}, {}
    if name == "FuzzyFrictionController":
        return {by_name["q_ref"]: 0.3, by_name["qd_ref"]: 0.2, by_name["q"]: 0.1, by_name["qd"]: -0.05}, {}
    return {}, {}  # ReferenceTrajectory: no inputs, its default profile moves


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_fmpy_results_are_bit_for_bit_unchanged(unpacked, name):
    md, plain, layered = unpacked[name]
    inputs, parameters = _drive(name, md)
    outputs = vrs(md, "output")
    before = run_fmpy(plain, md, 1e-3, 600, inputs, outputs, parameters, instance=f"plain_{name}")
    after = run_fmpy(layered, md, 1e-3, 600, inputs, outputs, parameters, instance=f"layered_{name}")
    assert after == before  # exact: the layer only forwards
    assert any(row[1:] != before[0][1:] for row in before)  # something happened


# -- the C host ----------------------------------------------------------------------------------
def test_c_host_cannot_load_pythonfmus_own_binary(unpacked, host, tmp_path):
    """The problem the layer solves: pythonfmu's binary alone has undefined Python symbols."""
    md, plain, _ = unpacked["FrictionJoint"]
    result, _ = run_host(host, plain, md, 1e-3, 1, {}, vrs(md, "output"))
    assert result.returncode == 2
    assert "undefined symbol" in result.stderr


def test_c_host_runs_friction_joint_like_fmpy(unpacked, host):
    md, _, layered = unpacked["FrictionJoint"]
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    inputs = {by_name["tau"]: 0.1}
    outputs = [by_name["q"], by_name["qd"]]
    result, rows = run_host(host, layered, md, 1e-3, 1000, inputs, outputs)
    assert result.returncode == 0, result.stderr
    reference = run_fmpy(layered, md, 1e-3, 1000, inputs, outputs, instance="c_host_reference")
    assert len(rows) == 1001
    assert_rows_close(rows, reference)
    assert rows[-1][1] > 0.01  # the joint turned


@pytest.mark.parametrize("name", ["FuzzyFrictionController", "ReferenceTrajectory"])
def test_c_host_steps_controller_and_reference(unpacked, host, name):
    md, _, layered = unpacked[name]
    inputs, parameters = _drive(name, md)
    outputs = vrs(md, "output")
    result, rows = run_host(host, layered, md, 1e-3, 20, inputs, outputs, parameters)
    assert result.returncode == 0, result.stderr
    reference = run_fmpy(layered, md, 1e-3, 20, inputs, outputs, parameters, instance=f"c_host_{name}")
    assert_rows_close(rows, reference)


def test_c_host_reports_an_unusable_servo_cosim_python(unpacked, host):
    md, _, layered = unpacked["FrictionJoint"]
    result, rows = run_host(host, layered, md, 1e-3, 1, {}, [2],
                            env={native_layer.PYTHON_VARIABLE: "/nonexistent/bin/python3.12"})
    assert result.returncode == 4, result.stderr  # fmi2Instantiate returned NULL
    assert ("FrictionJoint: SERVO_COSIM_PYTHON=/nonexistent/bin/python3.12 names no usable CPython "
            f"3.{native_layer.MIN_PYTHON[1]} or newer: /nonexistent/bin/python3.12 did not run") in result.stderr
    assert "Point SERVO_COSIM_PYTHON to a CPython interpreter" in result.stderr
    assert "log Error" in result.stderr


@pytest.mark.parametrize("how", ["interpreter", "libpython"])
def test_c_host_takes_the_python_named_by_servo_cosim_python(unpacked, host, how):
    import sysconfig

    interpreter = getattr(sys, "_base_executable", "") or sys.executable
    library = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if how == "libpython" and not library.is_file():
        pytest.skip(f"this Python has no shared library {library}")
    md, _, layered = unpacked["FrictionJoint"]
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    inputs, outputs = {by_name["tau"]: 0.1}, [by_name["q"], by_name["qd"]]
    chosen = interpreter if how == "interpreter" else str(library)
    result, rows = run_host(host, layered, md, 1e-3, 50, inputs, outputs,
                            env={native_layer.PYTHON_VARIABLE: chosen})
    assert result.returncode == 0, result.stderr
    assert_rows_close(rows, run_fmpy(layered, md, 1e-3, 50, inputs, outputs, instance=f"named_{how}"))


def test_c_host_sees_the_error_channel(probe, host):
    md, folder, _ = probe
    vr = PROBE_VR
    result, rows = run_host(host, folder, md, 0.1, 3, {vr["u"]: 1.0}, [vr["x"]], {vr["gain"]: -1.0})
    assert result.returncode == 10 + ERROR, result.stderr
    assert "host: fmi2ExitInitializationMode returned Error" in result.stderr
    assert "log Error [host] logStatusError: gain must be >= 0, got -1.0 (100% a user error: %s %n %d)" \
        in result.stderr
    assert "fmi2Terminate returned OK" in result.stderr
    assert "log OK [host] logAll: probe runs on Python 3." in result.stderr  # the one the layer found

    result, rows = run_host(host, folder, md, 0.1, 3, {vr["u"]: 1.0}, [vr["x"]], {vr["action"]: 1.0})
    assert result.returncode == 10 + FATAL, result.stderr  # a status, not a crash
    assert "probe exploded" in result.stderr


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
@pytest.mark.parametrize("parameters, code", [({PROBE_VR["gain"]: -1.0}, 10 + ERROR),
                                              ({PROBE_VR["action"]: 1.0}, 10 + FATAL)],
                         ids=["error", "fatal"])
def test_c_host_has_no_memory_errors(probe, host, parameters, code):
    """Under valgrind: no invalid read or free in the layer, pythonfmu or at exit."""
    md, folder, _ = probe
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}
    env["PYTHONMALLOC"] = "malloc"  # let valgrind see Python's allocations
    args = ["valgrind", "-q", str(host), str(folder), "ErrorProbe", md.guid, "0.1", "3",
            f"{PROBE_VR['u']}=1.0", str(PROBE_VR["x"]), ",".join(f"{vr}={v!r}" for vr, v in parameters.items())]
    result = subprocess.run(args, capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == code, result.stderr[-3000:]
    invalid = [line for line in result.stderr.splitlines() if "Invalid" in line]
    assert invalid == [], result.stderr[-6000:]


# -- fmpy in this process: no second interpreter -------------------------------------------------
def test_python_host_uses_its_own_interpreter(unpacked, monkeypatch):
    """In fmpy the layer loads nothing, even when told of another Python that does not exist."""
    monkeypatch.setenv(native_layer.PYTHON_VARIABLE, "/nonexistent/lib/libpython3.99.so.1.0")
    md, _, layered = unpacked["ReferenceTrajectory"]
    rows = run_fmpy(layered, md, 1e-3, 5, {}, vrs(md, "output"), instance="own_interpreter")
    assert len(rows) == 6
    mapped = {line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines()
              if "libpython" in line}
    assert len({Path(p).name for p in mapped}) <= 1  # one libpython, the host's


# -- the fmi2Error channel (fmpy host) -----------------------------------------------------------
def test_logged_error_returns_error_not_fatal(probe):
    fmu = open_probe(probe, "logged_error")
    try:
        assert initialize(fmu, gain=-1.0) == ERROR
        logged = messages_of("logged_error")
        assert (ERROR, "logStatusError", "gain must be >= 0, got -1.0 (100% a user error: %s %n %d)") in logged
        assert all(fmt == b"%s" for *_, fmt, _ in MESSAGES)
    finally:
        fmu.freeInstance()


def test_error_state_refuses_changes_until_reset(probe):
    fmu = open_probe(probe, "error_state")
    try:
        assert initialize(fmu, gain=-1.0) == ERROR
        assert status_of(fmu.doStep, 0.0, 0.1) == ERROR
        assert status_of(fmu.setReal, [PROBE_VR["u"]], [2.0]) == ERROR
        assert status_of(fmu.enterInitializationMode) == ERROR
        refusals = [text for status, _, text in messages_of("error_state") if "not allowed in state Error" in text]
        assert len(refusals) == 3
        assert "fmi2DoStep is not allowed in state Error" in refusals[0]
        assert "gain must be >= 0" in refusals[0] and "fmi2Reset" in refusals[0]
        assert status_of(fmu.getReal, [PROBE_VR["x"]]) == OK  # values stay readable (debugging)
        assert status_of(fmu.terminate) == OK

        assert status_of(fmu.reset) == OK  # clears the error state
        assert initialize(fmu, gain=2.0) == OK
        assert status_of(fmu.doStep, 0.0, 0.5) == OK
        assert fmu.getReal([PROBE_VR["x"]]) == [1.0]
        assert status_of(fmu.terminate) == OK
    finally:
        fmu.freeInstance()


def test_error_logged_in_do_step(probe):
    fmu = open_probe(probe, "step_error")
    try:
        assert initialize(fmu) == OK
        assert status_of(fmu.doStep, 0.0, 0.1) == OK
        fmu.setReal([PROBE_VR["action"]], [2.0])
        assert status_of(fmu.doStep, 0.1, 0.1) == ERROR
        assert (ERROR, "logStatusError", "step at t = 0.1 refused: 50% of the input is missing") \
            in messages_of("step_error")
        assert status_of(fmu.doStep, 0.2, 0.1) == ERROR  # refused by the layer now
    finally:
        fmu.freeInstance()  # free after an error works


def test_raised_exception_stays_fatal_and_free_is_safe(probe):
    fmu = open_probe(probe, "fatal")
    assert initialize(fmu, action=1.0) == OK
    assert status_of(fmu.doStep, 0.0, 0.1) == FATAL
    assert any(status == FATAL and "probe exploded" in text for status, _, text in messages_of("fatal"))
    assert status_of(fmu.getReal, [PROBE_VR["x"]]) == FATAL  # refused: pythonfmu's instance is gone
    assert status_of(fmu.terminate) == FATAL
    assert status_of(fmu.reset) == FATAL
    assert "only fmi2FreeInstance may be called" in messages_of("fatal")[-1][2]
    fmu.freeInstance()  # no crash
    again = open_probe(probe, "after_fatal")  # the interpreter is fine for new instances
    try:
        assert initialize(again) == OK and status_of(again.doStep, 0.0, 0.1) == OK
    finally:
        again.freeInstance()


def test_discard_and_warning_are_not_raised(probe):
    fmu = open_probe(probe, "soft")
    try:
        assert initialize(fmu, action=4.0) == OK
        assert status_of(fmu.doStep, 0.0, 0.1) == OK  # a logged warning leaves OK alone
        assert (WARNING, "logStatusWarning", "probe is being careful") in messages_of("soft")
        fmu.setReal([PROBE_VR["action"]], [3.0])
        assert status_of(fmu.doStep, 0.1, 0.1) == DISCARD
        assert status_of(fmu.getReal, [PROBE_VR["x"]]) == OK  # readable in the state StepFailed
        # FMI 2.0: after Discard the host reads, terminates, resets or restores a saved state
        assert status_of(fmu.doStep, 0.1, 0.05) == ERROR
        assert any("fmi2DoStep is not allowed in state StepFailed" in text for *_, text in messages_of("soft"))
    finally:
        fmu.freeInstance()


def test_set_fmu_state_leaves_the_error_state(probe):
    fmu = open_probe(probe, "restore")
    try:
        assert initialize(fmu) == OK
        saved = fmu.getFMUstate()
        fmu.setReal([PROBE_VR["action"]], [2.0])
        assert status_of(fmu.doStep, 0.0, 0.1) == ERROR
        assert status_of(fmu.setFMUstate, saved) == OK
        assert status_of(fmu.doStep, 0.0, 0.1) == OK
        fmu.freeFMUstate(saved)
    finally:
        fmu.freeInstance()


def test_logging_off_still_reports_errors(probe):
    fmu = open_probe(probe, "quiet", logging_on=False)
    try:
        assert initialize(fmu, gain=-1.0) == ERROR
        logged = messages_of("quiet")
        assert [status for status, _, _ in logged] == [ERROR]  # the OK-level message is filtered
    finally:
        fmu.freeInstance()


def test_debug_logging_categories_filter_messages(probe):
    fmu = open_probe(probe, "categories")
    try:
        categories = (c_char_p * 1)(b"logStatusWarning")
        assert fmu.fmi2SetDebugLogging(fmu.component, 1, 1, categories) == OK
        assert initialize(fmu, action=4.0) == OK  # logs an OK-level "logAll" message: filtered
        assert status_of(fmu.doStep, 0.0, 0.1) == OK
        assert [(s, c) for s, c, _ in messages_of("categories")] == [(WARNING, "logStatusWarning")]
        fmu.fmi2SetDebugLogging(fmu.component, 0, 0, None)
        assert status_of(fmu.doStep, 0.1, 0.1) == OK
        assert len(messages_of("categories")) == 1
    finally:
        fmu.freeInstance()


def test_error_is_per_instance_across_threads(probe):
    """Four instances stepped at once; the two with a negative gain fail, the others do not."""
    results = {}

    def work(index):
        name = f"thread_{index}"
        fmu = open_probe(probe, name)
        try:
            statuses = [initialize(fmu, gain=-1.0 if index % 2 else 1.0)]
            statuses += [status_of(fmu.doStep, k * 0.01, 0.01) for k in range(100)]
            results[index] = (statuses, fmu.getReal([PROBE_VR["x"]])[0])
        finally:
            fmu.freeInstance()

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for index in range(4):
        statuses, x = results[index]
        if index % 2:
            assert set(statuses) == {ERROR}
        else:
            assert set(statuses) == {OK} and x == pytest.approx(1.0)


def test_repeated_instantiation_is_stable(probe):
    for k in range(15):
        fmu = open_probe(probe, f"repeat_{k}")
        try:
            assert initialize(fmu, gain=-1.0 if k % 3 == 0 else 1.0) == (ERROR if k % 3 == 0 else OK)
            if k % 3:
                assert status_of(fmu.doStep, 0.0, 0.1) == OK
        finally:
            fmu.freeInstance()
