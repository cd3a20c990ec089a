"""servo-cosim: fuzzy friction compensation for servo joints, as FMI 2.0 co-simulation FMUs.

The Python API (docs/api.md)::

    import servo_cosim
    result = servo_cosim.run("paper", stop_time=2.0)

``run``, ``check``, ``sweep`` and ``build`` are those of :mod:`servo_cosim.scenarios.api`,
imported on first use, so that importing a core package (``servo_cosim.plant``) does not
load fmpy, numpy and the master.
"""
from importlib import import_module
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("servo-cosim")
except PackageNotFoundError:  # the source tree on sys.path without an installation
    __version__ = "unknown (not installed as a package: pip install .)"

__all__ = ["__version__", "run", "check", "sweep", "build"]
_API = ("run", "check", "sweep", "build")


def __getattr__(name):
    if name in _API:
        return getattr(import_module(".scenarios.api", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
