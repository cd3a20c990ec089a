"""Export one run of a scenario as a single FMI 2.0 co-simulation FMU (an FMU container).

The container is built by fmu-manipulation-toolbox (``FMUContainer``, the
engine of its ``fmucontainer`` command): it embeds the scenario's FMUs, links
them as the scenario's connections do and steps them itself at the
scenario's communication step. This module only translates the scenario into
the toolbox's rules and restores what the toolbox leaves out:

* embedded FMUs: one per component, in declared order, named after the
  component (``controller.fmu``, ...);
* links: the scenario's connections;
* start values: exactly the values the servo-cosim master sets for the run
  (parameter file, scenario, run overrides);
* outputs: the scenario's recorded variables (every output when it records
  all);
* inputs: every input no connection feeds (e.g. ``plant.tau_load``), and the
  parameters of every component without inputs (the reference: its
  ``amplitude``, ``frequency``, ...) as container parameters, so that a host
  drives the reference from outside;
* names: an exposed variable keeps its name in its FMU (``q``, ``tau``,
  ``amplitude``) when no other exposed variable has it, else it is
  ``component_variable``; the toolbox's own names ``component.variable`` are
  the local copies of linked outputs;
* ordering: ``gauss-seidel`` becomes the toolbox's sequential mode (the
  embedded FMUs step one after the other in declared order, each with the
  outputs just computed by those before it), ``jacobi`` its default mode
  (every FMU from the outputs of the previous step);
* afterwards, in ``modelDescription.xml``: the units of the embedded FMUs'
  variables (the toolbox writes none), their descriptions, and the scenario's
  start and stop time as the default experiment.

What a container cannot say: a connection ``delay`` (it is connected
directly; :func:`caveats` names each one).
"""
from dataclasses import dataclass
import logging
from pathlib import Path
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile

from fmpy import read_model_description

from servo_cosim.scenarios.output.results import atomic_write
from servo_cosim.scenarios.output.ssp import run_name
from servo_cosim.scenarios.language.errors import ScenarioError

__all__ = ["ContainerPlan", "check_request", "plan", "caveats", "export_container"]

_MODEL_DESCRIPTION = "modelDescription.xml"


@dataclass
class ContainerPlan:
    """The toolbox rules of one run (every name ``component.variable``).

    Attributes
    ----------
    links : list of (str, str, str, str)
        ``(source component, output, target component, input)``, the scenario's connections.
    outputs : list of (str, str)
        ``(component, variable)`` exposed as container outputs.
    inputs : list of (str, str)
        ``(component, variable)`` exposed as container inputs or parameters.
    names : dict
        ``(component, variable)`` -> the container variable's name, for every exposed one.
    start_values : list of (str, str, str)
        ``(component, variable, value as text)``.
    sequential : bool
        True for Gauss-Seidel ordering (the toolbox's sequential mode).
    """

    links: list
    outputs: list
    inputs: list
    start_values: list
    sequential: bool
    names: dict


def check_request(scenario, run, out):
    """Check an export request before anything is built; return the run's name.

    Raises
    ------
    ScenarioError
        Unknown run (the message lists the runs); ``out`` not a ``.fmu`` file whose
        stem is a C identifier (the container's model identifier, the name of its binary).
    """
    run = run_name(scenario, run)
    out = Path(out)
    if out.suffix != ".fmu":
        raise ScenarioError(None, "--out", f"'{out}' must name a .fmu file, e.g. --out {out.stem or 'loop'}.fmu")
    if not out.stem.isidentifier() or not out.stem.isascii():
        fixed = "".join(c if c.isascii() and (c.isalnum() or c == "_") else "_" for c in out.stem)
        fixed = fixed if fixed[:1].isalpha() else f"loop_{fixed}"
        raise ScenarioError(None, "--out", f"'{out.name}': the file name without .fmu becomes the container's "
                                           f"model identifier and must be a C identifier (letters, digits, _), "
                                           f"e.g. --out {out.with_name(fixed + '.fmu')}")
    return run


def _text(variable, value):
    if variable.type == "Real":
        return repr(float(value))
    if variable.type == "Boolean":
        return "true" if value else "false"
    if variable.type in ("Integer", "Enumeration"):
        return str(int(value))
    return str(value)


def plan(system, run):
    """The container rules of one run of a bound system (see :class:`ContainerPlan`)."""
    scenario = system.scenario
    connected = {(c.target.component, c.target.variable) for c in scenario.connections}
    links = [(c.source.component, c.source.variable, c.target.component, c.target.variable)
             for c in scenario.connections]
    if scenario.record:
        outputs = [(ref.component, ref.variable) for ref in scenario.record
                   if system.variable(ref).causality == "output"]
    else:
        outputs = [(name, v.name) for name, component in system.components.items()
                   for v in component.variables.values() if v.causality == "output"]
    inputs, start_values = [], []
    for name, component in system.components.items():
        variables = component.variables.values()
        is_source = not any(v.causality == "input" for v in variables)
        for variable in variables:
            if variable.causality == "input" and (name, variable.name) not in connected:
                inputs.append((name, variable.name))
            elif is_source and variable.causality == "parameter" and variable.variability != "constant":
                inputs.append((name, variable.name))
        set_here = {variable.name for variable, _ in system.values[run][name]}
        for variable, value in system.values[run][name]:
            start_values.append((name, variable.name, _text(variable, value)))
        for component_name, variable_name in inputs:  # an exposed value starts where the run starts it
            if component_name == name and variable_name not in set_here:
                variable = component.variables[variable_name]
                if variable.start is not None:
                    start_values.append((name, variable_name, _text(variable, variable.start)))
    exposed = outputs + inputs
    bare = [variable for _, variable in exposed]
    names = {(c, v): v if bare.count(v) == 1 else f"{c}_{v}" for c, v in exposed}
    return ContainerPlan(links, outputs, inputs, start_values,
                         sequential=scenario.experiment.ordering == "gauss-seidel", names=names)


def caveats(system):
    """What the container cannot reproduce of the scenario, one sentence each (empty: nothing)."""
    notes = []
    for connection in system.scenario.connections:
        if connection.delay:
            notes.append(f"{connection.key} ({connection.source} -> {connection.target}) has delay = "
                         f"{connection.delay}, which an FMU container cannot express: it is connected directly")
    return notes


def _restore_declarations(xml_bytes, system, plan_, start, stop):
    """The container's modelDescription.xml with the embedded variables' units and descriptions restored.

    The toolbox names container variables as this module asked
    (``component.variable``); each gets the ``unit`` (and ``displayUnit``) and the
    description its embedded FMU declares, and ``<UnitDefinitions>`` the
    units used. The default experiment gets the scenario's start and stop time.
    """
    root = ET.fromstring(xml_bytes)
    declared, unit_definitions = {}, {}
    for name, component in system.components.items():
        md = read_model_description(str(component.fmu_path), validate=False)
        for unit in md.unitDefinitions:
            unit_definitions.setdefault(unit.name, unit)
        declared[name] = {v.name: v for v in md.modelVariables}
    exposed = {name: where for where, name in plan_.names.items()}
    exposed.update({f"{c.lower()}.{v}": (c, v) for c in declared for v in declared[c]})  # the links' locals
    used = set()
    for element in root.iter("ScalarVariable"):
        where = exposed.get(element.get("name"))
        if where is None or where[1] not in declared[where[0]]:
            continue
        variable = declared[where[0]][where[1]]
        if variable.description:
            element.set("description", variable.description)
        real = element.find("Real")
        if real is not None and variable.unit:
            real.set("unit", variable.unit)
            used.add(variable.unit)
    if used:
        units = ET.Element("UnitDefinitions")
        for name in sorted(used):
            unit = ET.SubElement(units, "Unit", {"name": name})
            base = unit_definitions[name].baseUnit if name in unit_definitions else None
            if base is not None:
                attributes = {f: str(getattr(base, f)) for f in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                              if getattr(base, f, 0)}
                if getattr(base, "factor", 1.0) != 1.0:
                    attributes["factor"] = repr(float(base.factor))
                if getattr(base, "offset", 0.0) != 0.0:
                    attributes["offset"] = repr(float(base.offset))
                ET.SubElement(unit, "BaseUnit", attributes)
        children = list(root)
        after = max(i for i, child in enumerate(children) if child.tag in ("ModelExchange", "CoSimulation"))
        root.insert(after + 1, units)
    structure = root.find("ModelStructure")
    initial_unknowns = structure.find("InitialUnknowns") if structure is not None else None
    if initial_unknowns is not None:  # FMI 2.0: outputs with initial="exact" are no initial unknowns
        exact = {str(i) for i, element in enumerate(root.find("ModelVariables"), start=1)
                 if element.get("initial") == "exact"}
        for unknown in list(initial_unknowns):
            if unknown.get("index") in exact:
                initial_unknowns.remove(unknown)
        if not len(initial_unknowns):
            structure.remove(initial_unknowns)
    experiment = root.find("DefaultExperiment")
    if experiment is not None:
        experiment.set("startTime", repr(float(start)))
        experiment.set("stopTime", repr(float(stop)))
    scenario = system.scenario
    root.set("description", f"servo-cosim scenario '{scenario.name}' as one FMU ({root.get('description')})")
    ET.indent(root)
    return f'<?xml version="1.0" encoding="UTF-8"?>\n{ET.tostring(root, encoding="unicode")}\n'.encode()


def _build(system, rules, identifier):
    """The archive members ``(ZipInfo, bytes)`` of the container fmu-manipulation-toolbox builds."""
    from fmu_manipulation_toolbox.container import FMUContainer, FMUContainerError

    experiment = system.experiment
    with tempfile.TemporaryDirectory(prefix="servo-cosim-container-") as folder:
        folder = Path(folder)
        for name, component in system.components.items():
            shutil.copyfile(component.fmu_path, folder / f"{name}.fmu")
        try:
            container = FMUContainer(identifier, folder, fmi_version=2)
            for name in system.components:  # declared order: the order of the sequential mode
                container.get_fmu(f"{name}.fmu")
            for source, output, target, input_ in rules.links:
                container.add_link(f"{source}.fmu", output, f"{target}.fmu", input_)
            for component, variable in rules.outputs:
                container.add_output(f"{component}.fmu", variable, rules.names[component, variable])
            for component, variable in rules.inputs:
                container.add_input(rules.names[component, variable], f"{component}.fmu", variable)
            for component, variable, value in rules.start_values:
                container.add_start_value(f"{component}.fmu", variable, value)
            container.start_time, container.stop_time = experiment.start, experiment.stop
            container.make_fmu(f"{identifier}.fmu", step_size=experiment.step, sequential=rules.sequential)
        except FMUContainerError as error:
            raise ScenarioError(system.scenario.path, None, f"fmu-manipulation-toolbox refused the container: "
                                                            f"{error}") from None
        with zipfile.ZipFile(folder / f"{identifier}.fmu") as archive:
            return [(info, archive.read(info)) for info in archive.infolist()]


def export_container(system, out, run=None):
    """Write one run of a bound system as one FMI 2.0 co-simulation FMU built by fmu-manipulation-toolbox.

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System
        The scenario bound to its FMUs (:func:`servo_cosim.scenarios.engine.fmus.load_system`).
    out : str or pathlib.Path
        The ``.fmu`` file to write (replaced atomically); its folder is created when missing.
    run : str, optional
        Run name; default the scenario's principal run.

    Returns
    -------
    ContainerPlan
        The rules the container was built from.

    Raises
    ------
    ScenarioError
        As :func:`check_request`; also when the toolbox refuses a rule (its
        message quoted) and when ``out`` cannot be written.
    """
    run = check_request(system.scenario, run, out)
    out = Path(out)
    experiment = system.experiment
    rules = plan(system, run)
    toolbox_log = logging.getLogger("fmu_manipulation_toolbox")
    level = toolbox_log.level
    toolbox_log.setLevel(logging.ERROR)  # its info lines are not ours to print
    try:
        members = _build(system, rules, out.stem)
    finally:
        toolbox_log.setLevel(level)
    try:
        with atomic_write(out, binary=True) as stream, zipfile.ZipFile(stream, "w") as archive:
            for info, data in members:
                if info.filename == _MODEL_DESCRIPTION:
                    data = _restore_declarations(data, system, rules, experiment.start, experiment.stop)
                archive.writestr(info, data, compress_type=info.compress_type)
    except OSError as error:
        raise ScenarioError(None, "--out", f"cannot write '{out}': {error.strerror or error}") from None
    return rules
