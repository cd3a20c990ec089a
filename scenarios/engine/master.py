"""Step one run of a scenario: the co-simulation master, on fmpy's ``FMU2Slave``.

The timing it keeps (communication points, Gauss-Seidel and Jacobi
orderings, connection delays, the seconds and nanoseconds clocks, what a
recorded row holds) is the contract of docs/timing.md; the tests check it.

How a step is made: per FMU one ``fmi2SetReal`` of all its connected inputs,
one ``fmi2DoStep`` and one ``fmi2GetReal`` of the outputs anyone needs, on
the FMU's own C functions (from the library fmpy loaded), with no
``argtypes``, on ctypes arguments built once per run (a
:class:`~servo_cosim.scenarios.engine.plan.PlanEntry` per component). A pythonfmu FMU's
functions are called through a ``ctypes.PyDLL`` view, which keeps the GIL
over the call (pythonfmu takes it at every call anyway); any other FMU's
through a ``ctypes.CDLL`` view, which releases it (:func:`_keeps_gil`). All
values live in one ctypes array (``store``): ``fmi2GetReal`` writes a
component's outputs into its slice, a gather copies sources into input
slices, ``fmi2SetReal`` reads them from there.

A chunk of steps is one call of the C loop of :mod:`servo_cosim.scenarios.engine.stepping`
when its library is built, else :meth:`Master._step`; both run the same
steps on the same memory and give bit-identical results. After each step
the whole store is copied into a buffer of one chunk; once per chunk the
recorded rows and the metric signals are taken out of it into arrays
allocated for the whole run, and a ``rows`` callback receives the finished
rows (the runner streams them to the CSV). Progress reports and stop checks
come between chunks, whose length follows the measured speed so that a
check comes about every :data:`POLL_INTERVAL` seconds of wall time.
"""
from collections import deque
import ctypes
from dataclasses import dataclass, field
import operator
import os
import time

import numpy as np
from fmpy import calloc, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from servo_cosim.scenarios.engine import stepping
from servo_cosim.scenarios.engine.plan import FATAL, STATUS_NAMES, Failure, FmiCallFailed, PlanEntry
from servo_cosim.scenarios.engine.fmus import Unpacked
from servo_cosim.scenarios.language.clock import CLOCKS, whole_nanoseconds
from servo_cosim.scenarios.language.scenario import VariableRef

__all__ = ["STATUS_NAMES", "RunResult", "Diverged", "Master", "simulate",
           "communication_grid"]



#: Target wall time of one chunk of steps [s]: progress reports and stop checks come this often.
POLL_INTERVAL = 0.05
#: Most steps in one chunk by default: a buffer of this many snapshots of the store. Fast FMUs (the
#: native ones step the paper loop in about 1 us) spend a tenth less time between chunks than
#: with 500, and POLL_INTERVAL still bounds a chunk's time.
CHUNK = 5000
#: Steps in the first chunk, before the speed is known.
_FIRST_CHUNK = 10

# -- FMU log messages ----------------------------------------------------------------------------
# fmpy formats the C variadic messages in a native proxy that holds ONE Python logger
# for the whole process: the last one handed to addLoggerProxy. The master's logger
# forwards to the master that is running (a process runs one master at a time), and
# every call of _process_callbacks takes the proxy back, since any other fmpy user in
# the process (an FMU2Slave instantiated without callbacks, say) replaces its logger.
_active_master = None
_callbacks = None
_reclaim = None  # the structure whose registration made _log_message the proxy's logger


def _log_message(environment, instance_name, status, category, message):
    if _active_master is not None:
        decode = lambda b: b.decode("utf-8", "replace") if b else ""
        _active_master._on_log(decode(instance_name), status, decode(category), decode(message))


_LOGGER = fmi2CallbackLoggerTYPE(_log_message)


def _process_callbacks():
    """The fmi2CallbackFunctions every instance of this process gets (logger included)."""
    global _callbacks, _reclaim
    from fmpy.logging import addLoggerProxy
    if _callbacks is None:
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _LOGGER
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))  # now points at the proxy
        _callbacks = callbacks
    # A structure whose logger is not yet the proxy re-registers _log_message.
    _reclaim = fmi2CallbackFunctions()
    _reclaim.logger = _LOGGER
    addLoggerProxy(ctypes.byref(_reclaim))
    return _callbacks


def communication_grid(experiment, clock="seconds"):
    """Communication points and the step sizes doStep gets, for one of :data:`CLOCKS`.

    Parameters
    ----------
    experiment : servo_cosim.scenarios.language.scenario.Experiment
    clock : str
        ``"seconds"``: ``t_k = start + k h``, every step ``h``.
        ``"nanoseconds"``: libcosim's ``t_k = (start_ns + k h_ns) / 1e9`` and
        steps ``t_k+1 - t_k``.

    Returns
    -------
    times : numpy.ndarray
        ``t_k`` [s], shape ``(n_steps + 1,)``.
    steps : numpy.ndarray
        The communication step size of step ``k`` [s], shape ``(n_steps,)``.

    Raises
    ------
    ValueError
        Unknown clock, or (nanoseconds) a start or step that is not a whole
        number of nanoseconds.
    """
    k = np.arange(experiment.n_steps + 1)
    if clock == "seconds":
        return experiment.start + k * experiment.step, np.full(experiment.n_steps, experiment.step)
    if clock == "nanoseconds":
        ticks = whole_nanoseconds(experiment.start) + k * whole_nanoseconds(experiment.step)
        times = ticks / 1e9  # int64 / float: one correctly rounded division, as in libcosim
        return times, np.diff(times)
    raise ValueError(f"unknown clock {clock!r}; expected one of {', '.join(CLOCKS)}")


@dataclass
class RunResult:
    """The outcome of one run.

    Attributes
    ----------
    name : str
        Run name.
    status : str
        ``"ok"``, ``"failed"`` (an FMU failed; see ``message``),
        ``"diverged"`` (see ``watch`` of :meth:`Master.run`) or
        ``"interrupted"`` (stopped on request, e.g. Ctrl-C).
    message : str
        Empty when ok; otherwise one line: the run, then ``failure.describe()``
        (or why it stopped).
    columns : list of str
        ``"time"`` then the recorded ``component.variable`` names.
    data : numpy.ndarray or None
        Recorded rows (decimated), shape ``(rows, len(columns))``; time [s].
        None when the rows were streamed (``rows`` of :meth:`Master.run`).
    signals : dict
        Full-rate metric signals (``"time"``, ``"reference"``, ``"position"``,
        ``"reference_velocity"``) as numpy arrays, up to the last step done.
    steps_done, n_steps : int
        Communication steps completed and planned.
    wall_time, cpu_time : float
        Seconds of wall-clock and of this process's CPU time spent in the run
        (initialization included; the FMUs run in this process).
    log : list of str
        The FMUs' log messages, ``"[instance] LEVEL: text"``.
    freed : dict
        Component -> True when its instance was freed, False when FMI forbids
        any further call (after fmi2Fatal).
    failure : servo_cosim.scenarios.engine.plan.Failure or None
        Why a failed run failed, as fields; None when it did not fail.
    stepping : str
        The loop that stepped the run: ``"C"`` (:mod:`servo_cosim.scenarios.engine.stepping`)
        or ``"Python"``; the results are the same.
    """

    name: str
    status: str
    message: str
    columns: list
    data: np.ndarray
    signals: dict
    steps_done: int
    n_steps: int
    wall_time: float
    cpu_time: float = 0.0
    log: list = field(default_factory=list)
    freed: dict = field(default_factory=dict)
    failure: Failure = None
    stepping: str = "Python"

    @property
    def complete(self):
        return self.status == "ok"

    @property
    def phase(self):
        """``"setup"`` or ``"step"`` for a failed run (see :class:`~servo_cosim.scenarios.engine.plan.Failure`), else ``""``."""
        return self.failure.phase if self.failure is not None else ""


class _Recorder:
    """Recorded rows and full-rate metric signals, taken from snapshots of the store.

    After each step the loop copies the whole store into one row of
    ``snapshots`` (one ``numpy`` row assignment, cheaper than picking the
    recorded slots at every step); :meth:`take` then moves a chunk of steps
    into the arrays, allocated once for the whole run. Row ``k / d`` holds the
    outputs at ``t_k`` and the inputs received for the step from ``t_k`` (see
    docs/timing.md#recording).

    Parameters
    ----------
    master : Master
        Laid out (``store_np``, ``position``, ``record``, ``signal_refs``).
    n_steps : int
        Steps of the run.
    decimation : int
        ``d``: rows ``k = 0, d, 2d, ...`` are kept.
    chunk : int
        Most steps between two :meth:`take` calls (rows of ``snapshots``).
    """

    def __init__(self, master, n_steps, decimation, chunk):
        system, position = master.system, master.position
        self.store_np, self.d = master.store_np, decimation
        self.names = [str(ref) for ref in master.record]
        slots = [position[(ref.component, ref.variable)] for ref in master.record]
        self.is_input = np.array([system.variable(ref).causality == "input" for ref in master.record], bool)
        self.out_idx = np.array([p for p, i in zip(slots, self.is_input) if not i], np.intp)
        self.in_idx = np.array([p for p, i in zip(slots, self.is_input) if i], np.intp)
        rows = n_steps // decimation + 1
        self.rec_out = np.full((rows, len(self.out_idx)), np.nan)
        self.rec_in = np.full((rows, len(self.in_idx)), np.nan)
        self.signal_names = list(master.signal_refs)
        self.sig_idx = np.array([position[(r.component, r.variable)] for r in master.signal_refs.values()], np.intp)
        self.signals = np.full((n_steps + 1, len(self.sig_idx)), np.nan)
        self.snapshots = np.empty((max(1, min(chunk, n_steps)), len(self.store_np)))

    def initial(self):
        """The outputs at the start time, row 0."""
        self.rec_out[0] = self.store_np[self.out_idx]
        self.signals[0] = self.store_np[self.sig_idx]

    def take(self, k0, k1):
        """Steps ``k0 .. k1-1`` from ``snapshots[0 : k1-k0]`` (the store after each of them).

        After step ``k``: its inputs go to row ``k/d`` (when ``d`` divides
        ``k``), the outputs at ``t_k+1`` to row ``(k+1)/d`` (when ``d``
        divides ``k+1``) and the metric signals to ``signals[k+1]``.
        """
        if k1 <= k0:
            return
        d, block = self.d, self.snapshots[:k1 - k0]
        self.signals[k0 + 1:k1 + 1] = block[:, self.sig_idx]
        first_in = k0 + (-k0) % d  # first step with d | k
        if first_in < k1:
            picked = block[first_in - k0::d]
            self.rec_in[first_in // d:first_in // d + len(picked)] = picked[:, self.in_idx]
        first_out = k0 + (-(k0 + 1)) % d  # first step with d | k + 1
        if first_out < k1:
            picked = block[first_out - k0::d]
            row = (first_out + 1) // d
            self.rec_out[row:row + len(picked)] = picked[:, self.out_idx]

    def rows(self, times, first, k_done, final):
        """Rows ``first ..`` after ``k_done`` steps: the finished ones, or all of them when ``final``.

        ``times`` are the communication points t_k [s]. A row is finished once
        the step from its time is taken (its inputs are in); the last row of a
        run keeps NaN inputs. Returns an array of shape
        ``(rows, 1 + recorded variables)``.
        """
        d = self.d
        in_rows = (k_done - 1) // d + 1 if k_done else 0  # rows whose step was taken
        last = k_done // d + 1 if final else in_rows
        data = np.full((max(last - first, 0), 1 + len(self.names)), np.nan)
        data[:, 0] = times[np.arange(first, max(last, first)) * d]
        data[:, 1 + np.flatnonzero(~self.is_input)] = self.rec_out[first:last]
        data[:max(in_rows - first, 0), 1 + np.flatnonzero(self.is_input)] = self.rec_in[first:in_rows]
        return data

    def span(self, times, k0, k1):
        """The metric signals at ``t_k0 .. t_k1`` (views), keyed as in :class:`RunResult` ``signals``."""
        signals = {"time": times[k0:k1 + 1]}
        signals.update({name: self.signals[k0:k1 + 1, i] for i, name in enumerate(self.signal_names)})
        return signals

    def results(self, times, k_done, first=0):
        """``(columns, data, signals)`` of the first ``k_done`` steps, ``times`` the t_k [s] (see :class:`RunResult`).

        ``data`` holds the rows from row ``first`` on.
        """
        data = self.rows(times, first, k_done, final=True)
        signals = {"time": times[:k_done + 1].copy()}
        signals.update({name: self.signals[:k_done + 1, i] for i, name in enumerate(self.signal_names)})
        return ["time"] + self.names, data, signals


@dataclass(frozen=True)
class Diverged:
    """What a run's ``watch`` found: why the run diverged, and where.

    Attributes
    ----------
    message : str
        One sentence: what went beyond which bound, and when.
    index : int
        The first point beyond the bound, counted in the signals the watch
        was given (0: their first point, the last one of the chunk before).
    """

    message: str
    index: int

    def steps_kept(self, k_first):
        """Steps a run keeps when the watched signals began at step ``k_first``: through the point beyond the bound."""
        return k_first + max(self.index, 1)


class Master:
    """Runs one run of a bound scenario.

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System
        The scenario bound to its FMUs.
    run : str
        Name of the run (selects its parameter values).
    unzip_dirs : dict
        FMU path -> folder where it is extracted (:class:`servo_cosim.scenarios.engine.fmus.Unpacked`).
    forward : callable, optional
        Called as ``forward(line, status)`` with each FMU log line at or above
        ``forward_level`` and its fmi2Status (default: none).
    forward_level : int
        Lowest fmi2Status forwarded: 0 everything, 1 warnings and worse.
    clock : str, optional
        One of :data:`CLOCKS`: how the communication points and step sizes
        are computed (docs/timing.md#clocks); ``"nanoseconds"`` reproduces libcosim.
        Default: the scenario's ``experiment.clock``.
    native_loop : bool
        Step with the C loop of :mod:`servo_cosim.scenarios.engine.stepping` when its library is
        built and every FMI function in the plan is the FMU's own C function;
        False always steps in Python. Both give the same results.

    Raises
    ------
    ValueError
        An unknown clock, or a start or step the nanosecond clock cannot hold.
    """

    LOG_LINES = 10000  # kept per run; the failure message quotes the last few of the failing FMU

    def __init__(self, system, run, unzip_dirs, forward=None, forward_level=1, clock=None,
                 native_loop=True):
        self.system = system
        self.native_loop = native_loop
        # the communication points t_k [s], shape (n_steps + 1,), and the step of each doStep [s],
        # shape (n_steps,): both loops (Python and C) read them
        clock = system.experiment.clock if clock is None else clock
        self.times, self.steps = communication_grid(system.experiment, clock)
        self.clock = clock
        self.run_name = run
        self.unzip_dirs = unzip_dirs
        self.forward = forward
        self.forward_level = forward_level
        self.order = list(system.components)
        self.log = deque(maxlen=self.LOG_LINES)
        self.instance_log = {name: deque(maxlen=20) for name in self.order}

    def _on_log(self, instance, status, category, message):
        level = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else f"status {status}"
        line = f"[{instance}] {level}: {message}" + (f" ({category})" if category and status >= 1 else "")
        self.log.append(line)
        if instance in self.instance_log:
            self.instance_log[instance].append(line)
        if self.forward is not None and status >= self.forward_level:
            self.forward(f"{self.run_name}: {line}", status)

    # -- layout ------------------------------------------------------------------------------------

    def _layout(self):
        """Give every value the run exchanges or records a slot in one array (``store``)."""
        system, scenario = self.system, self.system.scenario
        # outputs to fetch, per component: first those needed at every step (sources of
        # connections, metric signals), then those only recorded, fetched on recorded rows only
        needed = {name: [] for name in self.order}

        def need(ref):
            if ref.variable not in needed[ref.component]:
                needed[ref.component].append(ref.variable)

        for connection in scenario.connections:
            need(connection.source)
        metrics = scenario.metrics
        signal_refs = {}
        if metrics is not None:
            signal_refs = {"reference": metrics.reference, "position": metrics.position,
                           "reference_velocity": metrics.reference_velocity}
            for ref in signal_refs.values():
                need(ref)
        every_step = {name: len(variables) for name, variables in needed.items()}
        record = scenario.record or [ref for name, c in system.components.items()
                                     for ref in _outputs(name, c)]
        for ref in record:
            if system.variable(ref).causality == "output":
                need(ref)

        position = {}  # VariableRef-like (component, variable) -> index in store
        slots = 0
        out_slices = {}
        for name in self.order:
            out_slices[name] = (slots, len(needed[name]))
            for variable in needed[name]:
                position[(name, variable)] = slots
                slots += 1
        inputs = {name: [] for name in self.order}
        for connection in scenario.connections:
            inputs[connection.target.component].append(connection)
        in_slices = {}
        for name in self.order:
            in_slices[name] = (slots, len(inputs[name]))
            for connection in inputs[name]:
                position[(name, connection.target.variable)] = slots
                slots += 1
        # recorded inputs without a connection hold their start value all run long
        constant_inputs = []
        for ref in record:
            if (ref.component, ref.variable) not in position:
                position[(ref.component, ref.variable)] = slots
                constant_inputs.append((slots, ref))
                slots += 1

        self.store = (ctypes.c_double * (slots + 1))()  # a spare slot keeps empty slices inside it
        self.store_np = np.ctypeslib.as_array(self.store)
        self.position = position
        self.needed, self.every_step, self.inputs = needed, every_step, inputs
        self.out_slices, self.in_slices = out_slices, in_slices
        self.constant_inputs = constant_inputs
        self.record = record
        self.signal_refs = signal_refs

    def _plan(self, instances):
        """Per component, what one step needs, prepared once.

        Every argument of the FMI calls is a ctypes object built here, so the
        calls need no ``argtypes`` conversion (see :func:`_fmi_functions`);
        the time and step arguments are ``self.time_arg`` and
        ``self.step_arg``, updated at every step.

        Returns
        -------
        list of servo_cosim.scenarios.engine.plan.PlanEntry
            One per component, in stepping order.
        """
        store = self.store
        plan = []
        self.delay_lines = []  # (deque, source slot, delay), filled once the initial outputs are in
        self.time_arg = ctypes.c_double(self.system.experiment.start)
        self.step_arg = ctypes.c_double(self.system.experiment.step)
        self.no_state_reset = ctypes.c_int(1)  # fmi2True: the master never restores an FMU state
        self.keeps_gil = {}
        count = lambda n: ctypes.c_size_t(n) if n else None
        for index, name in enumerate(self.order):
            fmu = instances[name]
            variables = self.system.components[name].variables
            out_start, n_out = self.out_slices[name]
            in_start, n_in = self.in_slices[name]
            out_vr = (ctypes.c_uint * max(n_out, 1))(*[variables[v].value_reference for v in self.needed[name]])
            in_vr = (ctypes.c_uint * max(n_in, 1))(
                *[variables[c.target.variable].value_reference for c in self.inputs[name]])
            out_view = (ctypes.c_double * max(n_out, 1)).from_buffer(store, out_start * 8)
            in_view = (ctypes.c_double * n_in).from_buffer(store, in_start * 8) if n_in else None
            gather, delayed = None, []
            if n_in:
                sources = [self.position[(c.source.component, c.source.variable)] for c in self.inputs[name]]
                gather = (operator.itemgetter(*sources) if n_in > 1
                          else (lambda values, i=sources[0]: (values[i],)))
                for slot, connection in enumerate(self.inputs[name]):
                    if connection.delay:
                        line = deque(maxlen=connection.delay + 1)
                        delayed.append((in_start + slot, line))
                        self.delay_lines.append((line, sources[slot], connection.delay))
            self.keeps_gil[name] = _keeps_gil(fmu)
            do_step, set_real, get_real = _fmi_functions(fmu, self.keeps_gil[name])
            plan.append(PlanEntry(index=index, handle=ctypes.c_void_p(fmu.component), do_step=do_step,
                                  set_real=set_real, get_real=get_real, in_refs=in_vr, in_values=in_view,
                                  n_in=count(n_in), gather=gather, delayed=delayed, out_refs=out_vr,
                                  out_values=out_view, n_every=count(self.every_step[name]), n_all=count(n_out)))
        return plan

    # -- set-up and tear-down ------------------------------------------------------------------

    def _instantiate(self, instances, initialized):
        system, experiment = self.system, self.system.experiment
        callbacks = _process_callbacks()
        for index, name in enumerate(self.order):
            component = system.components[name]
            try:
                fmu = FMU2Slave(guid=component.guid, modelIdentifier=component.model_identifier,
                                unzipDirectory=self.unzip_dirs[component.fmu_path], instanceName=name)
            except Exception as error:
                raise FmiCallFailed(index, "loading the shared library", None, experiment.start, str(error))
            try:
                fmu.instantiate(callbacks=callbacks, loggingOn=True)
            except Exception as error:
                fmu.freeLibrary()
                raise FmiCallFailed(index, "fmi2Instantiate", None, experiment.start, str(error))
            instances[name] = fmu
        for index, name in enumerate(self.order):
            fmu = instances[name]
            self._call(index, "fmi2SetupExperiment",
                       lambda: fmu.setupExperiment(startTime=experiment.start, stopTime=experiment.stop))
            self._call(index, "fmi2EnterInitializationMode", fmu.enterInitializationMode)
            initialized.add(name)
            self._set_values(index, fmu, system.values[self.run_name][name])
        for index, name in enumerate(self.order):
            self._call(index, "fmi2ExitInitializationMode", instances[name].exitInitializationMode)

    def _call(self, index, function, call):
        try:
            call()
        except FMICallException as error:
            raise FmiCallFailed(index, function, error.status, self.system.experiment.start)

    def _set_values(self, index, fmu, settings):
        """Set parameter and start values, one batched call per FMI type."""
        setters = {"Real": ("fmi2SetReal", fmu.setReal), "Integer": ("fmi2SetInteger", fmu.setInteger),
                   "Enumeration": ("fmi2SetInteger", fmu.setInteger),
                   "Boolean": ("fmi2SetBoolean", fmu.setBoolean), "String": ("fmi2SetString", fmu.setString)}
        by_type = {}
        for variable, value in settings:
            by_type.setdefault(variable.type, []).append((variable.value_reference, value))
        for kind, pairs in by_type.items():
            function, setter = setters[kind]
            self._call(index, function, lambda: setter([vr for vr, _ in pairs], [v for _, v in pairs]))

    def _free(self, instances, initialized, failed):
        """Terminate and free every instance FMI still allows calls to.

        ``failed`` maps the failing component to its fmi2Status. After
        fmi2Fatal no function of any instance of that FMU may be called
        (FMI 2.0, section 2.1.3), so those are left alone; after fmi2Error
        only fmi2FreeInstance (or fmi2Reset) is allowed.
        """
        fatal_models = {self.system.components[name].model_identifier
                        for name, status in failed.items() if status == FATAL}
        freed = {}
        for name in self.order:
            fmu = instances.get(name)
            if fmu is None:
                continue
            if fmu.modelIdentifier in fatal_models:
                freed[name] = False
                continue
            try:
                if name in initialized and (failed.get(name) or 0) < 3:
                    fmu.fmi2Terminate(fmu.component)
            except FMICallException:
                pass  # an instance that cannot terminate is still freed
            fmu.freeInstance()
            freed[name] = True
        return freed

    # -- the run ------------------------------------------------------------------------------

    def run(self, progress=None, should_stop=None, chunk=CHUNK, rows=None, watch=None):
        """Initialize, step from start to stop, free the instances.

        Parameters
        ----------
        progress : callable, optional
            Called with the fraction done (0..1) after every chunk of steps.
        should_stop : callable, optional
            Polled after every chunk of steps; True stops the run as
            "interrupted".
        chunk : int
            Most steps in one chunk. A chunk is shorter when the steps are
            slow: its length is set from the speed of the chunk before, so
            that a chunk lasts about :data:`POLL_INTERVAL` seconds (a run that
            slows down, e.g. diverging, still answers a stop request quickly).
        rows : callable, optional
            Called as ``rows(columns, data)`` with the rows finished since the
            last call, after every chunk of steps and once at the end however
            the run ends; the calls' ``data`` stacked are the recorded rows
            (``RunResult.data`` is then None).
        watch : callable, optional
            Called after every chunk of steps (and with the steps done before
            a failing one) with the full-rate metric signals of those steps, a
            dict of arrays like ``RunResult.signals`` beginning with the last
            point of the chunk before. A :class:`Diverged` returned stops the
            run as "diverged", with its message (e.g. the tracking error beyond
            a bound), and the run's record ends at the point it names: the
            steps of the chunk after that point are not kept, however long the
            chunk.

        Returns
        -------
        RunResult
            Never raises for an FMU failure: ``status`` is "failed" and
            ``message`` names the FMU, the FMI function, the time and the
            FMU's last log messages.
        """
        global _active_master
        experiment = self.system.experiment
        n_steps = experiment.n_steps
        chunk = max(1, int(chunk))
        started, started_cpu = time.perf_counter(), time.process_time()
        self._layout()
        recorder = _Recorder(self, n_steps, self.system.scenario.decimation, chunk)
        instances, initialized, failed = {}, set(), {}
        status, message, k_done, failure, sent, loop = "ok", "", 0, None, 0, None
        previous, _active_master = _active_master, self
        try:
            self._instantiate(instances, initialized)
            for slot, ref in self.constant_inputs:
                self.store[slot] = float(self.system.value(self.run_name, ref) or 0.0)
            plan = self._plan(instances)
            for entry in plan:  # the initial outputs
                code = (entry.get_real(entry.handle, entry.out_refs, entry.n_all, entry.out_values)
                        if entry.n_all is not None else 0)
                if code > 1:
                    raise FmiCallFailed(entry.index, "fmi2GetReal", code, experiment.start)
            for line, source, delay in self.delay_lines:
                line.extend([self.store[source]] * delay)  # until N values exist: the initial output
            recorder.initial()
            columns = ["time"] + recorder.names
            if self.native_loop:
                # held GIL over a chunk only when every FMU takes it anyway (see _keeps_gil)
                loop = stepping.NativeLoop.create(self, plan, all(self.keeps_gil.values()))
            step = loop.step if loop is not None else self._step
            length = min(chunk, _FIRST_CHUNK)
            while k_done < n_steps:
                k_end = min(k_done + length, n_steps)
                begun = time.perf_counter()
                try:
                    step(plan, recorder.snapshots, k_done, k_end)
                except FmiCallFailed as failure:
                    recorder.take(k_done, failure.k)  # the steps done before the failing one
                    raise
                recorder.take(k_done, k_end)
                diverged = watch(recorder.span(self.times, k_done, k_end)) if watch is not None else None
                spent = time.perf_counter() - begun
                # the next chunk lasts about POLL_INTERVAL at this chunk's speed
                length = max(1, min(chunk, int(POLL_INTERVAL * (k_end - k_done) / spent) if spent > 0 else chunk))
                k_done = diverged.steps_kept(k_done) if diverged else k_end
                if rows is not None:
                    block = recorder.rows(self.times, sent, k_done, final=False)
                    sent += len(block)
                    rows(columns, block)
                if progress is not None:
                    progress(k_done / n_steps)
                if diverged:
                    status, message = "diverged", f"run '{self.run_name}' diverged: {diverged.message}"
                    break
                if should_stop is not None and should_stop() and k_done < n_steps:
                    status, message = "interrupted", f"stopped at t = {experiment.time(k_done):.6g} s on request"
                    break
        except FmiCallFailed as failed_call:
            failure = self._failure(failed_call)
            status, message = "failed", f"run '{self.run_name}': {failure.describe()}"
            failed[failure.component] = failed_call.status
            k_failed = failed_call.k if failed_call.k is not None else k_done
            diverged = watch(recorder.span(self.times, k_done, k_failed)) if watch and k_failed > k_done else None
            if diverged:  # the loop diverged first, then an FMU gave up
                status = "diverged"
                message = f"run '{self.run_name}' diverged: {diverged.message}; then {failure.describe()}"
            k_done = diverged.steps_kept(k_done) if diverged else k_failed
        finally:
            freed = self._free(instances, initialized, failed)
            _active_master = previous
        columns, data, signals = recorder.results(self.times, k_done, first=sent)
        if rows is not None:
            rows(columns, data)
            data = None
        return RunResult(name=self.run_name, status=status, message=message, columns=columns, data=data,
                         signals=signals, steps_done=k_done, n_steps=n_steps,
                         wall_time=time.perf_counter() - started, cpu_time=time.process_time() - started_cpu,
                         log=list(self.log), freed=freed, failure=failure,
                         stepping="C" if loop is not None else "Python")

    def _step(self, plan, snapshots, k0, k1):
        """Steps ``k0 .. k1-1`` in the experiment's ordering; after step ``k`` the store goes to ``snapshots[k - k0]``.

        Gauss-Seidel: each component reads its sources' latest outputs, then
        steps. Jacobi: every input is set from the outputs at ``t_k`` first,
        then every component steps (docs/timing.md#orderings).
        """
        store, store_np, d = self.store, self.store_np, self.system.scenario.decimation
        t_arg, h_arg, last = self.time_arg, self.step_arg, self.no_state_reset
        jacobi = self.system.experiment.ordering == "jacobi"
        for k, t, h in zip(range(k0, k1), self.times[k0:k1].tolist(), self.steps[k0:k1].tolist()):
            t_arg.value, h_arg.value = t, h
            row = (k + 1) % d == 0  # the outputs at t_k+1 are recorded: fetch the record-only ones too
            if jacobi:
                for entry in plan:
                    if entry.n_in is not None:
                        _gather(entry, store)
            for entry in plan:
                handle = entry.handle
                if entry.n_in is not None:
                    if not jacobi:
                        _gather(entry, store)
                    status = entry.set_real(handle, entry.in_refs, entry.n_in, entry.in_values)
                    if status > 1:
                        raise FmiCallFailed(entry.index, "fmi2SetReal", status, t, k=k)
                status = entry.do_step(handle, t_arg, h_arg, last)
                if status > 1:
                    raise FmiCallFailed(entry.index, "fmi2DoStep", status, t, k=k)
                n_out = entry.n_all if row else entry.n_every
                if n_out is not None:
                    status = entry.get_real(handle, entry.out_refs, n_out, entry.out_values)
                    if status > 1:
                        raise FmiCallFailed(entry.index, "fmi2GetReal", status, t + h, k=k)
            snapshots[k - k0] = store_np

    def _failure(self, failed_call):
        """The :class:`~servo_cosim.scenarios.engine.plan.Failure` record of a failed FMI call."""
        name = self.order[failed_call.index]
        component = self.system.components[name]
        if failed_call.status is None:
            status = None
        elif 0 <= failed_call.status < len(STATUS_NAMES):
            status = STATUS_NAMES[failed_call.status]
        else:
            status = f"status {failed_call.status}"
        log = [line.split("] ", 1)[-1].replace("\n", " ") for line in list(self.instance_log[name])[-5:]]
        return Failure(component=name, model_identifier=component.model_identifier,
                       fmu_file=component.fmu_path.name, function=failed_call.function, status=status,
                       time=failed_call.t, phase="setup" if failed_call.k is None else "step",
                       detail=failed_call.detail, log=log)


def _gather(entry, store):
    """Set a component's inputs in the store from their sources (through the delay lines)."""
    entry.in_values[:] = entry.gather(store)
    for slot, line in entry.delayed:
        line.append(store[slot])
        store[slot] = line[0]


def _keeps_gil(fmu):
    """True when the FMU's FMI functions may be called with the GIL held (a ``ctypes.PyDLL`` view).

    ctypes releases the GIL around a call into a ``CDLL`` function and
    re-acquires it afterwards; pythonfmu's binary takes it back at once
    (``PyGILState_Ensure``) to run the slave, so for a pythonfmu FMU the
    release buys nothing and costs two GIL hand-overs per call. Any other
    FMU keeps the release: holding the GIL over a native FMU's call would stop
    the process's other Python threads for the whole call, and deadlock if
    the FMU waits for one of its own threads that logs through the master's
    (Python) logger.

    An FMU counts as pythonfmu's when it has ``resources/slavemodule.txt``
    (pythonfmu's slave module file) and its binary calls
    ``PyGILState_Ensure``: the library fmpy loaded, or, behind the native
    layer of servo-cosim's FMUs, pythonfmu's binary next to it
    (``<id>_pythonfmu.so``). The binary is checked, not only the file, since
    a user can point a scenario at any FMU.
    """
    unzipped = getattr(fmu, "unzipDirectory", None)
    library = getattr(fmu.dll, "_name", None)
    if not unzipped or not library or not os.path.isfile(os.path.join(unzipped, "resources", "slavemodule.txt")):
        return False
    stem, extension = os.path.splitext(library)
    for path in (library, stem + "_pythonfmu" + extension):
        try:
            with open(path, "rb") as f:
                if b"\0PyGILState_Ensure\0" in f.read():  # an imported symbol's name, in .dynstr
                    return True
        except OSError:
            continue
    return False


def _fmi_functions(fmu, keeps_gil):
    """``(fmi2DoStep, fmi2SetReal, fmi2GetReal)`` of the FMU's library, for calls on ctypes objects.

    New function objects on the library fmpy loaded (fmpy's own keep their
    declarations), from a ``ctypes.PyDLL`` view when ``keeps_gil`` (see
    :func:`_keeps_gil`), else a ``ctypes.CDLL`` one. They have no
    ``argtypes``: every argument is a ctypes object of the right C type
    (``c_void_p``, arrays, ``c_size_t``, ``c_double``, ``c_int``; see
    :meth:`Master._plan`), passed as it is, which saves ctypes' conversion of
    each argument (about 1 us a call). ``restype`` is ``c_int`` (fmi2Status).
    """
    view = (ctypes.PyDLL if keeps_gil else ctypes.CDLL)(fmu.dll._name, handle=fmu.dll._handle)
    functions = tuple(view[name] for name in ("fmi2DoStep", "fmi2SetReal", "fmi2GetReal"))
    for function in functions:
        function.restype = ctypes.c_int
    return functions


def _outputs(name, component):
    """Every output of a component, as VariableRefs (the default record)."""
    return [VariableRef(name, v.name) for v in component.variables.values() if v.causality == "output"]


def simulate(system, run=None, unzip_dirs=None, **options):
    """Run one run of a bound system (extracting its FMUs when ``unzip_dirs`` is not given).

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System
    run : str, optional
        Run name; default the scenario's principal run.
    unzip_dirs : dict, optional
        From :class:`servo_cosim.scenarios.engine.fmus.Unpacked`; default extract to a temporary folder.
    **options
        Passed to :class:`Master` (``forward``, ``forward_level``, ``clock``).

    Returns
    -------
    RunResult
    """
    run = run or system.scenario.principal_run
    if unzip_dirs is not None:
        return Master(system, run, unzip_dirs, **options).run()
    with Unpacked(system) as unpacked:
        return Master(system, run, unpacked.dirs, **options).run()
