"""min/max in modelDescription.xml come from the declarations validate() enforces; the FMU checkers agree.

For every parameter with a declared range: the model description's ``min`` and
``max`` are the declared bounds, the page lists them, a value on the inclusive
side of a bound passes the core's ``validate()`` and the nearest double outside
is refused. ``fmpy validate`` and fmu-manipulation-toolbox's ``fmutool -check``
find no problem in any FMU.
"""
import dataclasses
import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmpy.validation import validate_fmu

from servo_cosim import build_fmus

NAMES = list(build_fmus.FMUS)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    dest = tmp_path_factory.mktemp("ranged_fmus")
    build_fmus.build(dest=dest)
    return dest


def declared_elements(fmu):
    with zipfile.ZipFile(fmu) as archive:
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    return {variable.get("name"): variable[0] for variable in root.iter("ScalarVariable")}


@pytest.mark.parametrize("name", NAMES)
def test_model_description_ranges_are_the_declared_ones(built, name):
    elements = declared_elements(built / f"{name}.fmu")
    ranged = 0
    for spec in build_fmus.variables_of(name):
        element = elements[spec.name]
        for attribute, bound in (("min", spec.minimum), ("max", spec.maximum)):
            if bound is None:
                assert element.get(attribute) is None, (spec.name, attribute)
            else:
                ranged += 1
                assert float(element.get(attribute)) == bound, (spec.name, attribute)
                if element.tag == "Integer":
                    assert element.get(attribute) == str(bound)
    assert ranged >= 6, "too few declared ranges"


def choices(name):
    """Integer parameters with a declared range of a few values (the enumerations)."""
    return {spec.name: spec for spec in build_fmus.variables_of(name)
            if spec.type_name == "Integer" and spec.minimum is not None and spec.maximum is not None
            and spec.maximum - spec.minimum < 8}


@pytest.mark.parametrize("name, variable", [("FrictionJoint", "friction_model"),
                                            ("FuzzyFrictionController", "mode"),
                                            ("FuzzyFrictionController", "velocity_source"),
                                            ("ReferenceTrajectory", "profile")])
def test_every_integer_choice_is_named_in_the_description(name, variable):
    spec = choices(name)[variable]
    for value in range(spec.minimum, spec.maximum + 1):
        assert f"{value} " in spec.description, (variable, value)


def core_parameters(name):
    cls = build_fmus.slave_class(name)
    return cls.parameters_class, build_fmus.start_values_by_name(name, build_fmus.start_values(name))


@pytest.mark.parametrize("name", NAMES)
def test_validate_enforces_exactly_the_declared_range(name):
    parameters_class, _ = core_parameters(name)
    fields = {f.name: f for f in dataclasses.fields(parameters_class)}
    checked = 0
    for spec in build_fmus.variables_of(name):
        if spec.causality != "parameter" or spec.index is not None:
            continue
        integer = spec.type_name == "Integer"
        outside, inside = [], []
        if spec.minimum is not None:
            edge = spec.minimum
            if spec.minimum_excluded:
                outside.append(edge)
                inside.append(edge + 1 if integer else math.nextafter(edge, math.inf))
            else:
                outside.append(edge - 1 if integer else math.nextafter(edge, -math.inf))
                inside.append(edge)
        if spec.maximum is not None:
            outside.append(spec.maximum + 1 if integer else math.nextafter(spec.maximum, math.inf))
            inside.append(spec.maximum)
        reasons = set()  # what validate() says after the value: the declared range in words
        for value in outside:
            parameters = parameters_class()
            setattr(parameters, spec.attribute, value)
            with pytest.raises(ValueError, match=rf"\b{spec.name} = ") as error:
                parameters.validate()
            reasons.add(str(error.value).split(repr(value), 1)[1])
            checked += 1
        for value in inside:
            parameters = parameters_class()
            setattr(parameters, spec.attribute, value)
            try:
                parameters.validate()
            except ValueError as error:  # another (cross-field, law-dependent) rule may refuse it, not this one
                assert str(error).split(repr(value), 1)[-1] not in reasons, error
        assert fields[spec.attribute].metadata.get("min") == spec.minimum
    assert checked >= 6


@pytest.mark.parametrize("name", NAMES)
def test_page_lists_the_ranges(built, name):
    from test_fmu_documentation import Page, read_member
    from servo_cosim.fmu_src import documentation

    ranges = Page(read_member(built / f"{name}.fmu", documentation.PAGE).decode("utf-8")).ranges()
    for spec in build_fmus.variables_of(name):
        low, high = ranges[spec.name]
        if spec.minimum is None:
            assert low == ""
        else:
            assert low == repr(spec.minimum) + (" (excluded)" if spec.minimum_excluded else "")
        assert high == ("" if spec.maximum is None else repr(spec.maximum))


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_finds_no_problem(built, name):
    assert validate_fmu(str(built / f"{name}.fmu")) == []


@pytest.mark.parametrize("name", NAMES)
def test_fmutool_check_finds_no_problem(built, name):
    fmutool = shutil.which("fmutool") or str(Path(sys.executable).parent / "fmutool")
    if not Path(fmutool).exists():
        pytest.skip("fmutool (pip package fmu-manipulation-toolbox, in the test extras) is not installed")
    result = subprocess.run([fmutool, "-input", str(built / f"{name}.fmu"), "-check"], capture_output=True,
                            text=True, timeout=300)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "This FMU seems to be compliant with FMI-2.0" in output, output
    assert "No semantic error against the FMI-2 standard" in output, output
    assert "ERROR" not in output and "WARNING" not in output, output


def test_a_scenario_value_outside_the_declared_range_is_refused_when_it_loads(tmp_path):
    """The scenario loader reads min/max from the model description: no run starts."""
    from servo_cosim.scenarios.engine.fmus import load_system
    from servo_cosim.scenarios.language.errors import ScenarioError
    from servo_cosim.scenarios.language.scenario import load

    scenario = load("paper", stop=0.01)
    scenario.run("pd_only").parameters["controller"] = {"mode": 9}
    with pytest.raises(ScenarioError, match=r"mode: 9 is outside the range the FMU declares for 'mode': 1\.\.5"):
        load_system(scenario)
