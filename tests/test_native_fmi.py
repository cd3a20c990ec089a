"""The native FMUs' FMI 2.0 layer (fmu_src/native_fmus/common/fmi2_native.c) on a small test model.

The test model ``Accumulator`` (tests/native_test_model/: y += gain u h per step, a state
whose length is a parameter) is compiled with the layer exactly as the build compiles a
real core (``toolchains.compile_binary``), and driven through fmpy like any FMU: the call
sequence, value references, parameters after initialization, refused steps, FMU states
and their serialized form, many instances on many threads, resource locations, GUIDs and
NULL arguments.
"""
import ctypes
import shutil
import struct
import subprocess
import threading
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi2 import fmi2CallbackFunctions

from fmi_driver import ERROR, OK, Driver, InstantiationFailed
from servo_cosim.fmu_src.native_fmus import toolchains
from servo_cosim.scenarios.engine import master

TEST_MODEL = Path(__file__).resolve().parent / "native_test_model"
GUID = "{accumulator-test}"
U, Y, STEPS, GAIN, N_TERMS, WEIGHT = range(6)  # value references: position in Accumulator_VARIABLES

MODEL_DESCRIPTION = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Accumulator" guid="{GUID}" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="Accumulator" canGetAndSetFMUstate="true" canSerializeFMUstate="true"
                canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" initial="exact"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="2" causality="output" variability="continuous" initial="exact"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="gain" valueReference="3" causality="parameter" variability="fixed"><Real start="2.0"/></ScalarVariable>
    <ScalarVariable name="n_terms" valueReference="4" causality="parameter" variability="fixed"><Integer start="2"/></ScalarVariable>
    <ScalarVariable name="weights[1]" valueReference="5" causality="parameter" variability="fixed"><Real start="0.5"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="2" dependencies=""/><Unknown index="3" dependencies=""/></Outputs></ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    """The extracted test FMU: (model description, folder)."""
    folder = tmp_path_factory.mktemp("accumulator")
    generated = folder / "generated"
    generated.mkdir()
    (generated / "Accumulator_glue.c").write_text(toolchains.glue_source("Accumulator", GUID))
    binary = folder / "binaries" / "linux64" / "Accumulator.so"
    binary.parent.mkdir(parents=True)
    toolchains.compile_binary("linux64", "Accumulator", generated, binary, core=TEST_MODEL)
    (folder / "resources").mkdir()
    (folder / "modelDescription.xml").write_text(MODEL_DESCRIPTION)
    return read_model_description(str(folder / "modelDescription.xml")), folder


@pytest.fixture
def driver(fmu):
    instance = Driver(fmu[0], str(fmu[1]), "acc")
    yield instance
    instance.slave.freeInstance()


def started(driver, **parameters):
    """The driver's instance initialized with ``parameters`` (name -> value)."""
    outcome, messages = driver.start(parameters)
    assert outcome == OK, messages
    return driver


def test_the_binary_exports_the_fmi_functions_and_nothing_else(fmu):
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(fmu[1] / "binaries/linux64/Accumulator.so")],
                             capture_output=True, text=True, check=True).stdout.split()
    exported = sorted(s for s in symbols if s.startswith("fmi2"))
    assert len(exported) == 34 and "fmi2DoStep" in exported and "fmi2DeSerializeFMUstate" in exported
    assert not [s for s in symbols if s.startswith(("NATIVE_", "Accumulator", "py_", "uri_", "lifecycle_"))]


def test_a_step_computes_the_cores_value(driver):
    started(driver, gain=3.0)
    driver.ok("setReal", [U], [0.1])
    driver.ok("doStep", 0.0, 1e-3)
    driver.ok("doStep", 1e-3, 1e-3)
    y = 0.0
    for _ in range(2):
        y += 3.0 * 0.1 * 1e-3
    assert driver.ok("getReal", [Y, STEPS]) == [y, 2.0]
    assert driver.ok("getInteger", [N_TERMS]) == [2]


def test_a_call_out_of_order_is_an_error_with_the_state_machine_message(driver):
    outcome, messages, _ = driver.call("doStep", 0.0, 1e-3)
    assert outcome == ERROR
    assert messages == ["fmi2DoStep is not allowed in state Instantiated (allowed in: StepComplete); see the "
                        "FMI 2.0 co-simulation state machine (section 4.2.4)"]
    outcome, messages, _ = driver.call("setReal", [U], [1.0])  # the error state refuses changes
    assert outcome == ERROR and "not allowed in state Error" in messages[0] and "fmi2DoStep" in messages[0]
    driver.ok("reset")
    started(driver)
    driver.ok("doStep", 0.0, 1e-3)


def test_a_value_reference_of_no_variable_or_another_type_is_refused(driver):
    started(driver)
    outcome, messages, _ = driver.call("getReal", [Y, 99])
    assert outcome == ERROR
    assert messages == ["Accumulator 'acc-" + driver.instance_name.split("-")[-1] + "': fmi2GetReal: value "
                        "reference 99 is not a variable of this FMU; see modelDescription.xml"]
    driver.ok("reset")
    started(driver)
    outcome, messages, _ = driver.call("getReal", [N_TERMS])
    assert outcome == ERROR and "value reference 4 (n_terms) is not a Real variable" in messages[0]
    driver.ok("reset")
    started(driver)
    outcome, messages, _ = driver.call("setReal", [Y], [1.0])  # an output cannot be set
    assert outcome == ERROR and "value reference 1 (y) is not a Real variable that can be accessed" in messages[0]


def test_a_parameter_is_settable_only_before_the_end_of_initialization(driver):
    started(driver, gain=4.0)
    outcome, messages, _ = driver.call("setReal", [GAIN], [5.0])
    assert outcome == ERROR
    assert messages[0].endswith("fmi2SetReal: gain is a fixed parameter: set it before fmi2ExitInitializationMode "
                                "(after fmi2Reset to change it)")
    assert driver.ok("getReal", [GAIN]) == [4.0]
    driver.ok("reset")
    driver.ok("enterInitializationMode")
    assert driver.ok("getReal", [GAIN]) == [2.0]  # fmi2Reset: the start values again


def test_an_invalid_parameter_is_refused_at_the_end_of_initialization(driver):
    outcome, messages = driver.start({"gain": -1.0})
    assert outcome == ERROR
    assert messages[0].endswith("fmi2ExitInitializationMode: gain = -1.0 must be a finite number > 0. Set a valid "
                                "value, then fmi2Reset and initialize again")
    assert driver.call("doStep", 0.0, 1e-3)[0] == ERROR


def test_a_refused_step_keeps_the_state_and_a_saved_state_is_the_way_out(driver):
    started(driver)
    driver.ok("setReal", [U], [1.0])
    driver.ok("doStep", 0.0, 0.5)
    saved = driver.ok("getFMUstate")
    outcome, messages, _ = driver.call("doStep", 0.5, 2.0)
    assert outcome == ERROR
    assert messages[0].endswith("fmi2DoStep: at t = 0.5 s, refused and the state kept as it was: communication "
                                "step h = 2.0 s is outside (0, 1.0]")
    assert driver.ok("getReal", [Y, STEPS]) == [1.0, 1.0]
    driver.ok("setFMUstate", saved)
    driver.ok("doStep", 0.5, 0.5)
    assert driver.ok("getReal", [Y, STEPS]) == [2.0, 2.0]
    driver.ok("freeFMUstate", saved)


def test_the_communication_point_must_be_the_instances_time(driver):
    started(driver)
    driver.ok("doStep", 0.0, 1e-3)
    outcome, messages, _ = driver.call("doStep", 0.5, 1e-3)
    assert outcome == ERROR and "communication point 0.5 s is not the instance's time 0.001 s" in messages[0]


def _run(driver, inputs, h=1e-3, t=0.0):
    for u in inputs:
        driver.ok("setReal", [U], [u])
        driver.ok("doStep", t, h)
        t += h
    return driver.ok("getReal", [Y, STEPS]), t


def test_a_restored_state_continues_exactly(driver):
    started(driver, n_terms=3, gain=1.5)
    _, t = _run(driver, [0.3, -0.2, 0.7])
    state = driver.ok("getFMUstate")
    after, _ = _run(driver, [0.1, 0.9], t=t)
    driver.ok("setFMUstate", state)
    again, _ = _run(driver, [0.1, 0.9], t=t)
    assert again == after
    pointer = ctypes.c_void_p(state.value)
    driver.ok("fmi2GetFMUstate", driver.slave.component, ctypes.byref(pointer))  # updated in place
    assert pointer.value == state.value
    driver.ok("setFMUstate", state)
    assert _run(driver, [0.1, 0.9], t=t + 2e-3)[0] != after  # now the state after the two steps
    driver.ok("freeFMUstate", state)


def test_a_serialized_state_restores_in_another_instance(fmu, driver):
    started(driver, n_terms=4, gain=0.5)
    _, t = _run(driver, [0.3, -0.2])
    state = driver.ok("getFMUstate")
    data = driver.ok("serializeFMUstate", state)
    assert data[:8] == b"SCNATIVE" and struct.unpack_from("<I", data, 8)[0] == 1
    after, _ = _run(driver, [0.4], t=t)
    other = Driver(fmu[0], str(fmu[1]), "other")
    try:
        copy = other.ok("deSerializeFMUstate", data)
        other.ok("setFMUstate", copy)
        assert other.ok("getReal", [GAIN]) == [0.5] and other.ok("getInteger", [N_TERMS]) == [4]
        assert _run(other, [0.4], t=t)[0] == after
        other.ok("freeFMUstate", copy)
    finally:
        other.slave.freeInstance()


def _checksummed(data):
    """``data`` with its trailing FNV-1a checksum recomputed (to get past the checksum to a later check)."""
    body = bytearray(data[:-8])
    value = 0xcbf29ce484222325
    for byte in body:
        value = ((value ^ byte) * 0x100000001b3) % 2**64
    return bytes(body) + struct.pack("<Q", value)


@pytest.mark.parametrize("damage, message", [
    (lambda d: b"not a state at all", "not a serialized state of a servo-cosim native FMU"),
    (lambda d: d[:-9], "do not fit this build of Accumulator"),
    (lambda d: d[:200] + bytes([d[200] ^ 1]) + d[201:], "checksum does not match"),
    (lambda d: _checksummed(d[:8] + struct.pack("<I", 7) + d[12:]), "layout version 7; this FMU reads version 1"),
    (lambda d: _checksummed(d[:16] + b"FrictionJoint".ljust(64, b"\0") + d[80:]),
     "a state of FrictionJoint, not of Accumulator"),
    (lambda d: _checksummed(d[:96] + struct.pack("<i", 9) + d[100:]), "none of Instantiated .. Terminated"),
    (lambda d: _checksummed(d[:128] + struct.pack("<d", float("nan")) + d[136:]), "is not a finite number"),
])
def test_a_foreign_or_damaged_serialized_state_is_refused(driver, damage, message):
    started(driver)
    _run(driver, [0.5])
    state = driver.ok("getFMUstate")
    data = driver.ok("serializeFMUstate", state)
    before = driver.ok("getReal", [Y, STEPS])
    outcome, messages, _ = driver.call("deSerializeFMUstate", damage(data))
    assert outcome == ERROR and message in messages[0], messages
    assert driver.ok("getReal", [Y, STEPS]) == before


def test_a_state_the_core_refuses_leaves_the_instance_unchanged(driver):
    started(driver)
    _run(driver, [0.5, 0.5])
    state = driver.ok("getFMUstate")
    data = bytearray(driver.ok("serializeFMUstate", state))
    offset = len(data) - 8 - 8  # the core state's last value: the step count
    data[offset:offset + 8] = struct.pack("<d", -3.0)
    bad = driver.ok("deSerializeFMUstate", _checksummed(bytes(data)))
    outcome, messages, _ = driver.call("setFMUstate", bad)
    assert outcome == ERROR
    assert messages[0].endswith("fmi2SetFMUstate: the state does not fit this instance (the step count -3 is "
                                "negative); nothing was changed")
    driver.ok("setFMUstate", state)  # a good state is still the way out
    assert driver.ok("getReal", [STEPS]) == [2.0]


def test_a_pointer_that_is_no_live_state_is_refused(driver):
    started(driver)
    stranger = ctypes.create_string_buffer(256)
    outcome, messages, _ = driver.call("fmi2SetFMUstate", driver.slave.component, ctypes.cast(stranger, ctypes.c_void_p))
    assert outcome == ERROR and "not a live state of this instance" in messages[0]


def test_null_arrays_are_refused_not_dereferenced(driver):
    started(driver)
    outcome, messages, _ = driver.call("fmi2GetReal", driver.slave.component, None, 3, None)
    assert outcome == ERROR and messages == ["fmi2GetReal: nvr = 3 but the value reference array is NULL"]
    driver.ok("reset")
    started(driver)
    outcome, messages, _ = driver.call("fmi2GetFMUstate", driver.slave.component, None)
    assert outcome == ERROR and "the pointer for the state is NULL" in messages[0]


def test_many_instances_on_many_threads_compute_what_one_does(fmu):
    inputs = {k: [0.001 * k * (i % 7 - 3) for i in range(400)] for k in range(8)}
    alone = {}
    for k, values in inputs.items():
        d = started(Driver(fmu[0], str(fmu[1]), f"seq{k}"))
        alone[k] = _run(d, values)[0]
        d.slave.freeInstance()
    results, errors = {}, []

    def work(k):
        try:  # each thread its own instance, made and stepped there
            slave = _Slave(fmu, f"thread{k}")
            results[k] = slave.run(inputs[k])
            slave.free()
        except Exception as error:  # reported below, in the test's thread
            errors.append(error)

    threads = [threading.Thread(target=work, args=(k,)) for k in inputs]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors and results == alone


class _Slave:
    """A raw ctypes instance (fmpy's logger proxy is one per process, so threads bypass fmi_driver)."""

    def __init__(self, fmu, name):
        self.lib = ctypes.CDLL(str(fmu[1] / "binaries/linux64/Accumulator.so"))
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = master._process_callbacks().logger
        lib = self.lib
        lib.fmi2Instantiate.restype = ctypes.c_void_p
        lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                            ctypes.c_int, ctypes.c_double]
        for function in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2FreeInstance"):
            getattr(lib, function).argtypes = [ctypes.c_void_p]
        self.c = lib.fmi2Instantiate(name.encode(), 1, GUID.encode(), (fmu[1] / "resources").as_uri().encode(),
                                     ctypes.byref(self.callbacks), 0, 0)
        assert self.c
        assert lib.fmi2SetupExperiment(self.c, 0, 0.0, 0.0, 0, 0.0) == 0
        assert lib.fmi2EnterInitializationMode(self.c) == 0 and lib.fmi2ExitInitializationMode(self.c) == 0

    def run(self, inputs, h=1e-3):
        vr, value, out = (ctypes.c_uint * 1)(U), (ctypes.c_double * 1)(), (ctypes.c_double * 2)()
        t = 0.0
        for u in inputs:
            value[0] = u
            assert self.lib.fmi2SetReal(ctypes.c_void_p(self.c), vr, ctypes.c_size_t(1), value) == 0
            assert self.lib.fmi2DoStep(self.c, t, h, 1) == 0
            t += h
        assert self.lib.fmi2GetReal(ctypes.c_void_p(self.c), (ctypes.c_uint * 2)(Y, STEPS), ctypes.c_size_t(2), out) == 0
        return list(out)

    def free(self):
        self.lib.fmi2FreeInstance(self.c)


@pytest.mark.parametrize("form", ["file:{path}", "file://{path}", "file://localhost{path}", "FILE://{path}/",
                                  "file://{encoded}"])
def test_every_file_uri_form_is_accepted(fmu, tmp_path, form):
    folder = tmp_path / "a folder with %, é and #"
    folder.mkdir()
    path = str(folder)
    location = form.format(path=path, encoded=folder.as_uri()[len("file://"):])
    if "%" in path and form != "file://{encoded}":
        location = form.format(path=path.replace("%", "%25").replace("#", "%23"), encoded="")
    d = Driver(fmu[0], str(fmu[1]), "uri", resource_location=location)
    started(d)
    d.slave.freeInstance()


@pytest.mark.parametrize("location, message", [
    ("http://example.com/resources", "is not a file URI"),
    ("file://otherhost/resources", "names another host"),
    ("file:///tmp/bad%zzname", "malformed percent-encoding"),
    ("file:relative/resources", "has no absolute path"),
])
def test_a_bad_resource_location_is_refused_with_the_reason(fmu, location, message):
    with pytest.raises(InstantiationFailed) as failure:
        Driver(fmu[0], str(fmu[1]), "uri", resource_location=location)
    assert any(message in text for _, text in failure.value.messages)


def test_another_builds_guid_is_refused(fmu):
    with pytest.raises(InstantiationFailed) as failure:
        Driver(fmu[0], str(fmu[1]), "guid", resource_location=(fmu[1] / "resources").as_uri(), guid="{other}")
    assert any("the modelDescription.xml the host read is not the one this binary was built with" in text
               for _, text in failure.value.messages)


@pytest.mark.skipif(shutil.which("x86_64-w64-mingw32-gcc") is None, reason="MinGW-w64 (x86_64-w64-mingw32-gcc) "
                    "is not installed: apt-get install gcc-mingw-w64-x86-64")
def test_the_win64_dll_needs_only_the_c_runtime(tmp_path):
    generated = tmp_path / "generated"
    generated.mkdir()
    (generated / "Accumulator_glue.c").write_text(toolchains.glue_source("Accumulator", GUID))
    dll = tmp_path / "Accumulator.dll"
    toolchains.compile_binary("win64", "Accumulator", generated, dll, core=TEST_MODEL)
    table = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(dll)], capture_output=True, text=True,
                           check=True).stdout
    imported = sorted(line.split(":")[1].strip() for line in table.splitlines() if "DLL Name" in line)
    assert imported == ["KERNEL32.dll", "msvcrt.dll"]
    assert table.count("fmi2") >= 34


def test_a_state_updated_in_place_takes_another_length(driver):
    started(driver, n_terms=2)
    _, t = _run(driver, [0.5])
    state = driver.ok("getFMUstate")
    driver.ok("reset")
    started(driver, n_terms=4, gain=3.0)
    _, t = _run(driver, [0.25, 0.25])
    pointer = ctypes.c_void_p(state.value)
    driver.ok("fmi2GetFMUstate", driver.slave.component, ctypes.byref(pointer))
    assert pointer.value == state.value
    after, _ = _run(driver, [1.0], t=t)
    driver.ok("setFMUstate", state)
    assert driver.ok("getInteger", [N_TERMS]) == [4] and _run(driver, [1.0], t=t)[0] == after
    # the header, the variables (56 bytes: 32 of parameters, 8 of inputs, 16 of outputs), 4 core values, the checksum
    assert len(driver.ok("serializeFMUstate", state)) == 128 + 56 + 4 * 8 + 8
