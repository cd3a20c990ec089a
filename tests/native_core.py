"""Load a native model's C core into the test process with ctypes, to compare it with the Python core.

``NativeCore("FrictionJoint", sources)`` compiles the model's C sources with its
generated variables header (``build_fmus.native_header``) into a shared library in a
per-test-session folder and drives the core through its ``<Model>_MODEL`` table
(``fmu_src/native_fmus/common/model.h``): variables by name, reset, step, state.
"""
import ctypes
import hashlib
import shutil
import subprocess
import tempfile
from pathlib import Path

from servo_cosim import build_fmus

NATIVE_FMUS = Path(build_fmus.ROOT) / "fmu_src" / "native_fmus"
# The options every native binary is built with: no FMA contraction, no fast-math.
CFLAGS = ["-O2", "-std=c11", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Werror"]
_BUILT = Path(tempfile.mkdtemp(prefix="servo_cosim_native_cores_"))

_MESSAGE = 1024
_Message = ctypes.c_char * _MESSAGE


class _Info(ctypes.Structure):
    _fields_ = [("name", ctypes.c_char_p), ("type", ctypes.c_int), ("causality", ctypes.c_int),
                ("offset", ctypes.c_size_t)]


class _Model(ctypes.Structure):
    _fields_ = [("identifier", ctypes.c_char_p), ("core_size", ctypes.c_size_t), ("start", ctypes.c_void_p),
                ("variables_size", ctypes.c_size_t), ("variables", ctypes.c_void_p),
                ("n_variables", ctypes.c_size_t),
                ("init", ctypes.CFUNCTYPE(None, ctypes.c_void_p)),
                ("reset", ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t)),
                ("step", ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_char_p,
                                          ctypes.c_size_t)),
                ("state_length", ctypes.CFUNCTYPE(ctypes.c_size_t, ctypes.c_void_p)),
                ("get_state", ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.POINTER(ctypes.c_double))),
                ("set_state", ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_double),
                                               ctypes.c_size_t, ctypes.c_char_p, ctypes.c_size_t)),
                ("set_start_time", ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_double))]


def compile_core(model, sources, params=None):
    """Compile ``sources`` (paths relative to ``fmu_src/native_fmus``) of ``model`` into a shared library.

    Returns the library's path; the same sources and header are compiled once per session.
    """
    header = build_fmus.native_header(model, params)
    paths = [NATIVE_FMUS / s for s in sources]
    key = hashlib.sha256(header.encode() + b"".join(p.read_bytes() for p in sorted(NATIVE_FMUS.rglob("*.[ch]"))
                                                    + paths)).hexdigest()[:16]
    library = _BUILT / f"{model}-{key}.so"
    if not library.exists():
        folder = _BUILT / f"{model}-{key}"
        folder.mkdir(exist_ok=True)
        (folder / f"{model}_variables.h").write_text(header)
        compiler = shutil.which("gcc") or shutil.which("cc")
        includes = ["-I", str(folder), "-I", str(NATIVE_FMUS / "common"), "-I", str(NATIVE_FMUS / model)]
        subprocess.run([compiler, *CFLAGS, *includes, "-o", str(library), *map(str, paths), "-lm"],
                       check=True, capture_output=True, text=True)
    return library


class NativeCore:
    """One instance of a native core: ``core["tau"] = 0.1``, ``core.reset()``, ``core.step(1e-3)``."""

    def __init__(self, model, sources, params=None):
        self._library = ctypes.CDLL(str(compile_core(model, sources, params)))
        self._model = _Model.in_dll(self._library, f"{model}_MODEL")
        self._memory = ctypes.create_string_buffer(self._model.core_size)
        self._address = ctypes.addressof(self._memory)
        infos = ctypes.cast(self._model.variables, ctypes.POINTER(_Info))
        self.variables = {infos[i].name.decode(): (infos[i].type, infos[i].offset)
                          for i in range(self._model.n_variables)}
        self._model.init(self._address)

    def __getitem__(self, name):
        kind, offset = self.variables[name]
        ctype = ctypes.c_double if kind == 0 else ctypes.c_int
        return ctype.from_address(self._address + offset).value

    def __setitem__(self, name, value):
        kind, offset = self.variables[name]
        ctype = ctypes.c_double if kind == 0 else ctypes.c_int
        ctype.from_address(self._address + offset).value = value

    def _call(self, function, *args):
        message = _Message()
        if function(self._address, *args, message, _MESSAGE) != 0:
            raise ValueError(message.value.decode())

    def reset(self):
        """``core.reset()``; ValueError with the core's message when it refuses."""
        self._call(self._model.reset)

    def step(self, h):
        """``core.step(h)`` [s]; ValueError with the core's message when it refuses."""
        self._call(self._model.step, ctypes.c_double(h))

    def get_state(self):
        """The core's state as a tuple of floats."""
        n = self._model.state_length(self._address)
        state = (ctypes.c_double * n)()
        self._model.get_state(self._address, state)
        return tuple(state)

    def set_state(self, state):
        """Restore ``get_state()``'s values; ValueError with the core's message when it refuses."""
        values = (ctypes.c_double * len(state))(*state)
        self._call(self._model.set_state, values, ctypes.c_size_t(len(state)))

    def set_start_time(self, start_time):
        """The start time [s] of the next reset, for a model that takes one (ValueError for one that does not)."""
        if not self._model.set_start_time:
            raise ValueError(f"{self._model.identifier.decode()} takes no start time")
        self._model.set_start_time(self._address, ctypes.c_double(start_time))
