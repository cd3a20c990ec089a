"""The FMUs never crash or mislead their host, through fmpy and through a plain C host.

* Resource locations: every form FMI 2.0 allows is accepted and decoded; any
  other is a NULL from fmi2Instantiate with one logged message, never a signal.
* The GUID: a GUID other than the build's is refused, also one the host read
  from an edited modelDescription.xml.
* The FMI 2.0 call sequence: a call out of order, a communication point that is
  not the instance's time, a start time that is not finite, a second terminate
  are fmi2Error with a message naming the call and the state, never fmi2Fatal.
* Namespaces: two builds of one FMU, and a host with modules of the same names,
  run side by side in one process, each running its own code; a broken
  ``core_slave.py`` in one FMU fails that FMU; a copy of an FMU whose Python
  code was edited in place (same GUID, same module names) is refused next to
  the other code, in either order, with a message naming both folders.
* A damaged pythonfmu binary is refused, not mapped (no SIGBUS).
* Handles: a freed instance, freed again or called, and a handle the FMU never
  issued are fmi2Error (with a message through the freed instance's logger,
  or on stderr), never a crash.

The C host is ``tests/c_host/script_host.c`` (see ``tests/script_host.py``);
fmpy runs in this process, or in a fresh one where the test is about what a
process has imported.
"""
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from urllib.parse import quote

import pytest

from servo_cosim import build_fmus
from fmi_driver import ERROR, OK, Driver, InstantiationFailed
from script_host import compile_host, guid_of, run_script

if not sys.platform.startswith("linux") or shutil.which("gcc") is None:
    pytest.skip("the native layer and the C host need linux64 and gcc", allow_module_level=True)

H = 1e-3
ODD_FOLDER = "x (1)+,é"  # fmpy percent-encodes '(', '+', ',' and non-ASCII letters


@pytest.fixture(scope="module")
def fmus(extracted_fmus):
    return extracted_fmus


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    return compile_host(tmp_path_factory.mktemp("script_host"))


@pytest.fixture(scope="module")
def odd(fmus, tmp_path_factory):
    """name -> (model description, folder) of the FMUs extracted under a folder named ODD_FOLDER."""
    root = tmp_path_factory.mktemp("odd") / ODD_FOLDER
    out = {}
    for name, (md, folder) in fmus.items():
        target = root / name
        shutil.copytree(folder, target)
        out[name] = (md, target)
    return out


def resources(folder):
    return str(Path(folder) / "resources")


def load_lines(name, folder):
    return [f"load {name} {folder}"]


# -- resource locations ----------------------------------------------------------------------------
def good_locations(folder):
    path = resources(folder)
    encoded = quote(path)
    return {
        "fmpy's URI": Path(path).as_uri(),
        "file:/": "file:" + encoded,
        "file://localhost/": "file://localhost" + encoded,
        "a trailing slash": Path(path).as_uri() + "/",
        "upper- and lower-case hex": "file://" + encoded.replace("%2C", "%2c"),
        "FILE: in capitals": "FILE://" + encoded,
    }


def bad_locations(folder, scratch):
    """name -> (location, fragment of the one message)."""
    path = resources(folder)
    no_slave_module = scratch / "no_slavemodule" / "resources"
    shutil.copytree(path, no_slave_module)
    (no_slave_module / "slavemodule.txt").unlink()
    no_module = scratch / "no_module" / "resources"
    shutil.copytree(path, no_module)
    module = (no_module / "slavemodule.txt").read_text().strip()
    (no_module / f"{module}.py").unlink()
    empty = scratch / "empty_slavemodule" / "resources"
    shutil.copytree(path, empty)
    (empty / "slavemodule.txt").write_text("\n")
    literal = scratch / "a%20b" / "resources"
    shutil.copytree(path, literal)
    return {
        "empty": ("", "not a file URI"),
        "a plain path": (path, "not a file URI"),
        "http": ("http://example.com/resources", "not a file URI"),
        "another host": ("file://example.com" + quote(path), "names another host"),
        "no absolute path": ("file:resources", "no absolute path"),
        "a bad escape": ("file://" + quote(path) + "%zz", "malformed percent-encoding"),
        "a cut escape": ("file://" + quote(path) + "%4", "malformed percent-encoding"),
        "an encoded NUL": ("file://" + quote(path) + "%00", "NUL"),
        "a query": ("file://" + quote(path) + "?x=1", "query or fragment"),
        "not UTF-8": ("file:///tmp/%ff/resources", "not valid UTF-8"),
        "a missing folder": (Path(path + "_gone").as_uri(), "does not exist"),
        "a file, not a folder": (Path(path, "slavemodule.txt").as_uri(), "is not a folder"),
        "no slavemodule.txt": (no_slave_module.as_uri(), "slavemodule.txt is missing"),
        "no slave module": (no_module.as_uri(), "slave module"),
        "an empty slavemodule.txt": (empty.as_uri(), "does not name a Python module"),
        "a literal %20 in a folder name": (literal.as_uri(), "pythonfmu's binary would rewrite"),
    }


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_every_resource_location_form_is_accepted_through_fmpy(odd, name):
    md, folder = odd[name]
    for form, location in good_locations(folder).items():
        d = Driver(md, str(folder), resource_location=location)
        assert d.start()[0] == OK, form
        assert d.call("doStep", 0.0, H)[0] == OK, form
        d.free()


def test_every_resource_location_form_is_accepted_through_the_c_host(odd, host):
    lines = []
    for name, (md, folder) in odd.items():
        lines += load_lines(name, folder)
        for location in good_locations(folder).values():
            lines += [f"new a {md.guid} {location}", "setup 0 -", "enter", "exit", f"step 0 {H}", "free"]
    run = run_script(host, lines)
    assert run.returncode == 0, run.stdout[-2000:]
    news = run.by_command("new")
    assert len(news) == 6 * len(odd) and all(call.status == "ok" for call in news), run.stdout[-2000:]
    assert all(call.status == "OK" for call in run.by_command("step"))


def test_an_unusable_resource_location_is_one_message_and_null_through_fmpy(fmus, tmp_path):
    md, folder = fmus["FrictionJoint"]
    for case, (location, fragment) in bad_locations(folder, tmp_path).items():
        with pytest.raises(InstantiationFailed) as failure:
            Driver(md, str(folder), resource_location=location)
        messages = failure.value.messages
        assert len(messages) == 1 and messages[0][0] == 3 and fragment in messages[0][1], (case, messages)


def test_an_unusable_resource_location_is_one_message_and_null_through_the_c_host(fmus, host, tmp_path):
    md, folder = fmus["FrictionJoint"]
    cases = bad_locations(folder, tmp_path)
    lines = load_lines("FrictionJoint", folder) + [f"new a {md.guid} {location}" for location, _ in cases.values()]
    run = run_script(host, lines)
    assert run.returncode == 0, run.stdout[-2000:]
    news = run.by_command("new")
    assert len(news) == len(cases)
    for (case, (_, fragment)), call in zip(cases.items(), news):
        assert call.status == "null" and len(call.messages) == 1, (case, call)
        assert call.messages[0][0] == "Error" and fragment in call.messages[0][1], (case, call)


# -- GUID ---------------------------------------------------------------------------------------------
@pytest.fixture
def edited_guid(fmus, tmp_path):
    """(model description, folder) of FrictionJoint whose modelDescription.xml has another GUID."""
    from fmpy import read_model_description
    _, folder = fmus["FrictionJoint"]
    target = tmp_path / "edited"
    shutil.copytree(folder, target)
    description = target / "modelDescription.xml"
    guid = guid_of(target)
    description.write_text(description.read_text().replace(guid, "{00000000-1111-2222-3333-444444444444}"))
    return read_model_description(str(target)), target


def test_a_wrong_guid_is_refused_through_fmpy(fmus, edited_guid):
    md, folder = fmus["FrictionJoint"]
    with pytest.raises(InstantiationFailed) as failure:
        Driver(md, str(folder), resource_location=Path(resources(folder)).as_uri(), guid="not-the-guid")
    assert any("GUID 'not-the-guid'" in text for _, text in failure.value.messages)
    md, folder = edited_guid
    with pytest.raises(InstantiationFailed) as failure:
        Driver(md, str(folder), resource_location=Path(resources(folder)).as_uri())
    assert any("{00000000-1111-2222-3333-444444444444}" in text and "another build" in text
               for _, text in failure.value.messages)


def test_a_wrong_guid_is_refused_through_the_c_host(fmus, edited_guid, host):
    md, folder = fmus["FrictionJoint"]
    edited_md, edited_folder = edited_guid
    run = run_script(host, load_lines("FrictionJoint", folder) + [
        f"new a not-the-guid {Path(resources(folder)).as_uri()}",
        f"new a {edited_md.guid} {Path(resources(edited_folder)).as_uri()}",
        f"new a {md.guid} {Path(resources(folder)).as_uri()}"])
    first, second, third = run.by_command("new")
    assert first.status == second.status == "null" and third.status == "ok", run.stdout
    assert "GUID 'not-the-guid'" in first.texts[0] and edited_md.guid in second.texts[0]


# -- the call sequence --------------------------------------------------------------------------------
# name -> (script after "new", fragment of the last call's message); fmpy runs the same calls
CALL_ORDER = {
    "doStep at NaN": (["setup 0 -", "enter", "exit", f"step nan {H}"], "communication point nan s"),
    "doStep at inf": (["setup 0 -", "enter", "exit", f"step inf {H}"], "communication point inf s"),
    "doStep before the start": (["setup 0 -", "enter", "exit", f"step -{H} {H}"], "is not the instance's time 0 s"),
    "doStep jumped": (["setup 0 -", "enter", "exit", f"step 0 {H}", f"step 123 {H}"],
                      "communication point 123 s is not the instance's time 0.001"),
    "doStep repeated": (["setup 0 -", "enter", "exit", f"step 0 {H}", f"step 0 {H}"], "is not the instance's time"),
    "doStep before initialization": (["setup 0 -", f"step 0 {H}"], "fmi2DoStep is not allowed in state Instantiated"),
    "setupExperiment after initialization": (["setup 0 -", "enter", "exit", "setup 0 -"],
                                             "fmi2SetupExperiment is not allowed in state StepComplete"),
    "setupExperiment in initialization mode": (["setup 0 -", "enter", "setup 0 -"],
                                               "fmi2SetupExperiment is not allowed in state InitializationMode"),
    "enterInitializationMode after initialization": (["setup 0 -", "enter", "exit", "enter"],
                                                     "fmi2EnterInitializationMode is not allowed in state StepComplete"),
    "exitInitializationMode twice": (["setup 0 -", "enter", "exit", "exit"],
                                     "fmi2ExitInitializationMode is not allowed in state StepComplete"),
    "terminate twice": (["setup 0 -", "enter", "exit", "terminate", "terminate"],
                        "fmi2Terminate is not allowed in state Terminated"),
    "terminate before initialization": (["setup 0 -", "terminate"], "fmi2Terminate is not allowed in state Instantiated"),
    "doStep after terminate": (["setup 0 -", "enter", "exit", "terminate", f"step 0 {H}"],
                               "fmi2DoStep is not allowed in state Terminated"),
    "a NaN start time": (["setup nan -"], "start time nan s is not finite"),
    "an infinite start time": (["setup inf -"], "start time inf s is not finite"),
    "an infinite stop time": (["setup 0 inf"], "stop time inf s is not finite"),
    "a stop before the start": (["setup 1 0.5"], "before the start time"),
}


def fmpy_call(d, line):
    """One script line through the fmpy driver."""
    command, *args = line.split()
    values = [float(a) for a in args if a != "-"]
    if command == "setup":
        stop = None if args[1] == "-" else float(args[1])
        return d.call("setupExperiment", None, values[0], stop)
    if command == "step":
        return d.call("doStep", *values)
    return d.call({"enter": "enterInitializationMode", "exit": "exitInitializationMode",
                   "terminate": "terminate", "reset": "reset"}[command])


@pytest.mark.parametrize("case", list(CALL_ORDER))
def test_a_call_out_of_order_is_an_error_naming_it_through_fmpy(fmus, case):
    script, fragment = CALL_ORDER[case]
    for name in build_fmus.FMUS:
        md, folder = fmus[name]
        d = Driver(md, str(folder))
        outcomes = [fmpy_call(d, line) for line in script]
        assert [o for o, _, _ in outcomes[:-1]] == [OK] * (len(script) - 1), (name, outcomes)
        outcome, messages, _ = outcomes[-1]
        assert outcome == ERROR and any(fragment in m for m in messages), (name, messages)
        d.call("reset")
        assert d.start()[0] == OK  # reset leaves the error state
        d.free()


def test_calls_out_of_order_are_errors_naming_them_through_the_c_host(fmus, host):
    lines = []
    for name, (md, folder) in fmus.items():
        lines += load_lines(name, folder)
        for script, _ in CALL_ORDER.values():
            lines += [f"new a {md.guid} {Path(resources(folder)).as_uri()}", *script, "free"]
    run = run_script(host, lines)
    assert run.returncode == 0, run.stdout[-3000:]
    calls = iter(run.calls)
    for name in fmus:
        assert next(calls).command == "load"
        for case, (script, fragment) in CALL_ORDER.items():
            assert next(calls).status == "ok"
            results = [next(calls) for _ in script]
            assert [c.status for c in results[:-1]] == ["OK"] * (len(script) - 1), (name, case, results)
            assert results[-1].status == "Error" and any(fragment in t for t in results[-1].texts), (name, case, results)
            assert next(calls).command == "free"


def test_a_jumped_step_leaves_the_reference_where_it_was(fmus):
    md, folder = fmus["ReferenceTrajectory"]
    d = Driver(md, str(folder))
    assert d.start()[0] == OK
    d.ok("doStep", 0.0, H)
    before = d.outputs()
    assert d.call("doStep", 123.0, H)[0] == ERROR
    assert d.outputs() == before  # not q_ref of 0.002 s reported as 123.001 s
    d.free()


def test_a_non_finite_start_time_after_initialization_never_leads_to_fatal(fmus, host):
    md, folder = fmus["ReferenceTrajectory"]
    d = Driver(md, str(folder))
    assert d.start(start_time=1.0)[0] == OK
    d.ok("doStep", 1.0, H)
    saved = d.ok("getFMUstate")
    for start in (math.nan, math.inf):
        assert d.call("setupExperiment", None, start)[0] == ERROR
        d.ok("setFMUstate", saved)  # raises UnexpectedStatus on Fatal
    d.ok("doStep", 1.0 + H, H)
    d.free()
    location = Path(resources(folder)).as_uri()
    run = run_script(host, load_lines("ReferenceTrajectory", folder) + [
        f"new a {md.guid} {location}", "setup 1 -", "enter", "exit", f"step 1 {H}", "get 0",
        "setup nan -", "set 0", "setup inf -", "set 0", f"step {1 + H!r} {H}"])
    statuses = [call.status for call in run.calls[2:]]
    assert statuses == ["OK", "OK", "OK", "OK", "OK", "Error", "OK", "Error", "OK", "OK"], run.stdout


# -- handles a host misuses ---------------------------------------------------------------------------
FREED_CALLS = ["step 0.001 0.001", "getr 0", "setr 0 1.0", "geti 0", "get 0", "save 0", "terminate", "reset",
               "setup 0 -"]


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
@pytest.mark.parametrize("name", build_fmus.FMUS)
def test_a_freed_instance_called_or_freed_again_is_an_error_not_a_crash(request, host, name, kind):
    md, folder = request.getfixturevalue("fmus" if kind == "pythonfmu" else "native_extracted")[name]
    run = run_script(host, load_lines(name, folder) + [
        f"new a {md.guid} {Path(resources(folder)).as_uri()}", "setup 0 -", "enter", "exit", f"step 0 {H}",
        "drop", *FREED_CALLS, "free", f"new b {md.guid} {Path(resources(folder)).as_uri()}", "setup 0 -"])
    assert run.returncode == 0, run.stdout[-3000:]  # before: SIGSEGV, or glibc's abort on the double free
    after = run.calls[run.calls.index(run.by_command("drop")[0]) + 1:]
    refused, freed_again, again, setup = after[:len(FREED_CALLS)], after[-3], after[-2], after[-1]
    assert [c.status for c in refused] == ["Error"] * len(FREED_CALLS), run.stdout[-3000:]
    assert all(any("'a' was freed with fmi2FreeInstance already" in t for t in c.texts) for c in refused)
    assert freed_again.command == "free" and any("freed with fmi2FreeInstance already" in t
                                                 for t in freed_again.texts), run.stdout[-3000:]
    assert again.status == "ok" and setup.status == "OK"  # the FMU still works


def test_a_handle_the_fmu_never_issued_is_an_error_not_a_crash(fmus, host):
    lines = []
    for name, (md, folder) in fmus.items():
        lines += load_lines(name, folder) + [f"new a {md.guid} {Path(resources(folder)).as_uri()}", "forge",
                                             *FREED_CALLS, "free"]
    run = run_script(host, lines)
    assert run.returncode == 0, run.stdout[-3000:]
    assert [c.status for c in run.calls if c.command not in ("load", "new", "forge", "free")] == \
        ["Error"] * len(FREED_CALLS) * len(fmus)
    assert run.stderr.count("which this FMU did not issue") == (len(FREED_CALLS) + 1) * len(fmus), run.stderr


# -- deserialized states through the C host (fmpy: tests/test_fmu_lifecycle.py) ---------------------
def test_a_damaged_state_is_refused_through_the_c_host(fmus, host):
    md, folder = fmus["FrictionJoint"]
    # a state of initialization mode: restoring it does not start the core, so only the
    # state check stands between a wrong value and fmi2GetInteger
    start = load_lines("FrictionJoint", folder) + [
        f"new a {md.guid} {Path(resources(folder)).as_uri()}", "setup 0 -", "enter", "get 0", "save 0"]
    run = run_script(host, start)
    good = bytes.fromhex(run.calls[-1].rest.split(" ", 1)[1])
    header, _, body = good.partition(b"\n")
    state = json.loads(body)
    vr = next(v.valueReference for v in md.modelVariables if v.name == "friction_model")

    def edited(change):
        copy = json.loads(body)
        change(copy)
        return header + b"\n" + json.dumps(copy).encode()

    cases = {
        "10**30": (edited(lambda s: s["parameters"].update(friction_model=10**30)), "friction_model = 10000"),
        "2**40": (edited(lambda s: s["parameters"].update(friction_model=2**40)), "friction_model = 1099511627776"),
        "NaN core": (edited(lambda s: s.update(initialized=True, core=[2, 3] + [math.nan] * 19)), "entry 2 = nan"),
        "both flags": (edited(lambda s: s.update(initialized=True, terminated=True)), "both true"),
        "NaN start time": (edited(lambda s: s.update(start_time=math.nan)), "start_time = nan"),
        "bad header": (b"garbage\n" + body, "do not begin with"),
    }
    lines = start[:-2]
    for data, _ in cases.values():
        lines += [f"restore 1 {data.hex()}", "set 1", f"geti {vr}", "reset", "setup 0 -", "enter", "exit"]
        lines += ["reset", "setup 0 -", "enter"]  # back where the state was taken
    run = run_script(host, lines)
    assert run.returncode == 0
    calls = run.calls[len(start) - 2:]
    for (case, (_, fragment)), index in zip(cases.items(), range(0, len(calls), 10)):
        restore, restored, read = calls[index:index + 3]
        failed = restore if restore.status == "Error" else restored
        assert failed.status == "Error" and any(fragment in t for t in failed.texts), (case, restore, restored)
        assert read.status == "OK" and read.rest.endswith(f" {state['parameters']['friction_model']}"), (case, read)
    assert all(c.status == "OK" for c in calls if c.command in ("reset", "setup", "enter", "exit"))


# -- namespaces -------------------------------------------------------------------------------------
SIDE_BY_SIDE = '''
import json, sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
folders, tau = json.loads(sys.argv[1]), 0.05
slaves = []
for index, folder in enumerate(folders):
    md = read_model_description(folder)
    s = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=f"i{index}")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    first_output = next(v.valueReference for v in md.modelVariables if v.causality == "output")
    slaves.append((s, inputs, first_output))
q = [[] for _ in slaves]  # the first output of each FMU after every step, all inputs held at tau
for k in range(50):
    for (s, inputs, output), trace in zip(slaves, q):
        if inputs:
            s.setReal(inputs, [tau] * len(inputs))
        s.doStep(k * 1e-3, 1e-3)
        trace.append(s.getReal([output])[0])
print(json.dumps({"q": q, "modules": sorted(m for m in sys.modules if m.split(".")[0] in ("common", "plant", "controller", "core_slave"))}))
'''


def run_fmpy(folders, prelude="", tmp_path=None):
    """Run SIDE_BY_SIDE in a fresh Python process; returns its JSON."""
    result = subprocess.run([sys.executable, "-c", prelude + SIDE_BY_SIDE, json.dumps([str(f) for f in folders])],
                            capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def two_builds(tmp_path_factory):
    """Folders of two builds of FrictionJoint; the second one's J default is 0.002 kg.m2, not 0.001."""
    from fmpy import extract
    folders = []
    for build in ("first", "second"):
        dest = tmp_path_factory.mktemp(build)
        fmu, = build_fmus.build(["FrictionJoint"], dest=dest)
        folders.append(Path(extract(str(fmu), str(dest / "unzipped"))))
    parameters, = folders[1].glob("resources/**/plant/parameters.py")
    text = parameters.read_text()
    assert "_J = 0.001\n" in text
    parameters.write_text(text.replace("_J = 0.001\n", "_J = 0.002\n"))
    return folders


def test_two_builds_of_one_fmu_each_run_their_own_code_through_fmpy(two_builds, tmp_path):
    alone = [run_fmpy([folder], tmp_path=tmp_path)["q"][0] for folder in two_builds]
    assert alone[0] != alone[1]  # the J default differs
    together = run_fmpy(two_builds, tmp_path=tmp_path)
    assert together["q"] == alone
    assert together["modules"] == []  # nothing under the plain names


def test_two_builds_of_one_fmu_each_run_their_own_code_through_the_c_host(two_builds, host):
    lines = []
    for k, folder in enumerate(two_builds):
        lines += load_lines("FrictionJoint", folder)
        lines += [f"new a{k} {guid_of(folder)} {Path(resources(folder)).as_uri()}", "setup 0 -", "enter",
                  "exit"]
    for step in range(50):  # as SIDE_BY_SIDE does: every input at 0.05, the first output (q) read
        for k in range(2):
            lines += [f"use {k}", "setr 0 0.05", "setr 1 0.05", f"step {step * H!r} {H}", "getr 2"]
    run = run_script(host, lines)
    assert run.returncode == 0, run.stdout[-2000:]
    q = [float(c.rest.split()[-1]) for c in run.by_command("getr")]
    first, second = q[0::2], q[1::2]
    alone = [run_fmpy([folder])["q"][0] for folder in two_builds]
    assert first == alone[0] and second == alone[1]


@pytest.fixture(scope="module")
def edited_copy(fmus, tmp_path_factory):
    """(original folder, copy of it, copy with J default 0.002 kg.m2): FrictionJoint, all three with one GUID."""
    original = fmus["FrictionJoint"][1]
    root = tmp_path_factory.mktemp("edited")
    same, edited = (Path(shutil.copytree(original, root / name)) for name in ("same", "edited"))
    parameters, = edited.glob("resources/**/plant/parameters.py")
    text = parameters.read_text()
    assert "_J = 0.001\n" in text
    parameters.write_text(text.replace("_J = 0.001\n", "_J = 0.002\n"))
    return Path(original), same, edited


@pytest.mark.parametrize("edited_first", [False, True])
def test_an_edited_copy_under_the_same_guid_is_refused_next_to_the_other_code(edited_copy, host, edited_first):
    original, same, edited = edited_copy
    order = [edited, original, same] if edited_first else [original, same, edited]
    lines = []
    for k, folder in enumerate(order):
        lines += load_lines("FrictionJoint", folder) + [f"new i{k} {guid_of(folder)} {Path(resources(folder)).as_uri()}"]
    run = run_script(host, lines)
    assert run.returncode == 0, run.stdout
    outcome = {folder: call for folder, call in zip(order, run.by_command("new"))}
    refused = [original, same] if edited_first else [edited]  # whichever code came second
    for folder, call in outcome.items():
        assert call.status == ("null" if folder in refused else "ok"), run.stdout
    for folder in refused:
        text, = outcome[folder].texts
        assert f"the Python code in {resources(folder)}" in text and f"from {resources(order[0])}" in text, text
        assert "rebuild the changed FMU with `python build_fmus.py`" in text
    edited_text = (outcome[edited].texts or outcome[original].texts)[0]
    assert "edited after the build" in edited_text and "the build's code" in edited_text


def test_an_edited_copy_under_the_same_guid_is_refused_through_fmpy(edited_copy, tmp_path):
    original, _, edited = edited_copy
    script = textwrap.dedent(f'''
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave
        for folder in ({str(original)!r}, {str(edited)!r}):
            md = read_model_description(folder)
            s = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="FrictionJoint", instanceName="j")
            try:
                s.instantiate()
                print("ok")
            except Exception:
                print("failed")
    ''')
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                            cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert [line for line in result.stdout.splitlines() if line in ("ok", "failed")] == ["ok", "failed"]
    assert "is not the code this process already runs" in result.stdout + result.stderr


def test_an_edited_copy_alone_runs_its_own_code(edited_copy, tmp_path):
    original, _, edited = edited_copy
    alone = [run_fmpy([folder], tmp_path=tmp_path)["q"][0] for folder in (original, edited)]
    assert alone[0] != alone[1]  # the edited J default takes effect


HOST_MODULES = '''
import sys, types
for name in ("common", "plant", "controller", "core_slave", "friction_joint_slave", "fuzzy_friction_controller_slave",
             "reference_trajectory_slave"):
    sys.modules[name] = types.ModuleType(name)  # the host's own modules of these names, with nothing in them
'''


def test_a_host_with_modules_of_the_same_names_runs_the_fmus(fmus, tmp_path):
    folders = [fmus[name][1] for name in build_fmus.FMUS]
    plain = run_fmpy(folders, tmp_path=tmp_path)
    with_host_modules = run_fmpy(folders, prelude=HOST_MODULES, tmp_path=tmp_path)
    assert with_host_modules["q"] == plain["q"]
    assert with_host_modules["modules"] == sorted(["common", "plant", "controller", "core_slave"])  # still the host's own


@pytest.fixture
def broken_plant(fmus, tmp_path):
    """FrictionJoint with a core_slave.py that does not compile."""
    target = tmp_path / "broken"
    shutil.copytree(fmus["FrictionJoint"][1], target)
    support, = target.glob("resources/**/core_slave.py")
    support.write_text("def broken(:\n")
    return target


def test_a_broken_core_slave_fails_its_own_fmu_through_fmpy(fmus, broken_plant, tmp_path):
    script = textwrap.dedent(f'''
        import sys
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave
        for name, folder in [("FuzzyFrictionController", {str(fmus["FuzzyFrictionController"][1])!r}),
                             ("FrictionJoint", {str(broken_plant)!r})]:
            md = read_model_description(folder)
            s = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=name, instanceName=name)
            try:
                s.instantiate()
                print(name, "ok")
            except Exception:
                print(name, "failed")
    ''')
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                            cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    outcomes = [line for line in result.stdout.splitlines() if line.endswith((" ok", " failed"))]
    assert outcomes == ["FuzzyFrictionController ok", "FrictionJoint failed"], result.stdout


def test_a_broken_core_slave_fails_its_own_fmu_through_the_c_host(fmus, broken_plant, host):
    md, folder = fmus["FuzzyFrictionController"]
    run = run_script(host, load_lines("FuzzyFrictionController", folder) + [
        f"new c {md.guid} {Path(resources(folder)).as_uri()}", *load_lines("FrictionJoint", broken_plant),
        f"new p {guid_of(broken_plant)} {Path(resources(broken_plant)).as_uri()}"])
    assert run.returncode == 0, run.stdout
    controller, plant = run.by_command("new")
    assert controller.status == "ok" and plant.status == "null", run.stdout
    assert any("SyntaxError" in text for text in plant.texts), plant.texts


# -- a damaged binary --------------------------------------------------------------------------------
@pytest.fixture
def truncated(fmus, tmp_path):
    """FrictionJoint whose pythonfmu binary lost its second half."""
    target = tmp_path / "truncated"
    shutil.copytree(fmus["FrictionJoint"][1], target)
    inner, = target.glob("binaries/linux64/*_pythonfmu.so")
    os.truncate(inner, inner.stat().st_size // 2)
    return target


def test_a_truncated_pythonfmu_binary_is_refused_not_mapped(truncated, host, tmp_path):
    run = run_script(host, load_lines("FrictionJoint", truncated) + [
        f"new a {guid_of(truncated)} {Path(resources(truncated)).as_uri()}"])
    assert run.returncode == 0, run.stdout  # no SIGBUS (-7)
    call, = run.by_command("new")
    assert call.status == "null" and any("is truncated" in t for t in call.texts), run.stdout
    script = (f"import sys\nsys.path.insert(0, {str(Path(__file__).parent)!r})\n"
              f"from fmpy import read_model_description\nfrom fmi_driver import Driver, InstantiationFailed\n"
              f"md = read_model_description({str(truncated)!r})\n"
              f"try:\n    Driver(md, {str(truncated)!r}, resource_location={Path(resources(truncated)).as_uri()!r})\n"
              f"except InstantiationFailed as failure:\n    print(failure.messages)\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                            cwd=Path(__file__).parent.parent)
    assert result.returncode == 0 and "is truncated" in result.stdout, (result.stdout, result.stderr)


def test_the_resources_entry_leaves_sys_path_by_a_new_list_never_by_a_change_in_place(fmus):
    """An import on another thread may be walking sys.path while an FMU instantiates.

    Taking the FMU's entry out of the walked list in place would shift the
    entries after it, and the walk would skip one (a standard module then
    "not found", 1 in about 150 cold starts of three FMUs on three threads).
    """
    from fmpy.fmi2 import FMU2Slave
    md, folder = fmus["ReferenceTrajectory"]
    walked = sys.path  # the list an import on another thread is walking
    before = list(walked)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(folder), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="walked")
    slave.instantiate()
    try:
        assert sys.path == before  # the entry pythonfmu put in front is gone from sys.path ...
        assert walked is not sys.path and walked[1:] == before  # ... and the walked list has kept it
        assert Path(walked[0]).resolve() == Path(folder, "resources").resolve()
    finally:
        slave.freeInstance()


# -- memory per instance --------------------------------------------------------------------------------
def test_nothing_is_kept_per_instance_in_fmpy_and_the_c_host(fmus, host):
    """2 000 instantiate/free cycles grow the resident memory by less than 200 kB (100 B per cycle).

    Before, pythonfmu's sys.path entry and the class it found stayed behind: about 6 kB per
    cycle. benchmarks/instance_memory.py measures 10 000 cycles of every FMU.
    """
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    try:
        import instance_memory
    finally:
        sys.path.pop(0)
    md, folder = fmus["FrictionJoint"]
    path_before = list(sys.path)
    start, end = instance_memory.fmpy_cycles(md, str(folder), 200, 2000)
    assert end - start < 200, (start, end)
    assert sys.path == path_before  # no resources folder left on it
    start, end = instance_memory.c_host_cycles(host, md, folder, 200, 2000)
    assert end - start < 200, (start, end)
