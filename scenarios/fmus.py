"""Find, build and unpack the FMUs a scenario names.

``fmu = "FrictionJoint"`` (a model identifier of ``build_fmus.FMUS``) means
``dist/FrictionJoint.fmu``, built first when it is missing or older than its
sources (so is the master's C stepping loop, ``dist/libservo_stepping.so``); ``fmu = "path/to/x.fmu"`` is a file, relative to the scenario file.
"""
from pathlib import Path
import shutil
import sys
import tempfile

from fmpy import extract, read_model_description

from .scenario import ScenarioError, _closest, bind

__all__ = ["known_fmus", "locate", "load_system", "Unpacked"]


def _build_fmus():
    """The ``build_fmus`` module (a top-level module of this project)."""
    import build_fmus
    return build_fmus


def known_fmus():
    """Model identifiers of the servo-cosim FMUs (``FrictionJoint`` ...)."""
    return list(_build_fmus().FMUS)


def locate(scenario, fmu_dir=None, build=True, echo=None):
    """Path of every component's FMU file, building stale servo-cosim FMUs.

    Parameters
    ----------
    scenario : scenarios.scenario.Scenario
    fmu_dir : str or pathlib.Path, optional
        Folder of the servo-cosim FMUs; default ``build_fmus.DIST`` (``dist/``).
    build : bool
        Build a servo-cosim FMU that is missing or older than its sources,
        and the master's C stepping loop (:mod:`scenarios.stepping`) when it
        is missing or stale.
    echo : callable, optional
        Receives one line per FMU built (and one when the stepping loop
        could not be built).

    Returns
    -------
    dict
        Component name -> pathlib.Path.

    Raises
    ------
    ScenarioError
        A missing ``.fmu`` file or an unknown FMU name.
    """
    builder = _build_fmus()
    dest = Path(fmu_dir) if fmu_dir is not None else builder.DIST
    paths, stale = {}, []
    for name, component in scenario.components.items():
        key = f"components.{name}.fmu"
        if component.fmu.endswith(".fmu"):
            path = Path(component.fmu)
            if not path.is_absolute():
                path = scenario.path.parent / path
            if not path.is_file():
                raise ScenarioError(scenario.path, key, f"FMU file not found: {path.resolve()}")
            paths[name] = path.resolve()
        elif component.fmu in builder.FMUS:
            paths[name] = dest / f"{component.fmu}.fmu"
            if build and builder.is_stale(component.fmu, dest):
                if component.fmu not in stale:
                    stale.append(component.fmu)
            elif not paths[name].is_file():
                raise ScenarioError(scenario.path, key, f"FMU file not found: {paths[name]} "
                                                        f"(run `servo-cosim build`)")
        else:
            raise ScenarioError(scenario.path, key, f"unknown FMU '{component.fmu}'"
                                                    f"{_closest(component.fmu, builder.FMUS)}; expected one of "
                                                    f"{', '.join(builder.FMUS)} or a path ending in .fmu")
    if stale:
        if echo:
            echo(f"building {', '.join(stale)} into {dest} (missing or older than their sources)")
        builder.build(stale, dest)
    if build:
        from . import stepping
        stepping.ensure_built(echo)  # the master's C loop; without it runs step in Python
    return paths


def load_system(scenario, fmu_dir=None, build=True, echo=None):
    """Locate (and build) the FMUs, read their model descriptions and check the scenario.

    Returns
    -------
    scenarios.scenario.System
    """
    paths = locate(scenario, fmu_dir, build, echo)
    descriptions = {}
    for name, path in paths.items():
        try:
            descriptions[name] = read_model_description(str(path), validate=False)
        except Exception as error:  # fmpy raises plain Exceptions for broken archives
            raise ScenarioError(scenario.path, f"components.{name}.fmu",
                                f"cannot read {path}: {error}") from None
    return bind(scenario, paths, descriptions)


class Unpacked:
    """Each distinct FMU file of a system extracted once into a temporary folder.

    Use as a context manager; the folder is removed on exit. ``dirs`` maps
    an FMU path to its extraction folder, shared by all the instances and all
    the worker processes of one ``servo-cosim run``.
    """

    def __init__(self, system):
        self.root = tempfile.mkdtemp(prefix="servo-cosim-")
        self.dirs = {}
        for component in system.components.values():
            path = component.fmu_path
            if path not in self.dirs:
                self.dirs[path] = extract(str(path), unzipdir=str(Path(self.root) / f"{len(self.dirs)}_{path.stem}"))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        # A Python FMU keeps its resources folder on sys.path; remove our entries with the folder.
        sys.path[:] = [p for p in sys.path if not p.startswith(self.root)]
        shutil.rmtree(self.root, ignore_errors=True)
