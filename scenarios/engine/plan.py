"""What the master prepares per component for one step, and what a failed FMI call reports.

:class:`PlanEntry` is one component's part of a step: its FMI functions and
the ctypes arguments of their calls, built once per run by
``Master._plan``; the Python loop (``Master._step``) and the C loop
(:mod:`servo_cosim.scenarios.engine.stepping`) both read it. :class:`FmiCallFailed` is
raised when a call returns Discard, Error or Fatal (or raises), and
:class:`Failure` is the record of it on a ``RunResult``, read by the runner
and the command line.
"""
from dataclasses import dataclass, field
from typing import NamedTuple

__all__ = ["STATUS_NAMES", "FATAL", "PlanEntry", "FmiCallFailed", "Failure"]

#: fmi2Status values by number.
STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
#: fmi2Fatal: no further call to any instance of that FMU.
FATAL = 4


class PlanEntry(NamedTuple):
    """One component's part of a communication step, prepared once per run.

    Every argument is a ctypes object of the FMI call's C type, so the calls
    need no ``argtypes`` conversion: ``handle`` a ``c_void_p``, the value
    references and store slices ctypes arrays, the counts ``c_size_t`` (None
    for none).
    """

    index: int  #: position of the component in the stepping order
    handle: object  #: the fmi2Component
    do_step: object  #: fmi2DoStep of the FMU's library
    set_real: object  #: fmi2SetReal
    get_real: object  #: fmi2GetReal
    in_refs: object  #: value references of the connected inputs
    in_values: object  #: the inputs' slice of the store (gather target and fmi2SetReal values), or None
    n_in: object  #: number of connected inputs
    gather: object  #: ``gather(store)``: the sources' values in input order, or None
    delayed: list  #: ``(store slot, deque)`` of the inputs whose connection has a delay
    out_refs: object  #: value references of the outputs fetched
    out_values: object  #: the outputs' slice of the store
    n_every: object  #: outputs fetched at every step (connection sources, metric signals)
    n_all: object  #: outputs fetched on recorded rows (the every-step ones, then the recorded only)


class FmiCallFailed(Exception):
    """An FMI call of one component returned Discard, Error or Fatal, or raised.

    Attributes
    ----------
    index : int
        The component's position in the stepping order.
    function : str
        The FMI function (``"fmi2DoStep"`` ...) or what failed (``"loading the shared library"``).
    status : int or None
        The fmi2Status it returned; None when it raised (``detail`` says what).
    t : float
        The time of the call [s].
    k : int or None
        Steps fully done before the failing one; None before stepping began.
    """

    def __init__(self, index, function, status, t, detail="", k=None):
        super().__init__(function)
        self.index, self.function, self.status, self.t, self.detail, self.k = index, function, status, t, detail, k


@dataclass
class Failure:
    """Why a run failed, as fields (``RunResult.failure``).

    Attributes
    ----------
    component, model_identifier, fmu_file : str
        The failing component, its FMU's model identifier and file name.
    function : str
        The FMI function that failed.
    status : str or None
        ``"Discard"``, ``"Error"``, ``"Fatal"`` (or ``"status N"`` for a value
        that is no fmi2Status); None when the call raised.
    time : float
        When [s].
    phase : str
        ``"setup"`` before the first doStep (instantiation, initialization,
        parameter values, initial outputs) or ``"step"``.
    detail : str
        What a call that raised said.
    log : list of str
        The component's last log messages (text only).
    """

    component: str
    model_identifier: str
    fmu_file: str
    function: str
    status: object
    time: float
    phase: str
    detail: str = ""
    log: list = field(default_factory=list)

    def describe(self):
        """One line: the FMU, what it returned from which call, when, and its log."""
        if self.status is None:
            what = f"failed in {self.function}: {self.detail}"
        elif self.status.startswith("status "):  # not an fmi2Status at all
            what = f"returned {self.status} from {self.function}"
        else:
            what = f"returned fmi2{self.status} from {self.function}"
        log = "; its log: " + " | ".join(self.log) if self.log else "; it logged nothing"
        return (f"FMU '{self.component}' ({self.model_identifier}, {self.fmu_file}) {what} "
                f"at t = {self.time:.6g} s{log}")

    def summary(self):
        """The fields ``summary.json`` holds for a failed run."""
        return {"component": self.component, "model_identifier": self.model_identifier,
                "function": self.function, "status": self.status, "time": self.time, "phase": self.phase}
