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

The same library writes the result CSVs' text (:func:`csv_text`): each value
as Python's ``repr(float)`` writes it, the shortest decimal that reads back as
the same double, found as Ryu finds it (stepping.c says how). Its tables of
powers of five are generated here from exact integers when the library is
compiled (:func:`repr_tables`), and given to the compiler before the source.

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

__all__ = ["SOURCE", "library_path", "is_stale", "repr_tables", "build", "ensure_built", "load", "csv_text",
           "NativeLoop"]

SOURCE = Path(__file__).resolve().parent / "native" / "stepping.c"
ABI = 3  # SERVO_STEPPING_ABI in stepping.c
REPR_WIDTH = 25  # bytes a value may take in servo_csv_rows' text: SERVO_REPR_MAX + 1 (its separator)

# The repr tables: the top POW5_WIDTH bits of 5^i, and 2^(bits(5^q) - 1 + POW5_INV_WIDTH) / 5^q rounded up,
# wide enough that one product and a shift give exact quotients for every double (Ryu's widths).
POW5_WIDTH = 125
POW5_INV_WIDTH = 125
# stepping.c's integer forms (e * multiplier) >> shift of floor(e log10 2), floor(e log10 5) and
# bits(5^e) - 1, checked against exact integers over every exponent a double needs (repr_tables)
LOG10_POW2 = (78913, 18)
LOG10_POW5 = (732923, 20)
LOG2_POW5 = (1217359, 19)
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
    return hashlib.sha256(SOURCE.read_bytes() + repr_tables().encode()).hexdigest()[:16]


def _scaled(e, form):
    multiplier, shift = form
    return (e * multiplier) >> shift


def _binary_exponents():
    """The exponent e2 of ``shortest_decimal`` in stepping.c (4 v = mv 2^e2) for every biased exponent."""
    return [max(biased, 1) - 1075 - 2 for biased in range(2047)]


def _check_logarithms():
    """Assert stepping.c's integer logarithms against exact ones for every exponent a double needs."""
    for e in range(-min(_binary_exponents()) + 1):
        assert _scaled(e, LOG10_POW2) == len(str(2 ** e)) - 1, e
        assert _scaled(e, LOG10_POW5) == len(str(5 ** e)) - 1, e
        assert _scaled(e, LOG2_POW5) == (5 ** e).bit_length() - 1, e


@functools.lru_cache(maxsize=None)
def repr_tables():
    """The C text of ``servo_csv_rows``' tables of powers of five (from exact integers), ten and digit pairs.

    For every biased exponent of a double, the indices stepping.c's
    ``shortest_decimal`` takes: ``q`` of the inverse table (exponents
    ``e2 >= 0``), ``i`` of the table of powers (``e2 < 0``).

    Returns
    -------
    str
        C declarations, which build() puts before ``stepping.c``.
    """
    e2s = _binary_exponents()
    inverse_count = 1 + max(_scaled(e2, LOG10_POW2) - (e2 > 3) for e2 in e2s if e2 >= 0)
    power_count = 1 + max(-e2 - (_scaled(-e2, LOG10_POW5) - (-e2 > 1)) for e2 in e2s if e2 < 0)

    def rows(values):
        mask = (1 << 64) - 1
        return ",\n".join(f"    {{UINT64_C(0x{v & mask:016x}), UINT64_C(0x{v >> 64:016x})}}" for v in values)

    powers = []
    for i in range(power_count):
        excess = (5 ** i).bit_length() - POW5_WIDTH
        powers.append(5 ** i >> excess if excess >= 0 else 5 ** i << -excess)
    inverses = [(1 << ((5 ** q).bit_length() - 1 + POW5_INV_WIDTH)) // 5 ** q + 1 for q in range(inverse_count)]
    assert all(v < 1 << 128 for v in powers + inverses)
    return f"""/* Generated by servo_cosim.scenarios.engine.stepping.repr_tables from exact integers: do not edit. */
#include <stdint.h>

#define SERVO_POW5_WIDTH {POW5_WIDTH}
#define SERVO_POW5_INV_WIDTH {POW5_INV_WIDTH}
#define SERVO_LOG10_POW2(e) ((uint32_t)(((uint64_t)(e) * {LOG10_POW2[0]}u) >> {LOG10_POW2[1]}))
#define SERVO_LOG10_POW5(e) ((uint32_t)(((uint64_t)(e) * {LOG10_POW5[0]}u) >> {LOG10_POW5[1]}))
#define SERVO_POW5_BITS(e) ((uint32_t)(((uint64_t)(e) * {LOG2_POW5[0]}u) >> {LOG2_POW5[1]}) + 1)
#define SERVO_DIGIT_PAIRS "{"".join(f"{n:02d}" for n in range(100))}" /* 00 01 .. 99 */

/* 10^k, k = 0 .. 19 */
static const uint64_t SERVO_POW10[20] = {{{", ".join(f"UINT64_C({10 ** k})" for k in range(20))}}};

/* {{low, high}} 64-bit halves: the top {POW5_WIDTH} bits of 5^i */
static const uint64_t SERVO_POW5[{power_count}][2] = {{
{rows(powers)}
}};

/* 2^(bits(5^q) - 1 + {POW5_INV_WIDTH}) / 5^q, rounded up */
static const uint64_t SERVO_POW5_INV[{inverse_count}][2] = {{
{rows(inverses)}
}};
"""


def is_stale(path=None):
    """True when the library is missing or older than ``stepping.c``."""
    path = Path(path) if path is not None else library_path()
    return not path.is_file() or path.stat().st_mtime < SOURCE.stat().st_mtime


def build(path=None, cc=None):
    """Compile ``stepping.c`` into ``path`` (default :func:`library_path`) with gcc.

    Written to a temporary file in the same folder, then renamed, so a
    process never loads a half-written library. The compiler reads the
    source from its standard input: the repr tables (:func:`repr_tables`),
    then ``stepping.c``.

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
    _check_logarithms()
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(handle)
    # the compiler reads the tables, then stepping.c (its own name and lines kept for the messages)
    name = str(SOURCE).replace("\\", "\\\\").replace('"', '\\"')
    unit = f'{repr_tables()}\n#line 1 "{name}"\n{SOURCE.read_text()}'
    command = [compiler, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-o", temporary, "-x", "c", "-"]
    try:
        result = subprocess.run(command, input=unit, capture_output=True, text=True)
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


_loaded = {}  # keeps_gil -> (servo_step, None); "csv_rows" -> servo_csv_rows (loaded through ctypes.CDLL)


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
    library, why = _open(ctypes.PyDLL if keeps_gil else ctypes.CDLL)
    if library is None:
        return None, why  # a missing library is looked for again: it may be built later
    function = library.servo_step
    function.argtypes = (ctypes.POINTER(_Loop), ctypes.c_long, ctypes.c_long, ctypes.c_void_p,
                         ctypes.POINTER(_Failure))
    function.restype = ctypes.c_long
    _loaded[keeps_gil] = (function, None)
    return _loaded[keeps_gil]


def _open(kind):
    """``(library, None)`` through ``kind`` (``ctypes.PyDLL`` or ``ctypes.CDLL``), or ``(None, why)``."""
    path = library_path()
    if not path.is_file():
        return None, f"{path} is missing (built with the FMUs)"
    if is_stale(path):
        return None, f"{path} is older than {SOURCE.name} (rebuild with `servo-cosim build`)"
    try:
        library = kind(str(path))
    except OSError as error:  # unreadable, or built for another machine
        return None, f"{path} cannot be loaded ({error}; rebuild with `servo-cosim build`)"
    if library.servo_stepping_abi() != ABI:
        return None, (f"{path} has ABI {library.servo_stepping_abi()}, this master needs {ABI} "
                      f"(rebuild with `servo-cosim build`)")
    return library, None


def csv_text(data):
    """The CSV text of rows of doubles, written by the library, or None when it cannot be used.

    The same text as ``repr`` of each value (that is the contract with
    :func:`servo_cosim.scenarios.output.results.csv_rows`, which writes it
    in Python without the library): values separated by ``,``, each row
    ending in a newline, NaN as ``nan``, infinities as ``inf`` and ``-inf``.
    The GIL is released while the library writes.

    Parameters
    ----------
    data : numpy.ndarray
        C-contiguous float64, shape ``(rows, columns)``.

    Returns
    -------
    str or None
    """
    if "csv_rows" not in _loaded:
        library, _ = _open(ctypes.CDLL)
        if library is None:
            return None  # looked for again next time: it may be built later
        function = library.servo_csv_rows
        function.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_void_p, ctypes.c_size_t)
        function.restype = ctypes.c_long
        _loaded["csv_rows"] = function
    if data.dtype != np.float64 or data.ndim != 2 or not data.flags.c_contiguous:
        raise ValueError("csv_text needs a C-contiguous float64 array of rows")
    rows, columns = data.shape
    text = np.empty(rows * columns * REPR_WIDTH, dtype=np.uint8)
    length = _loaded["csv_rows"](data.ctypes.data, rows, columns, text.ctypes.data, text.size)
    if length < 0:
        raise RuntimeError(f"servo_csv_rows needs more than {text.size} bytes for {rows} x {columns} values")
    return text[:length].tobytes().decode("ascii")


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
