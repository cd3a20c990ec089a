"""Map a core object's declared ports and parameters to FMI 2.0 variables.

Every FMU of servo-cosim is a thin pythonfmu slave around a pure-Python core
(``plant.FrictionJoint``, ``controller.FuzzyFrictionController``,
``controller.ReferenceTrajectory``). A core declares, in one place each:

* ``INPUTS``: tuples ``(name, unit, description, start)``,
* ``OUTPUTS``: tuples ``(name, unit, description)``,
* its parameters dataclass, whose fields carry ``metadata={"unit": ...,
  "description": ...}`` and, for arrays, ``"size": N``.

:func:`variable_specs` turns those declarations into the FMI variable list;
:class:`CoreSlave` registers exactly that list with pythonfmu, and
``build_fmus.py`` reads the same list to write units into
``modelDescription.xml``. There is no second list to keep in sync.

This module runs inside the FMUs: standard library and pythonfmu only.
"""
from dataclasses import dataclass, fields
from functools import partial
import operator
from typing import Optional

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real


# pythonfmu 0.7 re-executes the slave module at every fmi2Instantiate to find the
# slave class, then releases a reference to the module's namespace that it never
# took (findClass in PySlaveInstance.cpp calls Py_DECREF on the borrowed result of
# PyModule_GetDict; upstream issue NTNU-IHB/PythonFMU#228). A few instances later
# the namespace is freed under the live module and the host crashes. Every slave
# module calls hold_namespace(globals()) at module level: that line runs once per
# instantiation, just before the stray release, so the counts balance.
_HELD_NAMESPACES = []


def hold_namespace(namespace):
    """Keep one extra reference to a slave module's namespace (see above)."""
    _HELD_NAMESPACES.append(namespace)


@dataclass(frozen=True)
class VariableSpec:
    """One FMI scalar variable derived from a core declaration.

    Attributes
    ----------
    name : str
        FMI name, e.g. ``"tau"`` or ``"rule_velocity[3]"`` (structured naming).
    causality : str
        ``"parameter"``, ``"input"`` or ``"output"``.
    type_name : str
        ``"Real"`` or ``"Integer"``.
    unit : str
        SI unit in FMI notation (``"N.m"``, ``"rad/s"``); ``""`` for none.
    description : str
        One-line description.
    attribute : str
        Parameter field or core attribute that holds the value.
    index : int or None
        Position in a list parameter (0-based), None for scalars.
    start : float or int or None
        Start value of an input (parameters take theirs from the dataclass).
    """

    name: str
    causality: str
    type_name: str
    unit: str
    description: str
    attribute: str
    index: Optional[int] = None
    start: Optional[float] = None


def fmi_name(field_name):
    """FMI name of a parameter field: a trailing underscore (``lambda_``) is dropped."""
    return field_name[:-1] if field_name.endswith("_") else field_name


def variable_specs(core_class, parameters_class):
    """List the FMI variables of a core, in value-reference order.

    Parameters
    ----------
    core_class : type
        Core class with ``INPUTS`` and ``OUTPUTS`` declarations.
    parameters_class : type
        Dataclass of the core's parameters.

    Returns
    -------
    list of VariableSpec
        Inputs, then outputs, then parameters (arrays expanded to
        ``name[1]`` .. ``name[size]``).
    """
    specs = []
    for name, unit, description, start in core_class.INPUTS:
        specs.append(VariableSpec(name, "input", "Real", unit, description, name, start=start))
    for name, unit, description in core_class.OUTPUTS:
        specs.append(VariableSpec(name, "output", "Real", unit, description, name))
    defaults = parameters_class()
    for f in fields(parameters_class):
        unit = f.metadata["unit"]
        description = f.metadata["description"]
        value = getattr(defaults, f.name)
        if isinstance(value, list):
            element_type = "Integer" if value and isinstance(value[0], int) and not isinstance(value[0], bool) else "Real"
            for i in range(f.metadata["size"]):
                specs.append(VariableSpec(
                    f"{fmi_name(f.name)}[{i + 1}]", "parameter", element_type, unit,
                    f"{description} (element {i + 1})", f.name, index=i))
        else:
            type_name = "Integer" if isinstance(value, int) and not isinstance(value, bool) else "Real"
            specs.append(VariableSpec(fmi_name(f.name), "parameter", type_name, unit, description, f.name))
    return specs


class CoreSlave(Fmi2Slave):
    """pythonfmu slave that exposes one core object; subclasses name the core.

    A subclass sets ``core_class``, ``parameters_class`` and the FMU's
    ``description``; its class name is the FMU's model identifier. The slave
    holds no physics: parameters are written into ``core.parameters``, inputs
    into core attributes, ``core.reset()`` runs when initialization ends and
    ``core.step(h)`` on every doStep.
    """

    core_class = None
    parameters_class = None
    author = "servo-cosim"
    license = "MIT"
    _CACHED_TUPLES = 64  # reference tuples cached per slave by get_real (a master uses a few)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.start_time = 0.0
        self.core = self.core_class(self.parameters_class())
        # value reference -> getter / setter, per FMI type: the get/set calls of
        # every communication step go straight to them (see get_real).
        self._getters = {"Real": {}, "Integer": {}}
        self._setters = {"Real": {}, "Integer": {}}
        # inputs and outputs are plain attributes of the core: value reference -> name
        self._port_attribute = {}
        # tuple of value references -> (operator.attrgetter, several), for get_real
        # calls that read ports only (every communication step's calls)
        self._port_readers = {}
        for spec in variable_specs(self.core_class, self.parameters_class):
            variable = self._fmi_variable(spec)
            self.register_variable(variable)
            self._getters[spec.type_name][variable.value_reference] = variable.getter
            if variable.setter is not None:
                self._setters[spec.type_name][variable.value_reference] = variable.setter
            if spec.causality in ("input", "output"):
                self._port_attribute[variable.value_reference] = spec.attribute

    def _fmi_variable(self, spec):
        """Build the pythonfmu variable for ``spec`` with its getter and setter.

        pythonfmu's runtime hands over Python floats for Real and ints for
        Integer values, so inputs and scalar parameters are set with a plain
        ``setattr``; accessors are ``functools.partial`` objects, cheaper to
        call than lambdas on the per-step path.
        """
        core = self.core
        variable_type = Real if spec.type_name == "Real" else Integer
        if spec.causality == "input":
            return variable_type(
                spec.name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                description=spec.description, start=spec.start,
                getter=partial(getattr, core, spec.attribute),
                setter=partial(setattr, core, spec.attribute))
        if spec.causality == "output":
            return variable_type(
                spec.name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                initial=Fmi2Initial.exact, description=spec.description,
                getter=partial(getattr, core, spec.attribute))
        parameters = core.parameters
        if spec.index is None:
            getter = partial(getattr, parameters, spec.attribute)
            setter = partial(setattr, parameters, spec.attribute)
        else:
            array = getattr(parameters, spec.attribute)
            getter = partial(array.__getitem__, spec.index)
            setter = partial(array.__setitem__, spec.index)
        return variable_type(
            spec.name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            description=spec.description, getter=getter, setter=setter)

    def _not_a_variable(self, type_name, missing):
        return TypeError(f"{self.modelName}: value reference {missing.args[0]} is not a "
                         f"{type_name} variable that can be accessed this way")

    # pythonfmu's own get/set check every variable's type on every call; these
    # read the prebuilt tables instead (same values, about half the cost). A
    # master reads the same few tuples of ports at every step: after the first
    # call, get_real reads such a tuple with one operator.attrgetter (1.5 % of
    # a paper step, counted with callgrind). set_real gains nothing that way,
    # and writing through the core's __dict__ would cost more: it makes every
    # attribute access of the core's step slower.
    def get_real(self, vrs):
        reader = self._port_readers.get(tuple(vrs))
        if reader is not None:
            getter, several = reader
            return list(getter(self.core)) if several else [getter(self.core)]
        getters = self._getters["Real"]
        try:
            values = [getters[vr]() for vr in vrs]
        except KeyError as missing:
            raise self._not_a_variable("Real", missing) from None
        names = [self._port_attribute.get(vr) for vr in vrs]
        if names and None not in names and len(self._port_readers) < self._CACHED_TUPLES:
            self._port_readers[tuple(vrs)] = (operator.attrgetter(*names), len(names) > 1)
        return values

    def get_integer(self, vrs):
        getters = self._getters["Integer"]
        try:
            return [getters[vr]() for vr in vrs]
        except KeyError as missing:
            raise self._not_a_variable("Integer", missing) from None

    def set_real(self, vrs, values):
        setters = self._setters["Real"]
        try:
            for vr, value in zip(vrs, values):
                setters[vr](value)
        except KeyError as missing:
            raise self._not_a_variable("Real", missing) from None

    def set_integer(self, vrs, values):
        setters = self._setters["Integer"]
        try:
            for vr, value in zip(vrs, values):
                setters[vr](int(value))
        except KeyError as missing:
            raise self._not_a_variable("Integer", missing) from None

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.start_time = start_time

    def exit_initialization_mode(self):
        self.core.reset()

    def do_step(self, current_time, step_size):
        self.core.step(step_size)
        return True
