"""The friction-law registry (plant/laws/): every law is one entry that the joint, the
parameters, the FMU, the docs and the benchmarks all follow.

For every registered law: its entry is complete and consistent, the docs' law table
and the FMU's friction_model description list it, the accuracy benchmark has an
independent reference for it (which agrees with the joint) and the speed benchmark runs
it, and the FMU accepts its number and steps it. A number no law has is refused with
the registered ones named, not run as another law (in the FMU: tests/test_fmu_lifecycle.py).
"""
import json
import math
import os
import sys
from dataclasses import fields

import pytest

from fmi_driver import OK, Driver
from servo_cosim.plant import FRICTION_LAWS, FRICTION_MODEL_NAMES, FrictionJoint, JointParameters
from servo_cosim.plant.laws import friction_law
from servo_cosim.scenarios.output import fmu_reference

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAWS = list(FRICTION_LAWS)
PARAMETER_NAMES = {f.name for f in fields(JointParameters)}


@pytest.fixture(scope="module")
def benchmarks():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    try:
        import plant_accuracy
        import plant_speed
    finally:
        sys.path.remove(os.path.join(ROOT, "benchmarks"))
    return plant_accuracy, plant_speed


def test_the_registry_is_keyed_by_each_laws_number_with_distinct_names():
    assert LAWS == sorted(LAWS) and all(FRICTION_LAWS[n].number == n for n in LAWS)
    for attribute in ("name", "constant", "label"):
        values = [getattr(law, attribute) for law in FRICTION_LAWS.values()]
        assert len(set(values)) == len(values), attribute
    assert FRICTION_MODEL_NAMES == {n: law.name for n, law in FRICTION_LAWS.items()}


@pytest.mark.parametrize("number", LAWS)
def test_each_entry_names_real_parameters_and_a_way_to_step(number):
    law = FRICTION_LAWS[number]
    assert set(law.parameters) <= PARAMETER_NAMES
    for f in law.state:
        assert f.size is None or isinstance(f.size, int) or f.size in PARAMETER_NAMES
    assert (law.advance is None) != (law.step is None)  # exactly one of them


def test_the_plants_constants_are_the_registered_numbers():
    from servo_cosim import plant
    for name in ("STATIC", "DAHL", "LUGRE", "LOCAL_TS", "GMS"):
        assert FRICTION_LAWS[getattr(plant, name)].constant == name


@pytest.mark.parametrize("number", LAWS)
def test_each_law_saves_its_own_fields_by_name(number):
    joint = FrictionJoint(JointParameters(friction_model=number, z0=1e-5))
    joint.tau = 0.1
    for _ in range(50):
        joint.step(1e-3)
    state = joint.state_by_name()
    assert state["friction_model"] == number
    assert {f.name for f in FRICTION_LAWS[number].state} <= set(state)
    for f in FRICTION_LAWS[number].state:
        assert state[f.name] == getattr(joint, "_" + f.name)
    other = FrictionJoint(JointParameters(friction_model=number, z0=1e-5))
    other.set_state(json.loads(json.dumps(joint.get_state())))
    assert other.get_state() == joint.get_state()


def test_a_number_no_law_has_is_refused_naming_the_laws():
    unknown = max(LAWS) + 1
    with pytest.raises(ValueError) as refused:
        JointParameters(friction_model=unknown).validate()
    message = str(refused.value)
    assert message.startswith(f"friction_model = {unknown} is out of range: must be 1 (static), ")
    assert all(f"{n} ({law.name})" in message for n, law in FRICTION_LAWS.items())
    with pytest.raises(ValueError, match="friction_model = 0 is out of range"):
        friction_law(0)


def test_the_static_law_runs_without_a_coulomb_level():
    # only the laws that divide by g(v) need Fc > 0 (the bristle constants of LuGre are
    # computed for LuGre alone: this raised ZeroDivisionError before)
    joint = FrictionJoint(JointParameters(friction_model=1, Fc_pos=0.0, Fc_neg=0.0))
    joint.tau = 0.07
    for _ in range(100):
        joint.step(1e-3)
    assert joint.qd > 0.0
    for number in (2, 3, 5):
        with pytest.raises(ValueError, match=f"Fc_pos = 0.0 is out of range: {FRICTION_LAWS[number].name} needs"):
            JointParameters(friction_model=number, Fc_pos=0.0).validate()


@pytest.mark.parametrize("number", LAWS)
def test_each_law_is_documented(number):
    law = FRICTION_LAWS[number]
    method = fmu_reference.METHOD_PATH.read_text(encoding="utf-8")
    assert fmu_reference.friction_law_table() in method, \
        "docs/method.md's friction-law table is stale: run python -m servo_cosim.scenarios.output.fmu_reference"
    assert f"| {number} `{law.constant}`" in fmu_reference.friction_law_table()
    description = next(f for f in fields(JointParameters) if f.name == "friction_model").metadata["description"]
    assert f"{number} {law.label}" in description
    assert f"{number} {law.label}" in fmu_reference.PATH.read_text(encoding="utf-8")


@pytest.mark.parametrize("number", LAWS)
def test_each_law_is_benchmarked(benchmarks, number):
    plant_accuracy, plant_speed = benchmarks
    # the accuracy benchmark has an independent reference for the law, and it agrees
    p = JointParameters(friction_model=number)
    torques = [0.07] * 20 + [-0.09] * 20
    reference = plant_accuracy.reference_replay(p, torques, 1e-3)
    joint = FrictionJoint(p)
    for k, tau in enumerate(torques):
        joint.tau = tau
        joint.step(1e-3)
        assert joint.q == pytest.approx(reference[k][0], abs=1e-8)
        assert joint.qd == pytest.approx(reference[k][1], abs=1e-5)
    assert max(abs(row[1]) for row in reference) > 1e-3  # it moved
    # the speed benchmark runs it (its loop and its command line)
    speed_torques, q = plant_speed.pd_torques(0.01, number)
    assert len(speed_torques) == 10 and q.friction_model == number
    assert number in plant_accuracy.REFERENCE_MODELS.keys() | plant_accuracy.EVENT_REFERENCES.keys()


@pytest.mark.parametrize("number", LAWS)
def test_each_law_runs_in_the_fmu(extracted_fmus, number):
    model_description, folder = extracted_fmus["FrictionJoint"]
    variable = next(v for v in model_description.modelVariables if v.name == "friction_model")
    assert int(variable.min) <= number <= int(variable.max)
    d = Driver(model_description, folder)
    assert d.start({"friction_model": number})[0] == OK
    for k in range(100):
        d.set_inputs({"tau": 0.1})
        d.ok("doStep", k * 1e-3, 1e-3)
    q, qd = d.get(["q", "qd"])
    assert math.isfinite(q) and qd > 0.0
    d.free()

