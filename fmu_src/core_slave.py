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
import json
import math
import os
import threading
from typing import Optional
import weakref

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


# pythonfmu 0.7 executes the slave module's text again at every fmi2Instantiate to
# find the slave class, then releases a reference to the module's namespace that it
# never took (findClass in PySlaveInstance.cpp calls Py_DECREF on the borrowed result
# of PyModule_GetDict; upstream issue NTNU-IHB/PythonFMU#228). A few instances later
# the namespace would be freed under the live module and the host would crash. The
# entry module build_fmus.py writes (fmu_src/namespace.py) calls
# hold_namespace(globals()): that line runs once per instantiation, just before the
# stray release, so the counts balance.
_HELD_NAMESPACES = []


def hold_namespace(namespace):
    """Keep one extra reference to a slave module's namespace (see above)."""
    _HELD_NAMESPACES.append(namespace)


# The slave each thread constructed last. The native layer takes it on the same thread
# right after pythonfmu's fmi2Instantiate or fmi2Reset returns (CoreSlave.take_hot_path);
# weak, so that a slave nobody takes (one built by pythonfmu's builder, or in a test) goes.
_CONSTRUCTED = weakref.WeakValueDictionary()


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
    minimum, maximum : float or int or None
        The range declared on a scalar parameter's field (``min``, ``max``
        metadata; what its ``validate()`` enforces), written into
        ``modelDescription.xml``; None where none is declared.
    minimum_excluded : bool
        The declared lower bound itself is refused (``validate()`` wants
        ``> minimum``); FMI's ``min`` is inclusive, so the page says so.
    """

    name: str
    causality: str
    type_name: str
    unit: str
    description: str
    attribute: str
    index: Optional[int] = None
    start: Optional[float] = None
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    minimum_excluded: bool = False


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
            specs.append(VariableSpec(fmi_name(f.name), "parameter", type_name, unit, description, f.name,
                                      minimum=f.metadata.get("min"), maximum=f.metadata.get("max"),
                                      minimum_excluded=f.metadata.get("min_open", False)))
    return specs


#: File in the FMU's ``resources/`` with the parameter set baked in as start values (build_fmus.py
#: writes it): JSON ``{"source": file name, "sha256": ..., "values": {FMI name: value}}``.
START_VALUES_FILE = "start_values.json"


def read_start_values(resources):
    """The baked start values in the folder ``resources`` (``{}`` when it has none)."""
    if not resources:
        return {}
    try:
        with open(os.path.join(resources, START_VALUES_FILE), encoding="utf-8") as stream:
            return json.load(stream)["values"]
    except FileNotFoundError:
        return {}


def apply_start_values(parameters, core_class, parameters_class, resources):
    """Write the baked start values of ``resources`` into ``parameters`` (in place).

    The slave does this before it registers its variables, so the values are
    the FMU's start values: pythonfmu reads them into ``modelDescription.xml``
    at build time, and a host that sets nothing runs with them.
    """
    values = read_start_values(resources)
    if not values:
        return
    for spec in variable_specs(core_class, parameters_class):
        if spec.causality != "parameter" or spec.name not in values:
            continue
        value = values[spec.name]
        value = int(value) if spec.type_name == "Integer" else float(value)
        if spec.index is None:
            setattr(parameters, spec.attribute, value)
        else:
            getattr(parameters, spec.attribute)[spec.index] = value


# Marks a serialized FMU state as one of ours (see CoreSlave._get_fmu_state).
STATE_FORMAT = "servo-cosim FMU state 1"


class CoreSlave(Fmi2Slave):
    """pythonfmu slave that exposes one core object; subclasses name the core.

    A subclass sets ``core_class``, ``parameters_class`` and the FMU's
    ``description``; its class name is the FMU's model identifier. The slave
    holds no physics: parameters are written into ``core.parameters``, inputs
    into core attributes, the core starts (:meth:`_start_core`) when
    initialization ends and ``core.step(h)`` runs on every doStep.

    Errors. A user mistake (an invalid parameter, a non-finite input, a bad
    step size, a call out of order) must not raise: pythonfmu turns any Python
    exception into fmi2Fatal, which tells the host that every instance is
    corrupt. The slave logs the mistake with status Error instead
    (:meth:`_refuse`) and returns normally; the FMU's native layer
    (fmu_src/native/fmi2_layer.c) returns fmi2Error for that call and keeps the
    instance in the error state until fmi2Reset or fmi2SetFMUstate. A refused
    doStep leaves the core exactly as it was (the cores' steps are all or
    nothing), so a host can restore a saved state and go on.
    """

    core_class = None
    parameters_class = None
    author = "servo-cosim"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.start_time = 0.0
        self.core = self.core_class(self.parameters_class())
        apply_start_values(self.core.parameters, self.core_class, self.parameters_class, self.resources)
        self._initialized = False  # between fmi2ExitInitializationMode and fmi2Terminate
        self._terminated = False
        # value reference -> getter / setter, per FMI type: the get/set calls of
        # every communication step go straight to them (see get_real). Inputs
        # can always be set; parameters only before initialization ends.
        self._getters = {"Real": {}, "Integer": {}, "Boolean": {}, "String": {}}
        self._input_setters = {"Real": {}, "Integer": {}, "Boolean": {}, "String": {}}
        self._parameter_setters = {"Real": {}, "Integer": {}, "Boolean": {}, "String": {}}
        self._names = {}
        self._real_ports = {"input": [], "output": []}  # (value reference, core attribute), for _hot_path
        for spec in variable_specs(self.core_class, self.parameters_class):
            variable = self._fmi_variable(spec)
            self.register_variable(variable)
            vr = variable.value_reference
            self._names[vr] = spec.name
            self._getters[spec.type_name][vr] = variable.getter
            if spec.type_name == "Real" and spec.causality in self._real_ports:
                self._real_ports[spec.causality].append((vr, spec.attribute))
            if spec.causality == "input":
                self._input_setters[spec.type_name][vr] = variable.setter
            elif spec.causality == "parameter":
                self._parameter_setters[spec.type_name][vr] = variable.setter
        _CONSTRUCTED[threading.get_ident()] = self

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

    # -- the native layer's hot path ------------------------------------------

    @staticmethod
    def take_hot_path():
        """The hot path of the slave this thread constructed last, for the native layer; None when none.

        The native layer (fmu_src/native/hot_path.c) calls this right after
        pythonfmu's fmi2Instantiate or fmi2Reset returned, on the same thread,
        so the slave is the one pythonfmu just made. Each slave is handed out
        once.

        Returns
        -------
        tuple or None
            ``(core, do_step, log_queue, inputs, outputs)``: the core object,
            the slave's bound ``do_step``, its pythonfmu log queue (a list),
            and ``((value reference, attribute), ...)`` of the Real inputs and
            of the Real outputs. Their FMI accessors are exactly
            ``setattr(core, attribute, value)`` and ``getattr(core,
            attribute)`` (see :meth:`_fmi_variable`), so the layer keeps
            inputs and outputs in C and calls only ``do_step``. None when
            there is no slave, or when a subclass changes the Real accessors,
            or an attribute is not a plain instance attribute (reading it could
            run code, so a value kept in C could differ from it).
        """
        slave = _CONSTRUCTED.pop(threading.get_ident(), None)
        return None if slave is None else slave._hot_path()

    def _hot_path(self):
        """This slave's hot path (see :meth:`take_hot_path`), or None when it has none."""
        cls = type(self)
        if cls.get_real is not CoreSlave.get_real or cls.set_real is not CoreSlave.set_real:
            return None
        core = self.core
        inputs, outputs = tuple(self._real_ports["input"]), tuple(self._real_ports["output"])
        plain = vars(core)
        if any(name not in plain or hasattr(type(core), name) for _, name in inputs + outputs):
            return None
        return core, self.do_step, self.log_queue, inputs, outputs

    # -- errors -------------------------------------------------------------

    def _refuse(self, function, problem):
        """Report a user error of ``function`` (an FMI function name) without raising.

        Logged with status Error, which the native layer turns into fmi2Error.
        """
        self.log(f"{self.modelName} '{self.instance_name}': {function}: {problem}", Fmi2Status.error)

    # -- get / set ----------------------------------------------------------

    # pythonfmu's own get/set check every variable's type on every call; these
    # read the prebuilt tables instead (same values, about half the cost).
    def get_real(self, vrs):
        getters = self._getters["Real"]
        try:
            return [getters[vr]() for vr in vrs]
        except KeyError:
            return self._get_slowly("Real", vrs, 0.0)

    def get_integer(self, vrs):
        getters = self._getters["Integer"]
        try:
            return [getters[vr]() for vr in vrs]
        except KeyError:
            return self._get_slowly("Integer", vrs, 0)

    def _get_slowly(self, type_name, vrs, placeholder):
        """Values of ``vrs`` one by one, refusing value references that are not ``type_name``."""
        getters = self._getters[type_name]
        values = []
        for vr in vrs:
            if vr in getters:
                values.append(getters[vr]())
            else:
                self._refuse(f"fmi2Get{type_name}", self._not_a_variable(type_name, vr))
                values.append(placeholder)
        return values

    def set_real(self, vrs, values):
        setters = self._input_setters["Real"]
        try:
            for vr, value in zip(vrs, values):
                setters[vr](value)
        except KeyError:
            self._set_slowly("Real", vrs, values)

    def set_integer(self, vrs, values):
        setters = self._input_setters["Integer"]
        try:
            for vr, value in zip(vrs, values):
                setters[vr](int(value))
        except KeyError:
            self._set_slowly("Integer", vrs, values)

    def _set_slowly(self, type_name, vrs, values):
        """Set ``vrs`` one by one: parameters only before initialization ends."""
        inputs = self._input_setters[type_name]
        parameters = self._parameter_setters[type_name]
        convert = {"Real": float, "Integer": int}.get(type_name, str)
        function = f"fmi2Set{type_name}"
        for vr, value in zip(vrs, values):
            if vr in inputs:
                inputs[vr](convert(value))
            elif vr not in parameters:
                self._refuse(function, self._not_a_variable(type_name, vr))
            elif self._initialized or self._terminated:
                self._refuse(function, f"{self._names[vr]} is a fixed parameter: set it before "
                                       f"fmi2ExitInitializationMode (after fmi2Reset to change it)")
            else:
                parameters[vr](convert(value))

    # There are no Boolean or String variables: pythonfmu's own accessors would
    # raise (fmi2Fatal) for any value reference.
    def get_boolean(self, vrs):
        return self._get_slowly("Boolean", vrs, False)

    def get_string(self, vrs):
        return self._get_slowly("String", vrs, "")

    def set_boolean(self, vrs, values):
        self._set_slowly("Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._set_slowly("String", vrs, values)

    def _not_a_variable(self, type_name, vr):
        if vr in self._names:
            return (f"value reference {vr} ({self._names[vr]}) is not a {type_name} variable that "
                    f"can be accessed this way; see modelDescription.xml for its type and causality")
        return f"value reference {vr} is not a variable of this FMU; see modelDescription.xml"

    # -- life cycle -----------------------------------------------------------

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.start_time = start_time

    def _start_core(self):
        """Validate the parameters and put the core in its initial state (may raise ValueError)."""
        self.core.reset()

    def exit_initialization_mode(self):
        if self._initialized or self._terminated:
            self._refuse("fmi2ExitInitializationMode", "called twice; call fmi2Reset to start again")
            return
        try:
            self._start_core()
        except (ValueError, ArithmeticError) as problem:
            self._refuse("fmi2ExitInitializationMode",
                         f"{problem}. Set a valid value, then fmi2Reset and initialize again")
            return
        self._initialized = True

    def do_step(self, current_time, step_size):
        if not self._initialized:
            self._refuse("fmi2DoStep", "called before fmi2ExitInitializationMode or after fmi2Terminate")
            return True  # a falsy return would mean fmi2Discard
        try:
            self.core.step(step_size)
        except (ValueError, ArithmeticError) as problem:
            self._refuse("fmi2DoStep", f"at t = {current_time!r} s, refused and the state kept as it "
                                       f"was: {problem}")
        return True

    def terminate(self):
        self._initialized = False
        self._terminated = True

    # -- FMU state (fmi2GetFMUstate / fmi2SetFMUstate and their serialization) ---

    def _get_fmu_state(self):
        """Everything needed to continue exactly: parameters, inputs and the core's internal state.

        A plain dict of JSON values (pythonfmu serializes it with ``json``),
        including the core's integrator and observer state from
        ``core.get_state()``.
        """
        parameters = {f.name: _copied(getattr(self.core.parameters, f.name))
                      for f in fields(self.parameters_class)}
        return {
            "format": STATE_FORMAT,
            "model": self.modelName,
            "initialized": self._initialized,
            "terminated": self._terminated,
            "start_time": self.start_time,
            "parameters": parameters,
            "inputs": {name: getattr(self.core, name) for name, *_ in self.core_class.INPUTS},
            "core": _copied(self.core.get_state()) if self._initialized else None,
        }

    def _set_fmu_state(self, state):
        # Checked against this instance's own state before anything changes: a
        # state from a file is the host's data, and a value of the wrong kind would
        # only fail later, inside a get or a step (fmi2Fatal).
        problem = _state_problem(state, self._get_fmu_state())
        if problem:
            self._refuse("fmi2SetFMUstate", problem)
            return
        kept = self._get_fmu_state()
        try:
            self._restore(state)
        except (ValueError, TypeError, KeyError, AttributeError, ArithmeticError) as error:
            self._restore(kept)
            self._refuse("fmi2SetFMUstate", f"the state does not fit this instance ({error}); "
                                            f"nothing was changed")

    def _restore(self, state):
        parameters = self.core.parameters
        for name, value in state["parameters"].items():
            current = getattr(parameters, name)
            if isinstance(current, list):
                current[:] = value  # in place: the FMI accessors hold this list
            else:
                setattr(parameters, name, value)
        self.start_time = state["start_time"]
        if state["initialized"]:
            self._start_core()
            self.core.set_state(state["core"])
        for name, value in state["inputs"].items():
            setattr(self.core, name, value)
        self._initialized = state["initialized"]
        self._terminated = state["terminated"]

    @staticmethod
    def _fmu_state_from_bytes(data):
        # pythonfmu calls this without an instance, and an exception here would be
        # fmi2Fatal: undecodable bytes become a state that _set_fmu_state refuses.
        try:
            return json.loads(data.decode("utf-8"))
        except (ValueError, RecursionError) as error:  # UnicodeDecodeError, JSONDecodeError; deep nesting
            return {"format": None, "problem": f"the serialized state cannot be read ({error})"}


def _copied(value):
    """A JSON copy of a parameter or a core's state: a list for a list or tuple, a dict for a dict."""
    if isinstance(value, dict):
        return dict(value)
    return list(value) if isinstance(value, (list, tuple)) else value


# The range of an FMI 2.0 Integer (a C int): pythonfmu converts with PyLong_AsLong and a
# cast, so a larger value would read back wrong or leave a Python exception pending.
INTEGER_MIN, INTEGER_MAX = -2**31, 2**31 - 1


def _state_problem(state, template):
    """Why ``state`` cannot be restored where ``template`` (the current state) is, or None.

    The same keys, parameters and inputs; each value of the same kind (an int
    in the Integer range for an Integer, a finite number for a Real, a list of
    the same length); the flags consistent (never both initialized and
    terminated; the core's state, finite numbers, exactly when initialized).
    """
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        detail = state.get("problem") if isinstance(state, dict) else None
        return detail or "not a servo-cosim FMU state"
    if state.get("model") != template["model"]:
        return f"a state of {state.get('model')}, not of {template['model']}"
    if set(state) != set(template):
        return f"a state with the entries {sorted(state)}, expected {sorted(template)}"
    for key in ("initialized", "terminated"):
        if not isinstance(state[key], bool):
            return f"'{key}' = {state[key]!r} is not true or false"
    if state["initialized"] and state["terminated"]:
        return "'initialized' and 'terminated' are both true, which no instance can be"
    if not _same_kind(state["start_time"], 0.0):
        return f"start_time = {state['start_time']!r} is not a finite number"
    for group in ("parameters", "inputs"):
        values, expected = state[group], template[group]
        if not isinstance(values, dict) or set(values) != set(expected):
            return f"'{group}' does not name this FMU's {group}"
        for name, value in values.items():
            if not _same_kind(value, expected[name]):
                return (f"{group} {name} = {_short(value)} is not of the kind of {_short(expected[name])} "
                        f"(a finite number for a Real, an integer from {INTEGER_MIN} to {INTEGER_MAX} for an "
                        f"Integer, a list of the same length)")
    core = state["core"]
    if not state["initialized"]:
        return None if core is None else "a state that is not initialized but has a core state"
    if isinstance(core, dict):  # named entries: the core's own layout checks names and kinds
        entries = [(name, value) for name, value in core.items() if not isinstance(value, str)]
    elif isinstance(core, list):
        entries = list(enumerate(core))
    else:
        return "an initialized state without the core's state"
    for key, value in entries:
        if not (isinstance(value, bool) or _same_kind(value, 0.0)):
            return f"the core state's entry {key} = {_short(value)} is not a finite number"
    return None


def _short(value):
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _same_kind(value, example):
    """Is ``value`` a JSON value of the kind of ``example``: an int in the Integer range for an int,
    a finite number for a float, a list of them of the same length?"""
    if isinstance(example, list):
        return (isinstance(value, list) and len(value) == len(example)
                and all(_same_kind(x, e) for x, e in zip(value, example)))
    if isinstance(value, bool) or isinstance(example, bool):
        return isinstance(value, bool) and isinstance(example, bool)
    if isinstance(example, int):
        return isinstance(value, int) and INTEGER_MIN <= value <= INTEGER_MAX
    if not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond every float
        return False
