"""The controller-mode registry: every registered mode documented, benchmarked and reachable from the FMU.

A mode is one entry of ``servo_cosim.controller.modes.MODES``; these tests fail when an
entry is missing from the docs' mode table or the ``mode`` parameter's
description, when the speed benchmark does not run it, or when the built
controller FMU does not run it exactly as the core does (and cannot save and
restore its state).
"""
import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest

from servo_cosim.controller import ControllerParameters, FuzzyFrictionController
from servo_cosim.controller import parameters as parameters_module
from servo_cosim.controller.modes import DEFAULT_MODE, MODES, Compensation
from servo_cosim.fmu_src.core_slave import variable_specs
from fmi_driver import OK, Driver

ROOT = Path(__file__).resolve().parent.parent
H = 1e-3


def test_entries_are_complete_and_numbered_without_gaps():
    assert sorted(MODES) == list(range(1, len(MODES) + 1))  # the FMU's min..max range has no hole
    assert DEFAULT_MODE in MODES
    names = [mode.name for mode in MODES.values()]
    assert len(set(names)) == len(names) and all(re.fullmatch(r"[A-Z][A-Z0-9_]*", n) for n in names)
    fields = {spec.name.split("[")[0] for spec in variable_specs(FuzzyFrictionController, ControllerParameters)}
    for number, mode in MODES.items():
        assert issubclass(mode.compensation, Compensation), number
        assert mode.compensation.STATE[0] == "z_next", number
        assert set(mode.parameters) <= fields, (number, set(mode.parameters) - fields)
        assert mode.label and mode.summary and mode.torque, number
        # the paper's constants, where a mode has one, carry the registry's number
        if hasattr(parameters_module, mode.name):
            assert getattr(parameters_module, mode.name) == number


def test_every_mode_is_documented():
    method = (ROOT / "docs/method.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| (\d+) \| `(\w+)`", method, flags=re.MULTILINE)
    assert [(int(n), name) for n, name in rows] == [(n, m.name) for n, m in MODES.items()]
    fmus = (ROOT / "docs/fmus.md").read_text(encoding="utf-8")
    mode_row = next(line for line in fmus.splitlines() if line.startswith("| `mode` |"))
    for number, mode in MODES.items():
        assert f"{number} {mode.label}" in mode_row, number


def test_every_mode_is_accepted_and_nothing_else():
    for number in MODES:
        ControllerParameters(mode=number).validate()
    for number in (0, max(MODES) + 1):
        with pytest.raises(ValueError, match=r"mode = .* allowed: 1 \(PD only\), 2 \(fuzzy model\)"):
            ControllerParameters(mode=number).validate()


def _speed_module():
    spec = importlib.util.spec_from_file_location("speed_benchmark", ROOT / "benchmarks" / "speed.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, module)
    spec.loader.exec_module(module)
    return module


def test_every_mode_is_benchmarked(extracted_fmus):
    from servo_cosim.scenarios.engine.fmus import load_system
    from servo_cosim.scenarios.language.scenario import load

    speed = _speed_module()
    costs = speed.mode_step_costs(load_system(load("paper", stop=0.02)), n=20, repeat=1)
    assert sorted(costs) == sorted(MODES)
    assert all(row["name"] == MODES[n].name and row["controller_ns"] > 0 for n, row in costs.items())


def _fmu_parameters(driver):
    """The FMU instance's parameter values as ControllerParameters (read through FMI)."""
    p = ControllerParameters()
    for spec in variable_specs(FuzzyFrictionController, ControllerParameters):
        if spec.causality != "parameter":
            continue
        vr = [driver.variables[spec.name].valueReference]
        value = driver.ok("getInteger" if spec.type_name == "Integer" else "getReal", vr)[0]
        if spec.index is None:
            setattr(p, spec.attribute, value)
        else:
            getattr(p, spec.attribute)[spec.index] = value
    return p


@pytest.mark.parametrize("number", sorted(MODES))
def test_every_mode_is_reachable_from_the_fmu(extracted_fmus, number):
    model_description, folder = extracted_fmus["FuzzyFrictionController"]
    mode_variable = next(v for v in model_description.modelVariables if v.name == "mode")
    assert (int(mode_variable.min), int(mode_variable.max)) == (min(MODES), max(MODES))
    d = Driver(model_description, folder)
    outcome, messages = d.start({"mode": number, "observer_discretization": 2})
    assert outcome == OK, messages
    core = FuzzyFrictionController(_fmu_parameters(d))
    assert core.parameters.mode == number
    core.reset()
    outputs = [name for name, *_ in FuzzyFrictionController.OUTPUTS]
    fmu_log, core_log = [], []
    saved = None
    for k in range(40):
        inputs = {"q_ref": 0.01 * k, "qd_ref": 0.1 - 0.005 * k, "qdd_ref": -0.3, "q": 0.0098 * k,
                  "qd": 0.099 - 0.005 * k}
        d.set_inputs(inputs)
        d.ok("doStep", k * H, H)
        fmu_log.append(tuple(d.get(outputs)))
        for name, value in inputs.items():
            setattr(core, name, value)
        core.step(H)
        core_log.append(tuple(getattr(core, name) for name in outputs))
        if k == 19:
            saved = d.ok("serializeFMUstate", d.ok("getFMUstate"))
    assert fmu_log == core_log  # the FMU runs this mode's step logic, bit for bit
    # its saved state names the mode and the mode's own state, and restores the continuation
    body = json.loads(bytes(saved).partition(b"\n")[2])
    assert body["core"]["mode"] == number
    assert set(MODES[number].compensation.STATE) <= set(body["core"])
    d.ok("setFMUstate", d.ok("deSerializeFMUstate", saved))
    again = []
    for k in range(20, 40):
        d.set_inputs({"q_ref": 0.01 * k, "qd_ref": 0.1 - 0.005 * k, "qdd_ref": -0.3, "q": 0.0098 * k,
                      "qd": 0.099 - 0.005 * k})
        d.ok("doStep", k * H, H)
        again.append(tuple(d.get(outputs)))
    assert again == fmu_log[20:]
    d.free()
