"""Drive one servo-cosim FMU through fmpy and classify every FMI call's status.

Used by the lifecycle and property tests. :class:`Driver` wraps an fmpy
``FMU2Slave`` whose logger records every message, and turns each call into an
outcome: ``"ok"``, or ``"error"`` with the messages logged during the call.
Discard and Fatal fail the test at once, and so does a message logged with
status Warning (fmpy's wrappers swallow a returned fmi2Warning, so a warning
is seen by its message): the FMUs promise OK or a clean fmi2Error.
"""
import ctypes
import itertools
import math

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CoSimulation, fmi2False

from servo_cosim.scenarios.engine import master

STATUS_NAMES = dict(enumerate(master.STATUS_NAMES))
WARNING = 1

OK, ERROR = "ok", "error"

# fmpy's logger proxy keeps one Python logger per process (the last one given to
# addLoggerProxy), so the drivers share the master's callbacks and logger: while a
# driver calls its FMU it stands in for the running master, and messages are
# routed to their Driver by instance name.
_drivers = {}
_serial = itertools.count()


class _Router:
    """Takes the place of servo_cosim.scenarios.engine.master's running master for the logger."""

    @staticmethod
    def _on_log(instance_name, status, category, message):
        driver = _drivers.get(instance_name)
        if driver is not None:
            driver.messages.append((status, message))


_ROUTER = _Router()


class UnexpectedStatus(AssertionError):
    """An FMI call ended in a status other than OK or Error."""


class InstantiationFailed(Exception):
    """fmi2Instantiate returned NULL; ``messages`` holds the (status, text) it logged."""

    def __init__(self, messages):
        super().__init__(f"fmi2Instantiate returned NULL: {messages}")
        self.messages = messages


class Driver:
    """One instance of an FMU, with named access to its variables.

    Parameters
    ----------
    model_description : fmpy.model_description.ModelDescription
    unzip_dir : str
        Folder of the extracted FMU.
    instance_name : str
    resource_location : str, optional
        Passed to fmi2Instantiate as it is (default: fmpy's URI of the
        ``resources`` folder); raises :class:`InstantiationFailed` on NULL.
    guid : str, optional
        The GUID to instantiate with (default: the model description's).
    """

    def __init__(self, model_description, unzip_dir, instance_name="probe", resource_location=None, guid=None):
        self.md = model_description
        self.variables = {v.name: v for v in model_description.modelVariables}
        self.messages = []  # (status, text) of every message logged so far
        self.instance_name = f"{instance_name}-{next(_serial)}"
        _drivers[self.instance_name] = self
        self.slave = FMU2Slave(guid=guid or model_description.guid, unzipDirectory=unzip_dir,
                               modelIdentifier=model_description.coSimulation.modelIdentifier,
                               instanceName=self.instance_name)
        previous, master._active_master = master._active_master, _ROUTER
        try:
            if resource_location is None:
                self.slave.instantiate(callbacks=master._process_callbacks(), loggingOn=False)
            else:  # fmi2Instantiate as fmpy calls it, with the host's own resource location
                self.slave.callbacks = master._process_callbacks()
                self.slave.component = self.slave.fmi2Instantiate(
                    self.instance_name.encode(), fmi2CoSimulation, self.slave.guid.encode(),
                    resource_location.encode("utf-8", "surrogateescape"), ctypes.byref(self.slave.callbacks),
                    fmi2False, fmi2False)
                if not self.slave.component:
                    del _drivers[self.instance_name]
                    raise InstantiationFailed(self.messages)
        finally:
            master._active_master = previous

    # -- calls ---------------------------------------------------------------------

    def call(self, function, *args):
        """Call ``FMU2Slave.<function>(*args)``; return ``(outcome, messages, result)``.

        Raises UnexpectedStatus for any status but OK and Error.
        """
        first = len(self.messages)
        previous, master._active_master = master._active_master, _ROUTER
        try:
            result = getattr(self.slave, function)(*args)
            outcome = OK
        except FMICallException as failure:
            if failure.status != 3:
                raise UnexpectedStatus(
                    f"{function}{args!r} returned fmi2{STATUS_NAMES.get(failure.status, failure.status)}; "
                    f"log: {self.messages[first:]}") from None
            outcome, result = ERROR, None
        finally:
            master._active_master = previous
        warnings = [text for status, text in self.messages[first:] if status == WARNING]
        if warnings:
            raise UnexpectedStatus(f"{function}{args!r} logged warnings: {warnings}")
        return outcome, [text for _, text in self.messages[first:]], result

    def ok(self, function, *args):
        """Call and require fmi2OK; return the result."""
        outcome, messages, result = self.call(function, *args)
        assert outcome == OK, f"{function}{args!r} failed: {messages}"
        return result

    def start(self, parameters=(), start_time=0.0):
        """setupExperiment, enterInitializationMode, set ``parameters`` (name -> value), exit.

        Returns the outcome and messages of fmi2ExitInitializationMode.
        """
        self.ok("setupExperiment", None, start_time)
        self.ok("enterInitializationMode")
        for name, value in dict(parameters).items():
            self.ok(*self.setter(name, value))
        outcome, messages, _ = self.call("exitInitializationMode")
        return outcome, messages

    # -- variables -------------------------------------------------------------------

    def setter(self, name, value):
        """The (function, vrs, values) of setting variable ``name``."""
        variable = self.variables[name]
        if variable.type == "Integer":
            return "setInteger", [variable.valueReference], [int(value)]
        return "setReal", [variable.valueReference], [float(value)]

    def names(self, causality):
        return [v.name for v in self.md.modelVariables if v.causality == causality]

    def get(self, names):
        """Values of Real variables ``names`` (list of float)."""
        return self.ok("getReal", [self.variables[n].valueReference for n in names])

    def outputs(self):
        return dict(zip(self.names("output"), self.get(self.names("output"))))

    def set_inputs(self, values):
        """Set inputs (name -> float) in one fmi2SetReal; return the outcome and messages."""
        names = list(values)
        outcome, messages, _ = self.call("setReal", [self.variables[n].valueReference for n in names],
                                         [values[n] for n in names])
        return outcome, messages

    def free(self):
        self.slave.terminate()
        self.slave.freeInstance()
        del _drivers[self.instance_name]


def all_finite(values):
    return all(math.isfinite(x) for x in values)
