"""The FMUs' life cycle and their answers to misuse, through fmpy.

Every user mistake ends in fmi2Error with a logged message that names the
variable and the allowed range, never in fmi2Fatal; a refused doStep leaves
the instance as it was, so a saved state can be restored and the run goes on;
reset, several instances and get/set FMU state behave as FMI 2.0 says.
"""
import json
import math

import pytest
from servo_cosim import build_fmus
from servo_cosim.plant import FRICTION_LAWS
from fmi_driver import ERROR, OK, Driver, all_finite

H = 1e-3

# Inputs that make each FMU do something non-trivial (reference: none).
DRIVE = {
    "FrictionJoint": lambda k: {"tau": 0.07 * math.sin(2 * math.pi * 2.0 * k * H), "tau_load": 0.0},
    "FuzzyFrictionController": lambda k: {
        "q_ref": 0.1 * math.sin(k * H), "qd_ref": 0.1 * math.cos(k * H), "qdd_ref": -0.1 * math.sin(k * H),
        "q": 0.09 * math.sin(k * H), "qd": 0.11 * math.cos(k * H)},
    "ReferenceTrajectory": lambda k: {},
}
# Parameters that reach the internal state a plain run leaves untouched.
RICH = {
    "FrictionJoint": [{"friction_model": m} for m in FRICTION_LAWS]
                     + [{"friction_model": m, "position_noise_std": 1e-5, "velocity_noise_std": 1e-3, "noise_seed": 4}
                        for m in (1, 3)],
    "FuzzyFrictionController": [
        {"mode": 3, "velocity_source": 2, "observer_discretization": 2},
        {"mode": 5, "observer_discretization": 2},
        {"mode": 4}],
    "ReferenceTrajectory": [{"profile": 1}, {"profile": 3}],
}


@pytest.fixture(scope="module")
def fmus(extracted_fmus):
    return extracted_fmus


def driver(fmus, name, instance="probe"):
    return Driver(*fmus[name], instance_name=instance)


def run(d, k0, n):
    """Step ``n`` times from step index k0 with the FMU's drive; return the output rows."""
    rows = []
    for k in range(k0, k0 + n):
        assert d.set_inputs(DRIVE[d.md.modelName](k))[0] == OK if DRIVE[d.md.modelName](k) else True
        d.ok("doStep", k * H, H)
        rows.append(d.get(d.names("output")))
    return rows


CASES = [(name, parameters) for name in build_fmus.FMUS for parameters in RICH[name]]
IDS = [f"{name}-{'-'.join(f'{k}{v}' for k, v in p.items())}" for name, p in CASES]


@pytest.mark.parametrize("name, parameters", CASES, ids=IDS)
def test_restoring_a_saved_state_reproduces_the_continuation_exactly(fmus, name, parameters):
    d = driver(fmus, name)
    assert d.start(parameters)[0] == OK
    run(d, 0, 150)
    saved = d.ok("getFMUstate")
    first = run(d, 150, 150)
    d.ok("setFMUstate", saved)
    assert run(d, 150, 150) == first
    # Serialized into bytes and restored in a second, fresh instance.
    other = driver(fmus, name, "other")
    other.ok("setFMUstate", other.ok("deSerializeFMUstate", d.ok("serializeFMUstate", saved)))
    assert run(other, 150, 150) == first
    d.ok("freeFMUstate", saved)
    d.free()
    other.free()


@pytest.mark.parametrize("name, parameters", CASES, ids=IDS)
def test_a_run_after_reset_equals_a_fresh_run(fmus, name, parameters):
    fresh = driver(fmus, name, "fresh")
    assert fresh.start(parameters)[0] == OK
    expected = run(fresh, 0, 120)
    d = driver(fmus, name)
    assert d.start({**parameters, **({"J": 0.002} if "J" in d.variables else {})})[0] == OK
    run(d, 0, 77)
    d.ok("reset")
    assert d.start(parameters)[0] == OK
    assert run(d, 0, 120) == expected
    fresh.free()
    d.free()


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_instances_of_one_fmu_do_not_share_state(fmus, name):
    parameters = RICH[name]
    solo = []
    for p in parameters[:2]:
        d = driver(fmus, name)
        assert d.start(p)[0] == OK
        solo.append(run(d, 0, 60))
        d.free()
    a, b = driver(fmus, name, "a"), driver(fmus, name, "b")
    assert a.start(parameters[0])[0] == OK
    assert b.start(parameters[1])[0] == OK
    rows_a, rows_b = [], []
    for k in range(60):  # interleaved, step by step
        rows_a += run(a, k, 1)
        rows_b += run(b, k, 1)
    assert (rows_a, rows_b) == (solo[0], solo[1])
    a.free()
    b.free()


# (FMU, parameters, fragments the message must contain)
BAD_PARAMETERS = [
    ("FrictionJoint", {"J": 0.0}, ["J = 0.0", "> 0"]),
    ("FrictionJoint", {"J": -1.0}, ["J = -1.0"]),
    ("FrictionJoint", {"J": math.nan}, ["J = nan", "finite"]),
    ("FrictionJoint", {"sigma0": math.inf}, ["sigma0 = inf", "finite"]),
    ("FrictionJoint", {"sigma0": 0.0}, ["sigma0 = 0.0", "> 0"]),
    ("FrictionJoint", {"Fc_pos": -0.01}, ["Fc_pos = -0.01", ">= 0"]),
    ("FrictionJoint", {"Fs_neg": 0.01}, ["Fs_neg = 0.01", ">= Fc_neg"]),
    ("FrictionJoint", {"vs": 0.0}, ["vs = 0.0"]),
    ("FrictionJoint", {"friction_model": 9}, ["friction_model = 9", "LuGre"]),
    ("FrictionJoint", {"ts_rule_velocity[3]": -0.5}, ["ts_rule_velocity"]),
    ("FuzzyFrictionController", {"mode": 0}, ["mode = 0"]),
    ("FuzzyFrictionController", {"n_rules": 1}, ["n_rules = 1"]),
    ("FuzzyFrictionController", {"n_rules": 16}, ["n_rules = 16"]),
    ("FuzzyFrictionController", {"rule_velocity[4]": -0.5}, ["rule_velocity", "increasing"]),
    ("FuzzyFrictionController", {"K": math.nan}, ["K = nan"]),
    ("FuzzyFrictionController", {"J": -0.001}, ["J = -0.001"]),
    ("FuzzyFrictionController", {"Fs_pos": 0.001}, ["Fs_pos = 0.001"]),
    ("FuzzyFrictionController", {"vs": -0.02}, ["vs = -0.02"]),
    ("FuzzyFrictionController", {"velocity_source": 3}, ["velocity_source = 3"]),
    ("ReferenceTrajectory", {"profile": 6}, ["profile = 6"]),
    ("ReferenceTrajectory", {"frequency": 0.0}, ["frequency = 0.0", "> 0"]),
    ("ReferenceTrajectory", {"amplitude": math.inf}, ["amplitude = inf"]),
    ("ReferenceTrajectory", {"n_segments": 0}, ["n_segments = 0"]),
]


@pytest.mark.parametrize("name, parameters, fragments", BAD_PARAMETERS,
                         ids=[f"{n}-{list(p)[0]}={list(p.values())[0]}" for n, p, _ in BAD_PARAMETERS])
def test_an_invalid_parameter_is_an_error_that_names_it(fmus, name, parameters, fragments):
    d = driver(fmus, name)
    outcome, messages = d.start(parameters)
    assert outcome == ERROR
    text = " | ".join(messages)
    for fragment in fragments:
        assert fragment in text
    # The instance stays in the error state until reset, and can still be cleaned up.
    assert d.call("doStep", 0.0, H)[0] == ERROR
    assert d.call("terminate")[0] == OK
    d.ok("reset")
    assert d.start()[0] == OK
    run(d, 0, 5)
    d.free()


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
@pytest.mark.parametrize("h", [0.0, -H, math.nan, math.inf, 5.0])
def test_a_bad_communication_step_is_refused(fmus, name, h):
    d = driver(fmus, name)
    assert d.start()[0] == OK
    run(d, 0, 3)
    before = d.outputs()
    outcome, messages, _ = d.call("doStep", 3 * H, h)
    assert outcome == ERROR
    assert any("communication step must be > 0" in m for m in messages)
    assert d.outputs() == before
    d.free()


NON_FINITE_INPUTS = [(name, variable, value)
                     for name in ("FrictionJoint", "FuzzyFrictionController")
                     for variable in DRIVE[name](0)
                     for value in (math.nan, math.inf, -math.inf)]


@pytest.mark.parametrize("name, variable, value", NON_FINITE_INPUTS,
                         ids=[f"{n}-{v}={x}" for n, v, x in NON_FINITE_INPUTS])
def test_a_non_finite_input_is_refused_and_a_saved_state_recovers(fmus, name, variable, value):
    reference = driver(fmus, name, "reference")
    assert reference.start()[0] == OK
    expected = run(reference, 0, 40)
    d = driver(fmus, name)
    assert d.start()[0] == OK
    run(d, 0, 20)
    saved = d.ok("getFMUstate")
    before = d.outputs()
    assert d.set_inputs({**DRIVE[name](20), variable: value})[0] == OK
    outcome, messages, _ = d.call("doStep", 20 * H, H)
    assert outcome == ERROR
    assert any(variable in m and "finite" in m for m in messages), messages
    assert d.outputs() == before  # the refused step changed nothing
    d.ok("setFMUstate", saved)  # leaves the error state
    assert run(d, 20, 20) == expected[20:]
    reference.free()
    d.free()


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_calls_out_of_order_and_wrong_references_are_errors(fmus, name):
    d = driver(fmus, name)
    outcome, messages, _ = d.call("doStep", 0.0, H)
    assert outcome == ERROR and any("fmi2DoStep is not allowed in state Instantiated" in m for m in messages)
    d.ok("reset")
    assert d.start()[0] == OK
    parameter = d.names("parameter")[0]
    outcome, messages, _ = d.call(*d.setter(parameter, 1))
    assert outcome == ERROR and any(f"{parameter} is a fixed parameter" in m for m in messages)
    d.ok("reset")
    assert d.start()[0] == OK
    outcome, messages, _ = d.call("getReal", [99999])
    assert outcome == ERROR and any("value reference 99999" in m for m in messages)
    d.ok("reset")
    assert d.start()[0] == OK
    integer = next(v for v in d.md.modelVariables if v.type == "Integer")
    outcome, messages, _ = d.call("setReal", [integer.valueReference], [1.0])
    assert outcome == ERROR and any(f"({integer.name}) is not a Real variable" in m for m in messages)
    for function, args in [("getBoolean", ([0],)), ("setBoolean", ([0], [True])),
                           ("getString", ([0],)), ("setString", ([0], ["x"]))]:
        d.ok("reset")
        assert d.start()[0] == OK
        outcome, messages, _ = d.call(function, *args)
        assert outcome == ERROR and any("is not a Boolean" in m or "is not a String" in m for m in messages)
    d.free()


def _edited(serialized, edit):
    """A serialized state changed by ``edit(dict)`` (the native layer's header line, then JSON)."""
    header, state = split_state(serialized)
    edit(state)
    return header + json.dumps(state).encode()


def split_state(serialized):
    """The native layer's header line and the slave's JSON state of serialized bytes."""
    header, _, body = bytes(serialized).partition(b"\n")
    return header + b"\n", json.loads(body)


DAMAGED_STATES = {
    "not JSON": (lambda good: split_state(good)[0] + b"\xff{not json", "cannot be read"),
    "nested too deep": (lambda good: split_state(good)[0] + b"[" * 100000 + b"]" * 100000, "cannot be read"),
    "an input of no value": (lambda good: _edited(good, lambda s: s["inputs"].update(tau=None)),
                             "inputs tau = None"),
    "a Real parameter as text": (lambda good: _edited(good, lambda s: s["parameters"].update(J="big")),
                                 "parameters J = 'big'"),
    "a short parameter list": (lambda good: _edited(good, lambda s: s["parameters"].update(gms_stiffness=[1.0])),
                               "parameters gms_stiffness"),
    "a Real for an Integer": (lambda good: _edited(good, lambda s: s["parameters"].update(friction_model=3.0)),
                              "parameters friction_model = 3.0"),
    "no parameters table": (lambda good: _edited(good, lambda s: s.update(parameters=1)),
                            "'parameters' does not name"),
    "an entry missing": (lambda good: _edited(good, lambda s: s.pop("terminated")), "expected"),
    "a damaged core state": (lambda good: _edited(good, lambda s: s["core"].__setitem__(2, "x")),
                             "entry 2 = 'x' is not a finite number"),
    "a short core state": (lambda good: _edited(good, lambda s: s["core"].pop()), "does not fit this instance"),
    # the joint's own check of its state's named layout (plant/joint.py, common/state.py)
    "another layout version": (lambda good: _edited(good, lambda s: s["core"].__setitem__(0, 3)),
                               "not a FrictionJoint state of layout version 4"),
    "a state of another friction law": (lambda good: _edited(good, lambda s: s["core"].__setitem__(1, 5)),
                                        "FrictionJoint state with friction_model = 5 given to one with friction_model = 3"),
    "a fraction for an integer field": (lambda good: _edited(good, lambda s: s["core"].__setitem__(1, 3.5)),
                                        "state field friction_model = 3.5 is not an integer"),
    "a NaN in the core state": (lambda good: _edited(good, lambda s: s["core"].__setitem__(2, math.nan)),
                                "entry 2 = nan is not a finite number"),
    "an infinite start time": (lambda good: _edited(good, lambda s: s.update(start_time=math.inf)),
                               "start_time = inf"),
    "an Integer beyond 64 bits": (lambda good: _edited(good, lambda s: s["parameters"].update(friction_model=10**30)),
                                  "parameters friction_model = 1000000000000000000000000000000"),
    "an Integer beyond 32 bits": (lambda good: _edited(good, lambda s: s["parameters"].update(friction_model=2**40)),
                                  "parameters friction_model = 1099511627776"),
    "an Integer below 32 bits": (lambda good: _edited(good, lambda s: s["parameters"].update(ts_n_rules=-2**31 - 1)),
                                 "parameters ts_n_rules = -2147483649"),
    "initialized and terminated": (lambda good: _edited(good, lambda s: s.update(terminated=True)),
                                   "both true"),
    "a core state when not initialized": (lambda good: _edited(good, lambda s: s.update(initialized=False)),
                                          "not initialized but has a core state"),
}


@pytest.mark.parametrize("damage", list(DAMAGED_STATES))
def test_a_damaged_state_is_refused_and_changes_nothing(fmus, damage):
    make_bytes, fragment = DAMAGED_STATES[damage]
    joint = driver(fmus, "FrictionJoint")
    assert joint.start()[0] == OK
    run(joint, 0, 10)
    good = joint.ok("serializeFMUstate", joint.ok("getFMUstate"))
    before, kept = joint.outputs(), split_state(good)
    outcome, messages, _ = joint.call("setFMUstate", joint.ok("deSerializeFMUstate", make_bytes(good)))
    assert outcome == ERROR and any(fragment in m for m in messages), messages
    # reads still work in the error state: nothing changed
    assert joint.outputs() == before
    assert split_state(joint.ok("serializeFMUstate", joint.ok("getFMUstate"))) == kept
    joint.free()


@pytest.mark.parametrize("value", [10**30, 2**40, 2**31])
@pytest.mark.parametrize("initialized", [False, True], ids=["in initialization mode", "initialized"])
def test_an_integer_out_of_range_leaves_no_python_exception_behind(fmus, value, initialized):
    joint = driver(fmus, "FrictionJoint")
    if initialized:  # restoring starts the core, which checks the friction law too
        assert joint.start()[0] == OK
    else:  # nothing but the state check stands between the value and fmi2GetInteger
        joint.ok("setupExperiment", None, 0.0)
        joint.ok("enterInitializationMode")
    vr = joint.variables["friction_model"].valueReference
    good = joint.ok("serializeFMUstate", joint.ok("getFMUstate"))
    bad = joint.ok("deSerializeFMUstate", _edited(good, lambda s: s["parameters"].update(friction_model=value)))
    outcome, messages, _ = joint.call("setFMUstate", bad)
    assert outcome == ERROR and any(f"friction_model = {value}" in m for m in messages), messages
    assert joint.ok("getInteger", [vr]) == [3]  # pythonfmu's PyLong_AsLong would have overflowed
    assert sum(range(3)) == 3  # and no exception is pending in this interpreter
    joint.ok("setFMUstate", joint.ok("deSerializeFMUstate", good))  # back in the state it was taken in
    if not initialized:
        joint.ok("exitInitializationMode")
    joint.free()


@pytest.mark.parametrize("edit, fragment", [
    (lambda header: header.replace(b"layer state 1 2", b"layer state 1 9"), "header"),
    (lambda header: header.replace(b"layer state 1 2 ", b"layer state 1 2 nan"), "header"),
    (lambda header: b"", "do not begin with"),
    (lambda header: header[:12], "do not begin with"),
], ids=["unknown state", "time not finite", "no header", "a cut header"])
def test_a_damaged_layer_header_is_refused_when_deserializing(fmus, edit, fragment):
    joint = driver(fmus, "FrictionJoint")
    assert joint.start()[0] == OK
    header, state = split_state(joint.ok("serializeFMUstate", joint.ok("getFMUstate")))
    outcome, messages, _ = joint.call("deSerializeFMUstate", edit(header) + json.dumps(state).encode())
    assert outcome == ERROR and any(fragment in m for m in messages), messages
    joint.free()


def test_a_state_of_another_fmu_is_refused(fmus):
    joint = driver(fmus, "FrictionJoint")
    controller = driver(fmus, "FuzzyFrictionController")
    assert joint.start()[0] == OK and controller.start()[0] == OK
    run(joint, 0, 10)
    before = joint.outputs()
    foreign = controller.ok("serializeFMUstate", controller.ok("getFMUstate"))
    outcome, messages, _ = joint.call("setFMUstate", joint.ok("deSerializeFMUstate", foreign))
    assert outcome == ERROR and any("a state of FuzzyFrictionController" in m for m in messages), messages
    assert joint.outputs() == before
    joint.free()
    controller.free()


def test_a_step_that_needs_too_many_sub_steps_is_an_error_not_a_hang(fmus):
    # Tolerances below round-off over a long step: far more sub-steps than
    # integrator.MAX_SUBSTEPS would be needed (at 1e-18 the fourth-order method still
    # manages in about 50 000); the joint gives up and keeps its state.
    d = driver(fmus, "FrictionJoint")
    assert d.start({"rel_tol": 1e-12, "abs_tol_q": 1e-21, "abs_tol_qd": 1e-21})[0] == OK
    assert d.set_inputs({"tau": 0.1})[0] == OK
    before = d.outputs()
    outcome, messages, _ = d.call("doStep", 0.0, 0.5)
    assert outcome == ERROR and any("internal sub-steps" in m for m in messages), messages
    assert d.outputs() == before
    d.free()


def test_the_driver_reports_a_fatal_status(toy_fmus):
    # the check every test above relies on: a Fatal is not taken for an Error
    from fmpy import extract, read_model_description
    from fmi_driver import UnexpectedStatus

    path = str(toy_fmus["ToyPlant"])
    d = Driver(read_model_description(path), extract(path), "toy")
    assert d.start({"fail_mode": 1, "fail_time": 0.0})[0] == OK
    with pytest.raises(UnexpectedStatus, match="returned fmi2Fatal"):
        d.call("doStep", 0.0, H)
