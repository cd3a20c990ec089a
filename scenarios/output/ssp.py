"""Export one run of a scenario as an SSP 1.0 package (System Structure and Parameterization).

The package (a zip archive, ``.ssp``) holds::

    SystemStructure.ssd          the system: components, connectors, connections, experiment
    resources/<FMU>.fmu          each distinct FMU file of the scenario, byte for byte
    resources/<component>.ssv    the run's parameter values of one component (if it sets any)

``SystemStructure.ssd`` uses the SSP 1.0 namespaces with the prefixes
``ssd``, ``ssc`` and ``ssv``, and the libcosim annotation prefix ``osp``
(libcosim matches element names by prefix, so the prefixes are part of the
format it reads). Its parts:

* ``ssd:Component`` per component, in declared order, with one
  ``ssd:Connector`` per input, output and parameter of its FMU (``ssc:Real``
  with the FMU's unit, ``ssc:Integer``, ``ssc:Boolean``, ``ssc:String``; the
  units are defined in ``ssd:Units`` from the FMUs' unit definitions) and an
  ``ssd:ParameterBinding`` to its ``.ssv`` file when the run sets any of its values.
* ``resources/<component>.ssv``: exactly the values the servo-cosim master
  sets for that run in initialization mode (the scenario's ``parameters_file``,
  then its ``parameters``, then the run's overrides; array elements one by
  one); Real values are written with 17 significant digits at most, so they
  read back bit for bit.
* ``ssd:Connections`` from the scenario's connections.
* ``ssd:DefaultExperiment`` with the scenario's start and stop time [s] and the
  libcosim annotation ``<osp:FixedStepAlgorithm baseStepSize="h"/>`` (type
  ``com.opensimulationplatform``), the fixed communication step h [s].

What an SSP cannot say
----------------------
SSP 1.0 describes the system, not how a master orders the steps, and it has no
connection delay. libcosim's fixed-step algorithm steps every component from
the outputs of the previous communication point (Jacobi). Running the package
in libcosim therefore gives the scenario's Jacobi run with every ``delay``
removed: for a Gauss-Seidel scenario such as ``paper`` the plant applies each
torque one step (h) later than in the scenario's own run, and a connection
with ``delay = N`` is connected directly. :func:`caveats` words this for a
given scenario; the connection's ``description`` attribute in the SSD records
the delay it lost.

libcosim also keeps time on an integer nanosecond clock, and doStep gets
``t_k+1 - t_k``, not ``h`` (docs/timing.md#clocks). The master
with ``ordering = "jacobi"`` and ``clock="nanoseconds"`` reproduces a libcosim
run of the package bit for bit; with its default clock the two differ by
round-off, which the paper loop amplifies to about 1e-6 rad at slow velocity
reversals. A start time or step that is not a whole number of nanoseconds
would run with a different step in libcosim, so the export refuses it.
"""
from dataclasses import dataclass
from pathlib import Path
import xml.etree.ElementTree as ET
import zipfile

from fmpy import read_model_description

from servo_cosim.scenarios.language.clock import whole_nanoseconds
from servo_cosim.scenarios.output.results import atomic_write
from servo_cosim.scenarios.language.errors import ScenarioError, closest

__all__ = ["NAMESPACES", "OSP_ANNOTATION_TYPE", "SSD_NAME", "SspLayout", "run_name", "check_request", "layout", "caveats",
           "system_structure", "parameter_set", "export_ssp"]

#: Prefix -> namespace URI. libcosim reads the prefixes literally: keep them.
NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
#: ``ssc:Annotation`` type under which libcosim looks for its algorithm.
OSP_ANNOTATION_TYPE = "com.opensimulationplatform"
#: Name of the system structure file inside the package (the SSP default).
SSD_NAME = "SystemStructure.ssd"

_KINDS = {"input", "output", "parameter", "calculatedParameter"}  # FMI causalities that are SSP kinds
_CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String")
_BASE_UNIT_FIELDS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

for _prefix, _uri in NAMESPACES.items():
    ET.register_namespace(_prefix, _uri)


def _tag(prefix, name):
    return f"{{{NAMESPACES[prefix]}}}{name}"


def _real(value):
    """xs:double text of a finite float that reads back to the same double."""
    return repr(float(value))


@dataclass
class SspLayout:
    """Where each part of a system goes inside the package.

    Attributes
    ----------
    fmus : dict
        FMU file (pathlib.Path) -> archive name, ``"resources/FrictionJoint.fmu"``;
        a file used by several components is stored once.
    parameter_sets : dict
        Component name -> archive name of its ``.ssv`` file, for the
        components the run sets values of.
    """

    fmus: dict
    parameter_sets: dict


def run_name(scenario, run):
    """The name of the run an export writes: ``run``, checked, or the principal run when it is None.

    Raises
    ------
    ScenarioError
        No run of that name (the message lists the runs).
    """
    run = run or scenario.principal_run
    names = [r.name for r in scenario.runs]
    if run not in names:
        raise ScenarioError(scenario.path, "--run", f"no run named '{run}'{closest(run, names)}; "
                                                    f"runs: {', '.join(names)}")
    return run


def check_request(scenario, run, out):
    """Check an export request before anything is built; return the run's name.

    Parameters
    ----------
    scenario : servo_cosim.scenarios.language.scenario.Scenario
    run : str or None
        Run name; None means the principal run.
    out : str or pathlib.Path
        The package to write.

    Returns
    -------
    str

    Raises
    ------
    ScenarioError
        Unknown run (the message lists the runs), ``out`` not ending in ``.ssp``,
        a start time or step libcosim's nanosecond clock cannot hold.
    """
    run = run_name(scenario, run)
    out = Path(out)
    if out.suffix != ".ssp":
        raise ScenarioError(None, "--out", f"'{out}' must name a .ssp file (SSP tools tell a package "
                                           f"from a folder by that suffix), e.g. --out {out.stem or 'system'}.ssp")
    for key in ("start", "step"):
        try:
            whole_nanoseconds(getattr(scenario.experiment, key))
        except ValueError as error:
            raise ScenarioError(scenario.path, f"experiment.{key}", str(error)) from None
    return run


def layout(system, run):
    """The archive names of a system's FMUs and of one run's parameter sets (see :class:`SspLayout`)."""
    fmus, taken = {}, set()
    for component in system.components.values():
        path = component.fmu_path
        if path in fmus:
            continue
        stem, n = path.stem, 1
        while f"resources/{stem}.fmu" in taken:  # two different files with one name
            n += 1
            stem = f"{path.stem}_{n}"
        fmus[path] = f"resources/{stem}.fmu"
        taken.add(fmus[path])
    parameter_sets = {name: f"resources/{name}.ssv" for name in system.components if system.values[run][name]}
    return SspLayout(fmus, parameter_sets)


def caveats(system):
    """What running the package in libcosim (Jacobi, no delays) changes, one sentence each.

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System

    Returns
    -------
    list of str
        Empty when the scenario already uses Jacobi ordering without delays.
    """
    scenario = system.scenario
    notes = []
    if scenario.experiment.ordering != "jacobi":
        notes.append(f"'{scenario.name}' steps {scenario.experiment.ordering} (in the order "
                     f"{', '.join(system.components)}); SSP has no ordering and libcosim steps every "
                     f"component from the outputs of the previous communication point (Jacobi): there "
                     f"the package gives the Jacobi run, bit for bit the one of `servo-cosim run "
                     f"{scenario.name} --ordering jacobi --clock nanoseconds`, in which an input fed by a "
                     f"component declared before its own is one step older (the plant applies each torque "
                     f"one step later)")
    for connection in scenario.connections:
        if connection.delay:
            notes.append(f"{connection.key} ({connection.source} -> {connection.target}) has delay = "
                         f"{connection.delay}, which SSP 1.0 cannot express: the package connects it directly")
    return notes


def _units_and_variables(system):
    """``(units, variables)``: unit name -> BaseUnit and component -> {name: fmpy variable}."""
    descriptions, units, variables = {}, {}, {}
    for name, component in system.components.items():
        if component.fmu_path not in descriptions:
            descriptions[component.fmu_path] = read_model_description(str(component.fmu_path), validate=False)
        md = descriptions[component.fmu_path]
        for unit in md.unitDefinitions:
            if unit.baseUnit is not None:
                units.setdefault(unit.name, unit.baseUnit)  # one name, one unit: the first FMU's definition
        variables[name] = {v.name: v for v in md.modelVariables}
    return units, variables


def system_structure(system, run, layout_):
    """The ``SystemStructure.ssd`` of one run, as an element tree.

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System
    run : str
        Run name (its description goes into the system's description).
    layout_ : SspLayout
        Archive names of the FMUs and parameter sets.

    Returns
    -------
    xml.etree.ElementTree.ElementTree
    """
    scenario, experiment = system.scenario, system.experiment
    units, fmi_variables = _units_and_variables(system)
    used_units = set()

    root = ET.Element(_tag("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": scenario.name, "generationTool": "servo-cosim"})
    description = f"servo-cosim scenario '{scenario.name}', run '{run}'"
    if scenario.run(run).description:
        description += f": {scenario.run(run).description}"
    description += (f"; {experiment.ordering} ordering in servo-cosim, Jacobi in a fixed-step SSP master"
                    if experiment.ordering != "jacobi" else "; Jacobi ordering")
    sys_element = ET.SubElement(root, _tag("ssd", "System"), {"name": scenario.name, "description": description})
    elements = ET.SubElement(sys_element, _tag("ssd", "Elements"))
    for name, component in system.components.items():
        element = ET.SubElement(elements, _tag("ssd", "Component"), {
            "name": name, "type": "application/x-fmu-sharedlibrary",
            "source": layout_.fmus[component.fmu_path], "implementation": "CoSimulation"})
        connectors = ET.SubElement(element, _tag("ssd", "Connectors"))
        for variable in component.variables.values():
            if variable.causality not in _KINDS or variable.type not in _CONNECTOR_TYPES:
                continue  # local variables, and Enumerations, which libcosim cannot load
            connector = ET.SubElement(connectors, _tag("ssd", "Connector"),
                                      {"name": variable.name, "kind": variable.causality})
            attributes = {}
            unit = getattr(fmi_variables[name][variable.name], "unit", None)
            if variable.type == "Real" and unit in units:
                attributes["unit"] = unit
                used_units.add(unit)
            ET.SubElement(connector, _tag("ssc", variable.type), attributes)
        if name in layout_.parameter_sets:
            bindings = ET.SubElement(element, _tag("ssd", "ParameterBindings"))
            ET.SubElement(bindings, _tag("ssd", "ParameterBinding"), {"source": layout_.parameter_sets[name]})

    connections = ET.SubElement(sys_element, _tag("ssd", "Connections"))
    for connection in scenario.connections:
        attributes = {"startElement": connection.source.component, "startConnector": connection.source.variable,
                      "endElement": connection.target.component, "endConnector": connection.target.variable}
        if connection.delay:
            attributes["description"] = (f"delay = {connection.delay} communication steps in servo-cosim; "
                                         f"SSP 1.0 has no delay: connected directly")
        ET.SubElement(connections, _tag("ssd", "Connection"), attributes)

    if used_units:
        units_element = ET.SubElement(root, _tag("ssd", "Units"))
        for unit in sorted(used_units):
            unit_element = ET.SubElement(units_element, _tag("ssc", "Unit"), {"name": unit})
            base = units[unit]
            attributes = {f: str(getattr(base, f)) for f in _BASE_UNIT_FIELDS if getattr(base, f, 0)}
            if getattr(base, "factor", 1.0) != 1.0:
                attributes["factor"] = _real(base.factor)
            if getattr(base, "offset", 0.0) != 0.0:
                attributes["offset"] = _real(base.offset)
            ET.SubElement(unit_element, _tag("ssc", "BaseUnit"), attributes)

    default = ET.SubElement(root, _tag("ssd", "DefaultExperiment"),
                            {"startTime": _real(experiment.start), "stopTime": _real(experiment.stop)})
    annotations = ET.SubElement(default, _tag("ssd", "Annotations"))
    annotation = ET.SubElement(annotations, _tag("ssc", "Annotation"), {"type": OSP_ANNOTATION_TYPE})
    algorithm = ET.SubElement(annotation, _tag("osp", "Algorithm"))
    ET.SubElement(algorithm, _tag("osp", "FixedStepAlgorithm"), {"baseStepSize": _real(experiment.step)})
    ET.indent(root)
    return ET.ElementTree(root)


def parameter_set(system, run, component):
    """The ``.ssv`` parameter set of one component in one run, as an element tree.

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System
    run : str
        Run name; it is also the parameter set's name.
    component : str
        Component name.

    Returns
    -------
    xml.etree.ElementTree.ElementTree

    Raises
    ------
    ScenarioError
        A value of an FMI type SSP masters cannot set here (Enumeration).
    """
    root = ET.Element(_tag("ssv", "ParameterSet"), {"version": "1.0", "name": run})
    parameters = ET.SubElement(root, _tag("ssv", "Parameters"))
    for variable, value in system.values[run][component]:
        if variable.type == "Real":
            text = _real(value)
        elif variable.type == "Integer":
            text = str(int(value))
        elif variable.type == "Boolean":
            text = "true" if value else "false"
        elif variable.type == "String":
            text = str(value)
        else:
            raise ScenarioError(system.scenario.path, f"components.{component}.parameters.{variable.name}",
                                f"'{component}.{variable.name}' is an {variable.type}; the SSP export writes "
                                f"Real, Integer, Boolean and String values only")
        parameter = ET.SubElement(parameters, _tag("ssv", "Parameter"), {"name": variable.name})
        ET.SubElement(parameter, _tag("ssv", variable.type), {"value": text})
    ET.indent(root)
    return ET.ElementTree(root)


def _xml_bytes(tree):
    text = ET.tostring(tree.getroot(), encoding="unicode")
    return f'<?xml version="1.0" encoding="UTF-8"?>\n{text}\n'.encode("utf-8")


def export_ssp(system, out, run=None):
    """Write one run of a bound system as an SSP 1.0 package.

    The file appears atomically: the archive is written to a temporary file
    in the same folder and renamed over ``out`` only when complete.

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System
        The scenario bound to its FMUs (:func:`servo_cosim.scenarios.engine.fmus.load_system`).
    out : str or pathlib.Path
        The ``.ssp`` file to write; its folder is created when missing.
    run : str, optional
        Run name; default the scenario's principal run.

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    ScenarioError
        As :func:`check_request`; also for an Enumeration value and when ``out``
        cannot be written (the old file, if any, is left as it was).
    """
    run = check_request(system.scenario, run, out)
    out = Path(out)

    places = layout(system, run)
    members = [(SSD_NAME, _xml_bytes(system_structure(system, run, places)))]
    members += [(archive_name, _xml_bytes(parameter_set(system, run, name)))
                for name, archive_name in places.parameter_sets.items()]

    try:
        with atomic_write(out, binary=True) as stream, zipfile.ZipFile(stream, "w") as archive:
            for name, data in members:
                archive.writestr(name, data, compress_type=zipfile.ZIP_DEFLATED)
            for path, name in places.fmus.items():
                archive.write(path, name, compress_type=zipfile.ZIP_STORED)  # an FMU is a zip already
    except OSError as error:
        raise ScenarioError(None, "--out", f"cannot write '{out}': {error.strerror or error}") from None
    return out
