"""Each FMU, stepped by fmpy, gives the same numbers as its in-process core."""
import math

import pytest
from fmpy.fmi2 import FMU2Slave

from servo_cosim import build_fmus
from servo_cosim.plant import FRICTION_LAWS

STEP = 1e-3  # communication step [s]


@pytest.fixture(scope="module")
def unzipped(extracted_fmus):
    return extracted_fmus


def set_core_parameter(core, spec, value):
    """Write one FMI-named parameter into a core's parameters dataclass."""
    cast = float if spec.type_name == "Real" else int
    if spec.index is None:
        setattr(core.parameters, spec.attribute, cast(value))
    else:
        getattr(core.parameters, spec.attribute)[spec.index] = cast(value)


def run_both(unzipped, name, parameters, inputs_at, n_steps, start_time=0.0):
    """Step FMU ``name`` and its core side by side; return the two output histories.

    ``inputs_at(k, outputs)`` gives the input values (by name) for step k from the
    previous outputs of the FMU, so closed loops can be driven too.
    """
    md, folder = unzipped[name]
    specs = {s.name: s for s in build_fmus.variables_of(name)}
    cls = build_fmus.slave_class(name)
    core = cls.core_class(build_fmus.start_parameters(name, build_fmus.start_values(name)))  # as the FMU starts
    for key, value in parameters.items():
        set_core_parameter(core, specs[key], value)
    if name == "ReferenceTrajectory":
        core.reset(start_time)
    else:
        core.reset()

    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=name, instanceName="equivalence")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=start_time)
        fmu.enterInitializationMode()
        for key, value in parameters.items():
            if specs[key].type_name == "Real":
                fmu.setReal([vr[key]], [value])
            else:
                fmu.setInteger([vr[key]], [value])
        fmu.exitInitializationMode()
        outputs = [n for n, *_ in cls.core_class.OUTPUTS]
        out_vrs = [vr[n] for n in outputs]
        fmu_history, core_history = [], []
        t = start_time
        previous = dict(zip(outputs, fmu.getReal(out_vrs)))
        for k in range(n_steps):
            values = inputs_at(k, previous)
            if values:
                fmu.setReal([vr[n] for n in values], list(values.values()))
                for key, value in values.items():
                    setattr(core, key, value)
            fmu.doStep(t, STEP)
            core.step(STEP)
            t = start_time + (k + 1) * STEP
            row = fmu.getReal(out_vrs)
            previous = dict(zip(outputs, row))
            fmu_history.append(row)
            core_history.append([getattr(core, n) for n in outputs])
        fmu.terminate()
    finally:
        fmu.freeInstance()
    return fmu_history, core_history


def assert_same(fmu_history, core_history):
    assert len(fmu_history) == len(core_history)
    for k, (a, b) in enumerate(zip(fmu_history, core_history)):
        for x, y in zip(a, b):
            assert x == pytest.approx(y, rel=1e-12, abs=1e-15), f"step {k}: FMU {a} core {b}"


@pytest.mark.parametrize("friction_model", list(FRICTION_LAWS))
def test_plant_fmu_equals_core(unzipped, friction_model):
    # a torque that sticks, breaks away both ways and reverses
    def torque(k, _):
        t = k * STEP
        return {"tau": 0.12 * math.sin(2 * math.pi * 1.5 * t) + 0.01, "tau_load": -0.005}

    fmu_history, core_history = run_both(
        unzipped, "FrictionJoint", {"friction_model": friction_model, "z0": 2e-5}, torque, 1500)
    assert_same(fmu_history, core_history)
    assert max(abs(row[1]) for row in fmu_history) > 0.05  # it really moved


@pytest.mark.parametrize("mode", [1, 2, 3, 4, 5])
def test_controller_fmu_equals_core(unzipped, mode):
    def measurements(k, _):
        t = k * STEP
        return {"q_ref": math.sin(t), "qd_ref": math.cos(t), "qdd_ref": -math.sin(t),
                "q": 0.9 * math.sin(t - 0.01), "qd": 0.9 * math.cos(t - 0.01)}

    fmu_history, core_history = run_both(unzipped, "FuzzyFrictionController", {"mode": mode}, measurements, 800)
    assert_same(fmu_history, core_history)
    assert max(abs(row[0]) for row in fmu_history) > 0.0


@pytest.mark.parametrize("profile", [1, 2, 3, 4, 5])
def test_reference_fmu_equals_core(unzipped, profile):
    fmu_history, core_history = run_both(
        unzipped, "ReferenceTrajectory", {"profile": profile}, lambda k, _: {}, 1200, start_time=0.5)
    assert_same(fmu_history, core_history)
