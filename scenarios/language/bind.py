"""Binding a scenario to its FMUs: every name, type, range and causality checked against the model descriptions.

:func:`bind` turns a loaded :class:`~servo_cosim.scenarios.language.scenario.Scenario` and
the model descriptions of its FMUs into a :class:`System`, everything a
master needs, checked and picklable.
"""
from dataclasses import dataclass, fields
import functools
from pathlib import Path
import re

from servo_cosim.controller.parameters import ControllerParameters
from servo_cosim.controller.trajectory import TrajectoryParameters
from servo_cosim.plant.parameters import JointParameters
from servo_cosim.scenarios.language.errors import closest, kind_of
from servo_cosim.scenarios.language.scenario import Checker, Scenario, VariableRef

__all__ = ["Variable", "BoundComponent", "System", "bind"]


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable of a model description (the fields the master needs)."""

    name: str
    value_reference: int
    type: str  # "Real", "Integer", "Enumeration", "Boolean", "String"
    causality: str
    variability: str
    start: object = None
    min: object = None  # declared range, as written in the XML (None: none declared)
    max: object = None
    unit: str = None  # as declared (of the variable or its type), None when none is
    min_excluded: bool = False  # ``min`` itself is refused (FMI's min is inclusive; see excluded_minima)


@dataclass
class BoundComponent:
    """A component with its FMU file, identifiers and variables."""

    name: str
    fmu_path: Path
    model_identifier: str
    guid: str
    variables: dict  # name -> Variable


@dataclass
class System:
    """A scenario bound to its FMUs: everything a master needs, checked, picklable.

    ``values[run_name][component]`` is the list of ``(Variable, value)`` to
    set in initialization mode for that run, values already converted to the
    variable's type.
    """

    scenario: Scenario
    components: dict  # name -> BoundComponent, in declared order
    values: dict

    @property
    def experiment(self):
        return self.scenario.experiment

    def variable(self, ref):
        """The :class:`Variable` a :class:`VariableRef` names."""
        return self.components[ref.component].variables[ref.variable]

    def value(self, run, ref):
        """The value ``run`` gives a parameter or input: its setting, else the FMU's start value.

        Returns
        -------
        float, int, bool, str or None
            None when neither the scenario nor the model description gives one.
        """
        for variable, value in self.values[run][ref.component]:
            if variable.name == ref.variable:
                return value
        variable = self.variable(ref)
        if variable.start is None:
            return None
        # fmpy gives start values as written in the XML: convert to the variable's type
        if variable.type in ("Integer", "Enumeration"):
            return int(variable.start)
        if variable.type == "Real":
            return float(variable.start)
        return variable.start


#: The parameter classes of the servo-cosim FMUs (model identifier -> dataclass). A field whose
#: declared lower bound is excluded (``min_open``: J > 0) is written as FMI's inclusive ``min``;
#: :func:`bind` refuses a value on that bound before any FMU is instantiated.
PARAMETER_CLASSES = {
    "FrictionJoint": JointParameters,
    "FuzzyFrictionController": ControllerParameters,
    "ReferenceTrajectory": TrajectoryParameters,
}


@functools.lru_cache(maxsize=None)
def excluded_minima(model_identifier):
    """FMI names of the scalar parameters of a servo-cosim FMU whose lower bound is excluded.

    Returns
    -------
    frozenset of str
        Empty for an FMU that is not one of :data:`PARAMETER_CLASSES`.
    """
    cls = PARAMETER_CLASSES.get(model_identifier)
    if cls is None:
        return frozenset()
    # the FMI name drops a trailing underscore (lambda_ -> lambda), as the slaves declare them
    return frozenset(f.name.removesuffix("_") for f in fields(cls)
                     if f.metadata.get("min_open") and "size" not in f.metadata)


def _describe(variable):
    return f"{variable.causality} {variable.type}"


def bind(scenario, fmu_paths, model_descriptions):
    """Check a scenario against its FMUs' model descriptions.

    Parameters
    ----------
    scenario : Scenario
    fmu_paths : dict
        Component name -> path of its FMU file.
    model_descriptions : dict
        Component name -> ``fmpy.model_description.ModelDescription``.

    Returns
    -------
    System

    Raises
    ------
    ScenarioError
        Unknown variable (with the closest names), an output used as an
        input or the reverse, a connection between different types, a
        parameter value of the wrong type or outside its declared range (or
        beyond 32 bits for an Integer), a constant set, a recorded parameter,
        an FMU that is not for co-simulation.
    """
    check = Checker(scenario.path)
    components = {}
    for name, component in scenario.components.items():
        md = model_descriptions[name]
        if md.coSimulation is None:
            check.fail(f"components.{name}.fmu", f"{fmu_paths[name]} is not a co-simulation FMU (model exchange "
                                                 f"only); servo-cosim runs FMI 2.0 co-simulation FMUs")
        open_low = excluded_minima(md.coSimulation.modelIdentifier)
        variables = {v.name: Variable(v.name, v.valueReference, v.type, v.causality, v.variability, v.start,
                                      v.min, v.max, v.unit or getattr(v.declaredType, "unit", None),
                                      v.name in open_low and v.min is not None)
                     for v in md.modelVariables}
        components[name] = BoundComponent(name, Path(fmu_paths[name]), md.coSimulation.modelIdentifier,
                                          md.guid, variables)

    def lookup(ref, key, causalities, role):
        component = components[ref.component]
        variable = component.variables.get(ref.variable)
        if variable is None:
            names = [v for v, var in component.variables.items() if var.causality in causalities]
            check.fail(key, f"{component.model_identifier} ('{ref.component}') has no variable "
                            f"'{ref.variable}'{closest(ref.variable, names)}; its {role}s: {', '.join(names)}")
        if variable.causality not in causalities:
            check.fail(key, f"'{ref}' is {_describe(variable)}; expected {role}")
        return variable

    connected = {}
    for connection in scenario.connections:
        source = lookup(connection.source, f"{connection.key}.from", ("output",), "output")
        target = lookup(connection.target, f"{connection.key}.to", ("input",), "input")
        if source.type != "Real" or target.type != "Real":
            check.fail(connection.key, f"'{connection.source}' ({source.type}) -> '{connection.target}' "
                                       f"({target.type}): only Real connections are supported")
        connected[connection.target] = connection.source
    for i, ref in enumerate(scenario.record):
        variable = lookup(ref, f"record.variables[{i + 1}]", ("output", "input"), "output or input")
        if variable.type != "Real":
            check.fail(f"record.variables[{i + 1}]", f"'{ref}' is {variable.type}; only Real variables "
                                                     f"can be recorded")
    if scenario.metrics is not None:
        for name in ("reference", "position", "reference_velocity"):
            variable = lookup(getattr(scenario.metrics, name), f"metrics.{name}", ("output",), "output")
            if variable.type != "Real":
                check.fail(f"metrics.{name}", f"'{getattr(scenario.metrics, name)}' is {variable.type}; "
                                              f"expected a Real output")
        if scenario.metrics.mode is not None:
            lookup(scenario.metrics.mode, "metrics.mode", ("parameter",), "parameter")

    values = {}
    for number, run in enumerate(scenario.runs, start=1):
        per_component = {}
        for name, component in components.items():
            merged = [(f"components.{name}.parameters", scenario.components[name].parameters),
                      (f"runs[{number}].parameters.{name}", run.parameters.get(name, {})),
                      (f"--set {name}", scenario.settings.get(name, {}))]
            settings = {}
            origins = scenario.components[name].origins
            for key, table in merged:
                for variable_name, value in table.items():
                    where = origins.get(variable_name) if table is scenario.components[name].parameters else None
                    for variable, converted in _expand(check, component, variable_name, value,
                                                       where or f"{key}.{variable_name}", connected):
                        settings[variable.name] = (variable, converted)
            per_component[name] = list(settings.values())
        values[run.name] = per_component
    return System(scenario, components, values)


def _expand(check, component, name, value, key, connected):
    """``[(Variable, converted value)]`` for one ``name = value`` entry.

    An array sets ``name[1]``, ``name[2]``, ... up to its length: the whole array or a leading part.
    """
    if isinstance(value, list):
        elements = sorted((int(m.group(1)), v) for v_name, v in component.variables.items()
                          if (m := re.fullmatch(re.escape(name) + r"\[(\d+)\]", v_name)))
        if not elements:
            if name in component.variables:
                check.fail(key, f"'{name}' is a scalar; expected one value, got an array")
            _unknown_settable(check, component, name, key)
        if not 1 <= len(value) <= len(elements):
            check.fail(key, f"'{name}' has {len(elements)} elements ({name}[1]..{name}[{len(elements)}]); "
                            f"got an array of {len(value)} values (give the leading 1 to {len(elements)})")
        # a leading part: the elements after it keep their values (the FMU's start values or earlier settings)
        return [(variable, _convert(check, variable, x, f"{key}[{i + 1}]"))
                for i, ((_, variable), x) in enumerate(zip(elements, value))]
    variable = component.variables.get(name)
    if variable is None:
        _unknown_settable(check, component, name, key)
    if variable.causality not in ("parameter", "input"):
        check.fail(key, f"'{component.name}.{name}' is {_describe(variable)}; only parameters and "
                        f"input start values can be set")
    if variable.variability == "constant":
        check.fail(key, f"'{component.name}.{name}' is a constant of the FMU; it cannot be set")
    if variable.causality == "input" and VariableRef(component.name, name) in connected:
        check.fail(key, f"input '{component.name}.{name}' is connected to "
                        f"'{connected[VariableRef(component.name, name)]}'; it cannot also be set")
    return [(variable, _convert(check, variable, value, key))]


def _in_range(check, variable, value, key):
    """``value``, if inside the range the model description declares for ``variable`` (min, max)."""
    low = None if variable.min is None else float(variable.min)
    high = None if variable.max is None else float(variable.max)
    if (low is not None and value < low) or (high is not None and value > high):
        declared = f"{variable.min if low is not None else '-inf'}..{variable.max if high is not None else 'inf'}"
        check.fail(key, f"{value!r} is outside the range the FMU declares for '{variable.name}': {declared}")
    if variable.min_excluded and value == low:
        unit = f" {variable.unit}" if variable.unit and variable.unit != "1" else ""
        check.fail(key, f"{value!r} is on the excluded lower bound of '{variable.name}': it must be > "
                        f"{variable.min}{unit}")
    return value


def _unknown_settable(check, component, name, key):
    names = [v.name for v in component.variables.values() if v.causality in ("parameter", "input")]
    arrays = sorted({n.split("[")[0] for n in names if n.endswith("]")})
    hint = closest(name, names + arrays)
    check.fail(key, f"{component.model_identifier} ('{component.name}') has no parameter or input "
                    f"'{name}'{hint}; its parameters and inputs: "
                    f"{', '.join(n for n in names if not n.endswith(']'))}"
                    + (f", arrays {', '.join(arrays)}" if arrays else ""))


def _convert(check, variable, value, key):
    """``value`` as the FMI type of ``variable``, or a clear error."""
    kind = variable.type
    if kind == "Real":
        return _in_range(check, variable, check.number(value, key, f"a Real value for '{variable.name}', e.g. 0.5"),
                         key)
    if kind in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not isinstance(value, int):
            example = int(value) if isinstance(value, float) and value.is_integer() else 1
            check.fail(key, f"'{variable.name}' is an {kind}; got {value!r} ({kind_of(value)}); "
                            f"write a whole number without a decimal point, e.g. {example}")
        if not -2 ** 31 <= value < 2 ** 31:  # fmi2Integer is 32 bits: ctypes would silently wrap it
            check.fail(key, f"'{variable.name}' is an {kind} (32 bits); {value} is outside "
                            f"{-2 ** 31}..{2 ** 31 - 1}")
        return _in_range(check, variable, value, key)
    if kind == "Boolean":
        if not isinstance(value, bool):
            check.fail(key, f"'{variable.name}' is a Boolean; got {value!r} ({kind_of(value)}); write true or false")
        return value
    if kind == "String":
        return check.string(value, key, f"a string for '{variable.name}'")
    check.fail(key, f"'{variable.name}' has FMI type {kind}, which the master cannot set")
