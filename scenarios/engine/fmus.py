"""Find, build and unpack the FMUs a scenario names.

``fmu = "FrictionJoint"`` (a model identifier of ``fmu_src.FMUS``) means
``dist/FrictionJoint.fmu`` in the current directory, built first when it is missing or
older than its sources (so is the master's C stepping loop, in a per-user cache);
with an explicit folder (``--fmu-dir``) it means the FMU in that folder, used
as it is (never built or overwritten there).
``fmu = "path/to/x.fmu"`` is a file, relative to the scenario file.
``fmu = "TableSource"`` with ``table = "x.csv"`` means the TableSource FMU that carries
that table, ``tables/TableSource_<digest of the table>.fmu`` in the FMU folder: built
when it is missing or older than its sources; in a folder ``--fmu-dir`` names (or with
``build=False``) only when it is missing: a file named by its content overwrites nothing else.
A component with ``native = true`` (or every one, with ``--native``) takes the native build
of its FMU from ``native/`` in that folder (``dist/native/FrictionJoint.fmu``), built the
same way.

Every FMU is checked before any is instantiated: a zip archive with a
readable FMI 2.0 ``modelDescription.xml``, co-simulation, with a binary for
this platform.
"""
from pathlib import Path
import shutil
import sys
import tempfile

from fmpy import extract, platform, read_model_description, supported_platforms

from servo_cosim.fmu_src import FMUS, TABLE_FMUS, default_fmu_dir
from servo_cosim.fmu_src.native_fmus import NATIVE_FOLDER, toolchains
from servo_cosim.scenarios.engine import stepping

from servo_cosim.scenarios.language.bind import bind

from servo_cosim.scenarios.language.errors import ScenarioError, closest

__all__ = ["known_fmus", "locate", "load_system", "read_fmu", "Unpacked"]


def known_fmus():
    """Model identifiers of the servo-cosim FMUs (``FrictionJoint`` ...)."""
    return list(FMUS)


def locate(scenario, fmu_dir=None, build=True, echo=None):
    """Path of every component's FMU file, building stale servo-cosim FMUs.

    Parameters
    ----------
    scenario : servo_cosim.scenarios.language.scenario.Scenario
    fmu_dir : str or pathlib.Path, optional
        Folder of ready-built servo-cosim FMUs, used as they are; default
        ``dist/`` in the current directory (:func:`~servo_cosim.fmu_src.default_fmu_dir`).
    build : bool
        Build a servo-cosim FMU of ``dist/`` that is missing or older than
        its sources (never one of ``fmu_dir``), and the master's C stepping
        loop (:mod:`servo_cosim.scenarios.engine.stepping`) when it is missing or stale.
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
    dest = Path(fmu_dir) if fmu_dir is not None else default_fmu_dir()
    build = build and fmu_dir is None  # a folder the user names holds FMUs they built: leave it alone
    if build or any(component.fmu in TABLE_FMUS for component in scenario.components.values()):
        from servo_cosim import build_fmus as builder  # the build: staleness and rebuilding
    if fmu_dir is not None and not dest.is_dir():
        raise ScenarioError(None, "--fmu-dir", f"{dest} is not a folder; give the folder of the FMUs "
                                               f"(`servo-cosim build --fmu-dir DIR` makes one)")
    paths, stale, stale_native = {}, [], []
    for name, component in scenario.components.items():
        key = f"components.{name}.fmu"
        if component.fmu.endswith(".fmu"):
            path = Path(component.fmu)
            if not path.is_absolute():
                path = scenario.path.parent / path
            if not path.is_file():
                raise ScenarioError(scenario.path, key, f"FMU file not found: {path.resolve()}")
            paths[name] = path.resolve()
        elif component.fmu in TABLE_FMUS:
            path = builder.table_fmu_path(component.table_text, dest)
            if not path.is_file() or (build and builder.is_stale_table(component.table_text, dest)):
                if echo:
                    echo(f"building {component.fmu} of {component.table} into {path}")
                builder.build_table(component.table_text, dest, rebuild=True)
            paths[name] = path
        elif component.fmu in FMUS:
            folder = dest / NATIVE_FOLDER if component.native else dest
            paths[name] = folder / f"{component.fmu}.fmu"
            waiting = stale_native if component.native else stale
            if build and (builder.is_native_stale if component.native else builder.is_stale)(component.fmu, folder):
                if component.fmu not in waiting:
                    waiting.append(component.fmu)
            elif not paths[name].is_file():
                where = f"--fmu-dir {fmu_dir}: " if fmu_dir is not None else ""
                fix = (f"servo-cosim build{' --native' * component.native}"
                       f"{f' --fmu-dir {dest}' if fmu_dir is not None else ''}")
                raise ScenarioError(scenario.path, key, f"{where}FMU file not found: {paths[name]} "
                                                        f"(run `{fix}`)")
        else:
            raise ScenarioError(scenario.path, key, f"unknown FMU '{component.fmu}'"
                                                    f"{closest(component.fmu, [*FMUS, *TABLE_FMUS])}; expected one of "
                                                    f"{', '.join(FMUS)}, {', '.join(TABLE_FMUS)} (with a table) "
                                                    f"or a path ending in .fmu")
    if stale:
        if echo:
            echo(f"building {', '.join(stale)} into {dest} (missing or older than their sources)")
        builder.build(stale, dest)
    if stale_native:
        # Built on demand for a run: for the platforms whose compiler is here (this one at least, or the
        # build names the missing compiler); `servo-cosim build --native` insists on every platform.
        installed, missing = toolchains.installed_platforms()
        if echo:
            echo(f"building the native {', '.join(stale_native)} into {dest / NATIVE_FOLDER} (missing or older "
                 f"than their sources)")
            for platform in missing if installed else []:
                toolchain = toolchains.TOOLCHAINS[platform]
                echo(f"  without a {platform} binary: {toolchain.compiler} is not installed (apt-get install "
                     f"{toolchain.package}; then `servo-cosim build --native` builds every platform)")
        builder.build_native(stale_native, dest / NATIVE_FOLDER, platforms=installed or None)
    if build:
        stepping.ensure_built(echo)  # the master's C loop; without it runs step in Python
    return paths


def load_system(scenario, fmu_dir=None, build=True, echo=None):
    """Locate (and build) the FMUs, read their model descriptions and check the scenario.

    Returns
    -------
    servo_cosim.scenarios.language.bind.System
    """
    paths = locate(scenario, fmu_dir, build, echo)
    descriptions = {name: read_fmu(path, scenario.path, f"components.{name}.fmu") for name, path in paths.items()}
    return bind(scenario, paths, descriptions)


def read_fmu(path, scenario_path=None, key=None):
    """The model description of an FMU file, checked: FMI 2.0, and for co-simulation a binary for this platform.

    Parameters
    ----------
    path : pathlib.Path
    scenario_path : pathlib.Path, optional
        The scenario file, for messages; ``key`` is the key that names the FMU.

    Returns
    -------
    fmpy.model_description.ModelDescription

    Raises
    ------
    ScenarioError
        Not a zip archive, no readable ``modelDescription.xml``, not FMI 2.0,
        no binary for this platform. (Co-simulation is checked by ``bind``.)
    """
    try:
        description = read_model_description(str(path), validate=False)
        platforms = supported_platforms(str(path))
    except Exception as error:  # fmpy raises plain Exceptions for broken archives
        raise ScenarioError(scenario_path, key, f"cannot read {path} as an FMU ({error}); expected an FMI 2.0 "
                                                f"FMU, a zip archive with a modelDescription.xml") from None
    if description.fmiVersion != "2.0":
        raise ScenarioError(scenario_path, key, f"{path} is an FMI {description.fmiVersion} FMU; servo-cosim "
                                                f"runs FMI 2.0 co-simulation FMUs")
    if description.coSimulation is not None and platform not in platforms:
        raise ScenarioError(scenario_path, key, f"{path} has no binary for this platform ({platform}); "
                                                f"it has: {', '.join(platforms) or 'none'}")
    return description


class Unpacked:
    """Each distinct FMU file of a system extracted once into a temporary folder.

    Use as a context manager; the folder is removed on exit. ``dirs`` maps
    an FMU path to its extraction folder, shared by all the instances and all
    the worker processes of one ``servo-cosim run``.
    """

    def __init__(self, system):
        self.root = tempfile.mkdtemp(prefix="servo-cosim-")
        self.dirs = {}
        try:
            for component in system.components.values():
                path = component.fmu_path
                if path not in self.dirs:
                    self.dirs[path] = extract(str(path),
                                              unzipdir=str(Path(self.root) / f"{len(self.dirs)}_{path.stem}"))
        except BaseException:  # Ctrl-C or a broken archive half way: no folder left behind
            self.close()
            raise

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        # A Python FMU keeps its resources folder on sys.path; remove our entries with the folder.
        sys.path[:] = [p for p in sys.path if not p.startswith(self.root)]
        try:
            shutil.rmtree(self.root, ignore_errors=True)
        except KeyboardInterrupt:  # another Ctrl-C during the clean-up: finish it, then stop
            shutil.rmtree(self.root, ignore_errors=True)
            raise
