"""The master's stepping loop in C (``scenarios/engine/native/stepping.c``): build, load, drive.

The master (:mod:`servo_cosim.scenarios.engine.master`) steps a chunk of communication points
per call of ``servo_step`` when this library is there, and in Python
otherwise; both run the same steps on the same memory and give bit-identical
results. The C loop saves the Python work around the FMI calls of every step
(ctypes' call machinery, the gather, the status checks, the snapshot row); the
FMUs and their calls are the same.

The library is compiled with gcc into a per-user cache (:func:`library_path`)
by ``servo-cosim build`` and before a run when it is missing or older than
its source (:func:`ensure_built`, called where stale FMUs are built). The master never compiles: without the library
(no gcc, a failed build) or with a stale one it steps in Python
(:func:`load` says why).

This module runs in the host process only (standard library, ctypes, numpy).
"""
import ctypes
import functools
import hashlib
import os
from pathlib import Path
import subprocess
import tempfile

import numpy as np

from servo_cosim.fmu_src.native_layer import NativeLayerError, find_compiler
from servo_cosim.scenarios.engine.plan import FmiCallFailed

__all__ = ["SOURCE", "library_path", "is_stale", "build", "ensure_built", "load", "NativeLoop"]

SOURCE = Path(__file__).resolve().parent / "native" / "stepping.c"
ABI = 2  # SERVO_STEPPING_ABI in stepping.c
FUNCTION_NAMES = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")  # Failure.function 0, 1, 2


class _Component(ctypes.Structure):
    _fields_ = [("instance", ctypes.c_void_p), ("do_step", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p), ("in_vr", ctypes.c_void_p), ("in_values", ctypes.c_void_p),
                ("in_source", ctypes.c_void_p), ("n_in", ctypes.c_size_t), ("out_vr", ctypes.c_void_p),
                ("out_values", ctypes.c_void_p), ("n_every", ctypes.c_size_t), ("n_all", ctypes.c_size_t)]


class _DelayLine(ctypes.Structure):
    _fields_ = [("component", ctypes.c_long), ("slot", ctypes.c_long), ("ring", ctypes.c_void_p),
                ("length", ctypes.c_long), ("next", ctypes.c_long)]


class _Loop(ctypes.Structure):
    _fields_ = [("components", ctypes.c_void_p), ("n_components", ctypes.c_long), ("delays", ctypes.c_void_p),
                ("n_delays", ctypes.c_long), ("store", ctypes.c_void_p), ("n_store", ctypes.c_size_t),
                ("times", ctypes.c_void_p), ("steps", ctypes.c_void_p), ("decimation", ctypes.c_long),
                ("jacobi", ctypes.c_int)]


class _Failure(ctypes.Structure):
    _fields_ = [("component", ctypes.c_long), ("function", ctypes.c_long), ("status", ctypes.c_long)]


def library_path():
    """Where the library is built: a per-user cache, named for its source.

    ``$XDG_CACHE_HOME/servo-cosim/`` (default ``~/.cache/servo-cosim/``), file
    ``libservo_stepping-<first 16 hex digits of the sha256 of stepping.c>.so``:
    never in the installation, never in the user's folders, and two installed
    versions with different loops never load each other's.
    """
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "servo-cosim"
    return cache / f"libservo_stepping-{_source_digest()}.so"


@functools.lru_cache(maxsize=None)
def _source_digest():
    return hashlib.sha256(SOURCE.read_bytes()).hexdigest()[:16]


def is_stale(path=None):
    """True when the library is missing or older than ``stepping.c``."""
    path = Path(path) if path is not None else library_path()
    return not path.is_file() or path.stat().st_mtime < SOURCE.stat().st_mtime


def build(path=None, cc=None):
    """Compile ``stepping.c`` into ``path`` (default :func:`library_path`) with gcc.

    Written to a temporary file in the same folder, then renamed, so a
    process never loads a half-written library.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    servo_cosim.fmu_src.native_layer.NativeLayerError
        No C compiler, or the compilation failed (the message names the fix).
    """
    path = Path(path) if path is not None else library_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    compiler = find_compiler(cc)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(handle)
    command = [compiler, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-o", temporary, str(SOURCE)]
    try:
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            raise NativeLayerError(f"compiling the master's stepping loop failed ({' '.join(command)}):\n"
                                   f"{result.stderr.strip()}")
        os.chmod(temporary, 0o755)  # mkstemp's 0600 would keep other users from loading it
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)
    return path


def ensure_built(echo=None):
    """Build the library when it is missing or stale; a failure only costs speed.

    Parameters
    ----------
    echo : callable, optional
        Receives one line when the library could not be built (the master
        then steps in Python); a successful build is silent.

    Returns
    -------
    bool
        True when an up-to-date library is there.
    """
    path = library_path()
    if not is_stale(path):
        return True
    try:
        build(path)
    except (NativeLayerError, OSError) as error:
        if echo:
            echo(f"the master's C stepping loop was not built ({error}); runs step in Python (slower)")
        return False
    return True


_loaded = {}


def load(keeps_gil):
    """``(servo_step, None)`` of the library, or ``(None, why)`` when it cannot be used.

    Parameters
    ----------
    keeps_gil : bool
        Load through ``ctypes.PyDLL`` (the GIL stays held over a chunk: right
        when every FMU is a pythonfmu one, see ``master._keeps_gil``) or
        ``ctypes.CDLL`` (released for the chunk).
    """
    if keeps_gil in _loaded:
        return _loaded[keeps_gil]
    path = library_path()
    if not path.is_file():
        outcome = (None, f"{path} is missing (built with the FMUs)")
    elif is_stale(path):
        outcome = (None, f"{path} is older than {SOURCE.name} (rebuild with `servo-cosim build`)")
    else:
        try:
            library = (ctypes.PyDLL if keeps_gil else ctypes.CDLL)(str(path))
        except OSError as error:  # unreadable, or built for another machine
            return None, f"{path} cannot be loaded ({error}; rebuild with `servo-cosim build`)"
        if library.servo_stepping_abi() != ABI:
            outcome = (None, f"{path} has ABI {library.servo_stepping_abi()}, this master needs {ABI} "
                             f"(rebuild with `servo-cosim build`)")
        else:
            function = library.servo_step
            function.argtypes = (ctypes.POINTER(_Loop), ctypes.c_long, ctypes.c_long, ctypes.c_void_p,
                                 ctypes.POINTER(_Failure))
            function.restype = ctypes.c_long
            outcome = (function, None)
            _loaded[keeps_gil] = outcome  # a missing library is looked for again: it may be built later
    return outcome


def _address(function):
    """The C address of a ctypes foreign function, or None for anything else (a Python callable)."""
    if not isinstance(function, ctypes._CFuncPtr):
        return None
    return ctypes.cast(function, ctypes.c_void_p).value


class NativeLoop:
    """The master's plan, stepped by ``servo_step``.

    Parameters
    ----------
    master : servo_cosim.scenarios.engine.master.Master
        Laid out and planned (``store``, ``position``, ``inputs``, ``order``,
        ``times``, ``steps``), its delay lines filled with their initial values.
    plan : list of servo_cosim.scenarios.engine.plan.PlanEntry
        From ``Master._plan``.
    function : ctypes function
        ``servo_step`` from :func:`load`.

    Use :meth:`create`, which returns None when the library cannot be used
    or a plan entry's FMI function is not the FMU's own C function (a test
    double, a wrapper): the Python loop runs those.
    """

    def __init__(self, master, plan, function):
        experiment = master.system.experiment
        self.function = function
        self.components = (_Component * len(plan))()
        self._keep = []  # the arrays the structures point into
        for component, entry in zip(self.components, plan):
            name = master.order[entry.index]
            sources = (ctypes.c_long * max(len(master.inputs[name]), 1))(
                *[master.position[(c.source.component, c.source.variable)] for c in master.inputs[name]])
            self._keep.append(sources)
            component.instance = entry.handle.value
            component.do_step, component.set_real, component.get_real = (
                _address(f) for f in (entry.do_step, entry.set_real, entry.get_real))
            component.in_vr, component.in_source = ctypes.addressof(entry.in_refs), ctypes.addressof(sources)
            component.in_values = ctypes.addressof(entry.in_values) if entry.in_values is not None else None
            component.n_in = entry.n_in.value if entry.n_in is not None else 0
            component.out_vr, component.out_values = ctypes.addressof(entry.out_refs), ctypes.addressof(entry.out_values)
            component.n_every = entry.n_every.value if entry.n_every is not None else 0
            component.n_all = entry.n_all.value if entry.n_all is not None else 0
        # the master's delay lines (deques holding `delay` initial values) as rings
        lines = [(entry.index, slot, list(line)) for entry in plan for slot, line in entry.delayed]
        self.delays = (_DelayLine * max(len(lines), 1))()
        for delay, (component, slot, values) in zip(self.delays, lines):
            ring = (ctypes.c_double * len(values))(*values)
            self._keep.append(ring)
            delay.component, delay.slot, delay.ring = component, slot, ctypes.addressof(ring)
            delay.length, delay.next = len(values), 0
        self.loop = _Loop(components=ctypes.addressof(self.components), n_components=len(plan),
                          delays=ctypes.addressof(self.delays), n_delays=len(lines),
                          store=ctypes.addressof(master.store), n_store=len(master.store),
                          times=self._array(master.times), steps=self._array(master.steps),
                          decimation=master.system.scenario.decimation,
                          jacobi=int(experiment.ordering == "jacobi"))
        self.failure = _Failure()
        self.master = master

    def _array(self, values):
        """The address of ``values`` as a C-contiguous float64 array (kept alive with the loop)."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        self._keep.append(values)
        return values.ctypes.data

    @classmethod
    def create(cls, master, plan, keeps_gil):
        """A :class:`NativeLoop` for ``plan``, or None when the Python loop must step it.

        None when the library cannot be used (:func:`load` says why) or a plan
        entry's FMI function is not a C function (a test double, a wrapper).
        """
        function, _ = load(keeps_gil)
        if function is None:
            return None
        for entry in plan:
            if None in (_address(entry.do_step), _address(entry.set_real), _address(entry.get_real)):
                return None
        return cls(master, plan, function)

    def step(self, plan, snapshots, k0, k1):
        """Steps ``k0 .. k1-1`` as ``Master._step`` (same arguments, same results)."""
        if not snapshots.flags.c_contiguous or snapshots.shape[1] != self.loop.n_store \
                or snapshots.shape[0] < k1 - k0:
            raise ValueError("snapshots must be C-contiguous rows of the whole store, one per step")
        k = self.function(ctypes.byref(self.loop), k0, k1, snapshots.ctypes.data, ctypes.byref(self.failure))
        if k != k1:
            failure = self.failure
            t, h = float(self.master.times[k]), float(self.master.steps[k])
            function = FUNCTION_NAMES[failure.function]
            raise FmiCallFailed(failure.component, function, failure.status,
                                t + h if function == "fmi2GetReal" else t, k=k)
