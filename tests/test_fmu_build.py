"""The built FMUs: valid, self-describing, and faithful to the core declarations."""
import os
import stat
import zipfile
from dataclasses import fields
from xml.etree import ElementTree

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from servo_cosim import build_fmus
from servo_cosim.fmu_src import default_fmu_dir


@pytest.fixture(scope="session")
def fmus():
    """Paths of the built FMUs, rebuilt when stale."""
    stale = [name for name in build_fmus.FMUS if build_fmus.is_stale(name)]
    if stale:
        build_fmus.build(stale)
    return {name: default_fmu_dir() / f"{name}.fmu" for name in build_fmus.FMUS}


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_fmpy_validate_finds_no_problem(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_the_fmu_file_has_a_plain_files_permissions(fmus, name):
    # readable by whoever may read a new file here (the build's temporary files are private)
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(fmus[name].stat().st_mode) == 0o666 & ~mask


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_every_variable_has_description_and_real_unit(fmus, name):
    md = read_model_description(str(fmus[name]))
    assert md.coSimulation.modelIdentifier == name
    for variable in md.modelVariables:
        assert variable.description, f"{name}.{variable.name} has no description"
        if variable.type == "Real":
            assert variable.unit, f"{name}.{variable.name} has no unit"
            assert variable.unit in {u.name for u in md.unitDefinitions}


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_start_values_are_the_core_defaults_and_the_baked_set(fmus, name):
    """The core's defaults, but for the parameter file baked into the controller (the paper's set)."""
    cls = build_fmus.slave_class(name)
    defaults = cls.parameters_class()
    baked = (build_fmus.start_values(name) or {"values": {}})["values"]
    md = read_model_description(str(fmus[name]))
    by_name = {v.name: v for v in md.modelVariables}
    specs = build_fmus.variables_of(name)
    assert [v.name for v in md.modelVariables] == [s.name for s in specs]
    for spec in specs:
        if spec.causality != "parameter":
            continue
        value = getattr(defaults, spec.attribute)
        if spec.index is not None:
            value = value[spec.index]
        value = baked.get(spec.name, value)
        assert float(by_name[spec.name].start) == value, spec.name  # exact


def test_every_parameter_field_declares_unit_and_description():
    for name in build_fmus.FMUS:
        cls = build_fmus.slave_class(name)
        for f in fields(cls.parameters_class):
            assert "unit" in f.metadata and f.metadata.get("description"), f"{name}: field {f.name}"


def test_units_are_declared_with_base_units(fmus):
    with zipfile.ZipFile(fmus["FrictionJoint"]) as archive:
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    units = {u.get("name"): u.find("BaseUnit").attrib for u in root.find("UnitDefinitions")}
    assert units["N.m"] == {"kg": "1", "m": "2", "s": "-2"}
    assert units["rad/s"] == {"rad": "1", "s": "-1"}
