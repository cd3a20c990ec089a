"""The native layer's hot path (fmu_src/native/hot_path.c): the same answers as pythonfmu's path.

A servo-cosim FMU keeps the Real inputs a host sets and the Real outputs it
reads in C, and its fmi2DoStep calls only the slave's do_step. The witness
is the same FMU with the hot path switched off (``SERVO_COSIM_HOT_PATH=0``:
every call goes to pythonfmu, as before the hot path existed): the same call
sequences give the same statuses, values (bit for bit) and messages. The
in-process tests also check that the hot path is really taken, and that a
Python exception and pythonfmu's step record come out as pythonfmu gives them.
"""
import ctypes
import gc
import math
import random
import shutil
import sys
import tempfile
from ctypes import CFUNCTYPE, c_char_p, c_int, c_void_p
from pathlib import Path

import pytest

if not sys.platform.startswith("linux") or shutil.which("gcc") is None:
    pytest.skip("the native layer and the C host need linux64 and gcc", allow_module_level=True)

from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE,  # noqa: E402
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)

import fmi_fuzz  # noqa: E402
from script_host import compile_host, run_script  # noqa: E402

SWITCH = "SERVO_COSIM_HOT_PATH"
H = 1e-3


# -- through the plain C host: the same output line for line -----------------------------------------
@pytest.fixture(scope="module")
def targets(extracted_fmus):
    """(C host, fuzz targets with sample states) of the three FMUs."""
    scratch = Path(tempfile.mkdtemp(prefix="hot_path_"))
    host = compile_host(scratch)
    found = [fmi_fuzz.Target(index, name, Path(folder), md.guid, len(md.modelVariables))
             for index, (name, (md, folder)) in enumerate(extracted_fmus.items())]
    fmi_fuzz.sample_states(host, found)
    yield host, found
    shutil.rmtree(scratch, ignore_errors=True)


def both_ways(host, lines, monkeypatch):
    """stdout of the C host running ``lines`` with the hot path, and without it."""
    monkeypatch.delenv(SWITCH, raising=False)
    hot = run_script(host, lines)
    monkeypatch.setenv(SWITCH, "0")
    cold = run_script(host, lines)
    monkeypatch.delenv(SWITCH)
    assert hot.returncode == 0 and cold.returncode == 0
    return hot, cold


def loop_lines(target, md_inputs, md_outputs, rng):
    """A host's stepping: inputs set (some twice), outputs read before and after each step, some twice."""
    location = Path(target.folder, "resources").as_uri()
    lines = [f"use {target.index}", f"new loop {target.guid} {location}", "setup 0.0 -", "enter", "exit"]
    lines += [f"getr {vr}" for vr in md_inputs + md_outputs]
    for k in range(200):
        for vr in md_inputs:
            lines += [f"setr {vr} {rng.uniform(-1.0, 1.0)!r}"] * rng.choice([1, 1, 2])
            if rng.random() < 0.3:
                lines.append(f"getr {vr}")
        if rng.random() < 0.3:
            lines += [f"getr {vr}" for vr in md_outputs]
        lines.append(f"step {k * H!r} {H!r}")
        lines += [f"getr {vr}" for vr in md_outputs] * rng.choice([1, 1, 2])
        if k == 120:
            lines += ["get 0", "save 0", f"step {(k + 1) * H!r} {H!r}", "set 0"]
    lines += ["terminate", *(f"getr {vr}" for vr in md_outputs), "reset", "setup 0.0 -", "enter", "exit",
              *(f"getr {vr}" for vr in md_inputs + md_outputs), f"step 0.0 {H!r}",
              *(f"getr {vr}" for vr in md_outputs), "free"]
    return lines


def test_a_stepping_host_sees_the_same(targets, extracted_fmus, monkeypatch):
    host, found = targets
    rng = random.Random(28)
    lines = [f"load {t.name} {t.folder}" for t in found]
    for target in found:
        md = extracted_fmus[target.name][0]
        ports = {c: [v.valueReference for v in md.modelVariables if v.causality == c and v.type == "Real"]
                 for c in ("input", "output")}
        lines += loop_lines(target, ports["input"], ports["output"], rng)
    hot, cold = both_ways(host, lines, monkeypatch)
    assert hot.stdout == cold.stdout
    steps = [call for call in hot.by_command("step")]
    assert len(steps) > 600 and all(call.status == "OK" for call in steps)


def stepping_lines(target, ports, rng, n_calls=120):
    """Random calls of an initialized instance: mostly its inputs, outputs and steps, values of every kind."""
    location = Path(target.folder, "resources").as_uri()
    start = ["setup 0.0 -", "enter", "exit"]
    lines = [f"use {target.index}", f"new r {target.guid} {location}", *start]
    time, saved = 0.0, None
    for _ in range(n_calls):
        kind = rng.random()
        mistake = rng.random() < 0.03  # a call that puts the instance in the error state (until set 0 or reset)
        vr = rng.randrange(target.n_variables + 2) if mistake else rng.choice(ports["input"] + ports["output"])
        if kind < 0.3 and ports["input"]:
            value = rng.choice(fmi_fuzz.REALS) if mistake else rng.uniform(-1.0, 1.0)
            lines.append(f"setr {vr if mistake else rng.choice(ports['input'])} {value!r}")
        elif kind < 0.6:
            lines.append(f"getr {vr}")
        elif kind < 0.9:
            t = time + H if mistake else time
            lines.append(f"step {t!r} {H!r}")
            time = t + H if t == time else time
        elif kind < 0.93:
            lines += ["get 0", "save 0"]
            saved = time
        elif kind < 0.97 and saved is not None:
            lines.append("set 0")
            time = saved
        else:
            lines += ["reset", *start]
            time = 0.0
    return lines + ["free"]


def test_random_call_sequences_see_the_same(targets, extracted_fmus, monkeypatch):
    host, found = targets
    rng = random.Random(2028)
    all_states = [s for t in found for s in t.states]
    lines = [f"load {t.name} {t.folder}" for t in found]
    for number in range(300):  # the fuzz's cases: call order, locations, damaged states
        target = rng.choice(found)
        lines += [f"case {number}", f"use {target.index}", *fmi_fuzz.case_lines(target, rng, all_states)]
    for number in range(60):  # the stepping states, where the hot path works
        target = rng.choice(found)
        md = extracted_fmus[target.name][0]
        ports = {c: [v.valueReference for v in md.modelVariables if v.causality == c and v.type == "Real"]
                 for c in ("input", "output")}
        lines += [f"case {300 + number}", *stepping_lines(target, ports, rng)]
    hot, cold = both_ways(host, lines, monkeypatch)
    assert hot.stdout == cold.stdout
    statuses = {command: [call.status for call in hot.by_command(command)] for command in ("step", "getr", "setr")}
    assert all(s.count("OK") > 500 and "Error" in s for s in statuses.values()), statuses  # both kinds reached


# -- in this process (fmpy): the hot path is taken, and its rare answers --------------------------------
MESSAGES = []  # (instance, status, category, text)
_LOGGER = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p, c_char_p)(
    lambda env, instance, status, category, fmt, text: MESSAGES.append(
        (instance.decode(), status, (category or b"").decode(), (text or b"").decode())))


def callbacks():
    """fmi2CallbackFunctions whose logger appends to MESSAGES (the layer passes "%s", text)."""
    functions = fmi2CallbackFunctions()
    functions.logger = fmi2CallbackLoggerTYPE(ctypes.cast(_LOGGER, c_void_p).value)
    functions.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    functions.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return functions


def messages_of(name):
    """(status, category, text) logged for instance ``name``, its name in the text replaced by NAME."""
    return [(s, c, t.replace(f"'{name}'", "'NAME'")) for n, s, c, t in MESSAGES if n == name]


def open_fmu(extracted_fmus, model, name, hot, monkeypatch):
    """An initialized instance of ``model`` through fmpy, with or without the hot path."""
    md, folder = extracted_fmus[model]
    if hot:
        monkeypatch.delenv(SWITCH, raising=False)
    else:
        monkeypatch.setenv(SWITCH, "0")
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=model, instanceName=name)
    fmu.instantiate(callbacks=callbacks(), loggingOn=True)  # the switch holds until the test ends (fmi2Reset)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return fmu, vr


def slave_named(name):
    """The FMU's Python slave object of instance ``name`` (the host's interpreter runs it)."""
    gc.collect()  # a slave that pythonfmu's fmi2Reset replaced, kept only by a cycle (count_accessor_calls)
    found = [o for o in gc.get_objects()
             if hasattr(type(o), "take_hot_path") and getattr(o, "instance_name", None) == name]
    assert len(found) == 1
    return found[0]


def status_of(call, *args):
    try:
        call(*args)
    except FMICallException as error:
        return error.status
    return 0


def count_accessor_calls(slave):
    """Wrap the slave's set_real / get_real (what pythonfmu calls by name) to count their calls."""
    counts = {"set_real": 0, "get_real": 0}
    for method in counts:
        def counted(*args, _method=method, _real=getattr(slave, method)):
            counts[_method] += 1
            return _real(*args)
        setattr(slave, method, counted)
    return counts


@pytest.mark.parametrize("hot", [True, False])
def test_the_hot_path_keeps_the_steps_calls_out_of_pythons_accessors(extracted_fmus, monkeypatch, hot):
    name = f"taken_{hot}"
    fmu, vr = open_fmu(extracted_fmus, "FuzzyFrictionController", name, hot, monkeypatch)
    try:
        inputs = [vr[n] for n in ("q_ref", "qd_ref", "qdd_ref", "q", "qd")]
        for round_ in range(2):  # after fmi2Reset pythonfmu makes a new slave: it gets a hot path too
            counts = count_accessor_calls(slave_named(name))
            for k in range(20):
                fmu.setReal(inputs, [0.1, 0.0, 0.0, 0.05, 0.0])
                fmu.doStep(k * H, H)
                tau = fmu.getReal([vr["tau"], vr["q_ref"]])
            assert tau[1] == 0.1
            assert counts == ({"set_real": 0, "get_real": 0} if hot else {"set_real": 20, "get_real": 20})
            fmu.reset()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        # a parameter or an unknown value reference goes to pythonfmu, as before
        counts = count_accessor_calls(slave_named(name))
        assert status_of(fmu.setReal, [vr["K"]], [1.0]) == 3 and status_of(fmu.getReal, [10**6]) == 3
        assert counts == {"set_real": 1, "get_real": 1}
    finally:
        fmu.freeInstance()


@pytest.mark.parametrize("log_first", [False, True])
def test_an_exception_in_do_step_is_fatal_as_pythonfmu_reports_it(extracted_fmus, monkeypatch, log_first):
    seen = {}
    for hot in (True, False):
        name = f"raises_{hot}_{log_first}"
        fmu, vr = open_fmu(extracted_fmus, "FrictionJoint", name, hot, monkeypatch)
        slave = slave_named(name)

        def exploding(h, _slave=slave):
            if log_first:
                _slave.log("about to fail")
            raise RuntimeError("core exploded")
        slave.core.step = exploding
        fmu.setReal([vr["tau"]], [1.0])
        status = status_of(fmu.doStep, 0.0, H)
        after = status_of(fmu.getReal, [vr["q"]])
        seen[hot] = (status, after, messages_of(name))
        fmu.freeInstance()  # safe after fmi2Fatal
    assert seen[True] == seen[False]
    status, after, messages = seen[True]
    assert status == 4 and after == 4
    if log_first:
        assert messages[0][2] == "about to fail"
    fatal = messages[int(log_first)]
    assert fatal[:2] == (4, "") and fatal[2].startswith("Fatal py exception encountered: [doStep] PyObject_CallMethod")
    # pythonfmu passes the messages on first, through this host's Python logger, which clears the exception
    assert fatal[2].endswith("unknown error" if log_first else "RuntimeError('core exploded')")


def test_pythonfmus_record_of_the_steps_is_kept(extracted_fmus, monkeypatch):
    seen = {}
    for hot in (True, False):
        fmu, vr = open_fmu(extracted_fmus, "ReferenceTrajectory", f"record_{hot}", hot, monkeypatch)
        record = [(fmu.getRealStatus(2), fmu.getBooleanStatus(3))]
        for k in range(3):
            fmu.doStep(k * H, H)
            record.append((fmu.getRealStatus(2), fmu.getBooleanStatus(3)))
        fmu.reset()  # pythonfmu keeps its record over a reset
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        record.append((fmu.getRealStatus(2), fmu.getBooleanStatus(3)))
        record.append(status_of(fmu.getRealStatus, 0))  # another kind: pythonfmu answers it
        fmu.freeInstance()
        seen[hot] = record
    assert seen[True][1:] == seen[False][1:]
    assert math.isnan(seen[True][0][0]) and math.isnan(seen[False][0][0])
    assert seen[True][3][0] == pytest.approx(3 * H, abs=1e-15)
